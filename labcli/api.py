"""The labs from Python: one function per lab that does what its command does.

``labcli.step_p(k=16.2, save=False)`` runs ``labcli step-p --k 16.2 --no-save`` and
returns the document ``--json`` prints (``lab``, ``design``, ``predicted``,
``measured``, ``run``, ``status``, ``reason``, ...). Quantities are in SI units; the
options are the lab procedure's parameters (case does not matter: ``k`` is ``K``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any


def run_lab(
    name: str,
    *,
    backend: str = "sim",
    params: Any = None,
    rate: float | None = None,
    duration: float | None = None,
    realtime: bool = False,
    seed: int = 0,
    no_run: bool = False,
    out: str | Path | None = None,
    save: bool = True,
    force: bool = False,
    **options: Any,
) -> dict[str, Any]:
    """Run lab ``name`` as its command does; return its ``--json`` document.

    Parameters
    ----------
    name
        The lab, e.g. ``"step-p"``.
    backend
        ``"sim"`` (the virtual IP02) or ``"quanser"``; runs without prompts, as ``--yes``.
    params
        A :class:`~labcli.params.Params`, a parameters file, or None for the shipped one.
    rate, duration
        Loop rate [Hz] and run length [s] (default: the lab sheet's).
    no_run
        Design and predict only.
    out, save, force
        The run file (default ``runs/<date>-<time>-<lab>.h5``); ``save=False`` keeps no
        file; ``force`` overwrites ``out``.
    **options
        The lab's own options, as its procedure names them (see ``help(labcli.step_p)``).

    Raises
    ------
    labcli.errors.UsageError
        For every value the command refuses, with the command's message (which names the
        option, e.g. ``--rate: the loop rate lies in [10 Hz, 20 kHz] ...``).

    Examples
    --------
    >>> import labcli
    >>> doc = labcli.run_lab("step-p", k=16.2, no_run=True)
    >>> round(doc["predicted"]["rise_time"], 4), doc["measured"]
    (0.4195, None)
    """
    from labcli.experiment import RunOptions, check_shared
    from labcli.labs.registry import get_lab
    from labcli.outputs import check_distinct, check_output
    from labcli.params import Params, load_params
    from labcli.sheets import load_sheet

    lab = get_lab(name, "lab")
    rate = float(load_sheet(lab.name)["defaults"].get("rate", 1000.0) if rate is None else rate)
    duration = None if duration is None else float(duration)
    check_shared(rate, duration, seed, out=None if out is None else Path(out), no_save=not save)
    if out is not None and not no_run:
        from labcli.params import params_file

        read = [] if isinstance(params, Params) else [("params", params_file(params))]
        check_distinct([("--out", Path(out))], read)
        check_output(Path(out), "--out", force, make_parents=True)
    parameters = params if isinstance(params, Params) else load_params(params)
    opts = RunOptions(
        params=parameters,
        backend=backend,
        rate=rate,
        duration=duration,
        realtime=realtime,
        seed=seed,
        yes=True,
        no_run=no_run,
        out=Path(out) if out is not None else None,
        no_save=not save,
        force=force,
        command_line=f"labcli.{lab.name.replace('-', '_')}(...)",
        predict_rig=params is not None,
    )
    result = lab.procedure(opts, **_arguments(lab, options))
    result.extra.setdefault("backend", backend)
    return result.to_json()


def _arguments(lab: Any, options: dict[str, Any]) -> dict[str, Any]:
    names = {p.lower(): p for p in inspect.signature(lab.procedure).parameters if p != "opts"}
    from labcli.state_feedback import _WEIGHT_KEYS as weights

    out: dict[str, Any] = {}
    for key, value in options.items():
        if key in weights and "weights" in names.values():  # lqr(q1=10): the LQR's weights
            out.setdefault("weights", {})[key] = value
            continue
        if key.lower() not in names:
            raise TypeError(
                f"{lab.name} takes no option {key!r}; its options are {', '.join(names.values())}"
            )
        out[names[key.lower()]] = value
    return out


def lab_function(name: str) -> Callable[..., dict[str, Any]] | None:
    """The Python function of lab ``name`` (None if there is no such lab)."""
    from labcli.labs.registry import find_lab

    lab = find_lab(name)
    if lab is None:
        return None

    def function(**options: Any) -> dict[str, Any]:
        return run_lab(lab.name, **options)

    function.__name__ = lab.name.replace("-", "_")
    function.__qualname__ = function.__name__
    function.__doc__ = (
        f"{lab.title}: what ``labcli {lab.name}`` does, returning its ``--json`` document.\n\n"
        "Takes the shared options of :func:`labcli.api.run_lab` and the lab's own, as its "
        f"procedure names them:\n\n{inspect.getdoc(lab.procedure) or ''}"
    )
    return function
