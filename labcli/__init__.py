"""labcli: the Quanser IP02 control labs from one command, and from Python.

Design on the model, run on the real rig or the virtual IP02, record every run in an
HDF5 file and compare what the model predicted with what was measured.

The Python API (docs/api.md), imported on first use so that ``import labcli`` stays
light:

- one function per lab of the registry, doing what its command does and returning the
  same document as its ``--json``: ``calibrate_encoder``, ``step_p``, ``tune_pd``,
  ``freq_resp``, ``place_poles``, ``observer``, ``lqr``, ``swingup`` (quantities in SI
  units; ``labcli.__all__`` lists them);
- ``read_run(path)`` and ``Run``: a stored run's signals (with units), metrics, design
  and prediction, ``Run.to_pandas()``, ``Run.plot()``;
- ``step_metrics(t, y, reference)``: MATLAB's ``stepinfo`` on recorded arrays;
- ``load_params(path)``: the plant, rig and simulator parameters.
"""

from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "read_run": ("labcli.storage", "read_run"),
    "Run": ("labcli.storage", "Run"),
    "step_metrics": ("labcli.analysis", "step_metrics"),
    "load_params": ("labcli.params", "load_params"),
    "run_lab": ("labcli.api", "run_lab"),
}

#: what the package holds besides a function per lab (those come from the registry)
_STATIC = ["__version__", *_EXPORTS]


def _lab_functions() -> list[str]:
    """The API's name of each registered lab (``step-p`` -> ``step_p``)."""
    from labcli.labs.registry import lab_names

    return [name.replace("-", "_") for name in lab_names()]


def __dir__() -> list[str]:
    # the API, not the names this module happens to import
    return sorted({*(k for k in globals() if k.startswith("__")), *_STATIC, *_lab_functions()})


def __getattr__(name: str) -> Any:
    from importlib import import_module

    if name == "__all__":  # computed on request: the lab functions follow the registry
        return [*_STATIC, *_lab_functions()]
    if name in _EXPORTS:
        module, attr = _EXPORTS[name]
        return getattr(import_module(module), attr)
    from labcli.api import lab_function

    function = lab_function(name.replace("_", "-"))
    if function is None:
        raise AttributeError(f"module 'labcli' has no attribute {name!r}")
    return function
