"""Backends: the virtual IP02 (``sim``) and the Quanser HIL board (``quanser``).

This module is the one table of backends. A backend is a class with a
``from_request(request)`` constructor that follows :class:`~labcli.backends.base.Backend`;
it speaks SI units at the loop boundary (m, rad, V, s) and reports raw counts only for
recording. Nothing here imports a hardware library at module level: a backend's module is
imported when the backend is created, and the device is opened in ``open()``.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from labcli.backends.base import BackendRequest

#: name -> (module, class, one line for --help)
BACKENDS: dict[str, tuple[str, str, str]] = {
    "sim": ("labcli.backends.sim", "SimBackend", "the virtual IP02"),
    "quanser": ("labcli.backends.quanser", "QuanserBackend", "a Quanser HIL board"),
}

#: the backend a lab runs on unless told otherwise
DEFAULT_BACKEND = "sim"


def backend_class(name: str) -> Any:
    """The class of backend ``name`` (imports its module)."""
    from labcli.errors import UsageError

    if name not in BACKENDS:
        raise UsageError(f"--backend {name!r}: use one of {', '.join(BACKENDS)}")
    module, cls, _ = BACKENDS[name]
    return getattr(import_module(module), cls)


def rig_identity(name: Any, params: Any) -> tuple[str, ...] | None:
    """Which rig a run of backend ``name`` was recorded on, from the ``params`` its file
    stores (see :meth:`.base.Backend.rig_identity`); None for a backend labcli does not
    know (an imported run) or a file that does not say."""
    if name not in BACKENDS or not isinstance(params, dict):
        return None
    return backend_class(name).rig_identity(params)


def rig_difference(first: tuple[str, ...], other: tuple[str, ...]) -> str:
    """How rigs ``first`` and ``other`` (two :func:`rig_identity` answers) differ, in words."""
    if first[0] != other[0]:
        return f"the {first[0]} backend and the {other[0]} backend"
    return backend_class(first[0]).rig_difference


def batch_backends() -> list[str]:
    """The backends that step many rigs at once (sweeps and Monte Carlo studies)."""
    return [name for name in BACKENDS if backend_class(name).batch]


def create_backend(name: str, request: BackendRequest) -> Any:
    """A backend ``name`` for ``request.n`` rigs, not yet opened."""
    return backend_class(name).from_request(request)


def model_backend(request: BackendRequest) -> Any:
    """A backend that simulates the model for ``request`` (the limited prediction): the
    first backend that steps many rigs at once."""
    return create_backend(batch_backends()[0], request)


def check_hardware(*args: Any, **kwargs: Any) -> Any:
    """The bring-up check of the board (:func:`.quanser_check.check_hardware`)."""
    from labcli.backends.quanser_check import check_hardware as check

    return check(*args, **kwargs)
