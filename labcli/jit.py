"""Compiled or interpreted: when labcli's numerical kernels run through numba.

The tick, the simulator's integrator and block loop and the recursive filter of the
predictions are plain Python written so that numba can compile them (``cache=True``).
Compiling is not free even from the cache: importing numba and loading the kernels costs
about 0.4 s and 120 MB, more than a short command needs (a 3 s ``step-p`` interprets its
run and its prediction, 6000 simulated ticks, in 0.25 s). So the same source runs in one
of two ways, chosen once:

- **interpreted** while nothing in the process has asked for compiled code;
- **compiled** from the moment a piece of work would take longer interpreted than loading
  numba (:func:`use_for`), or must not wait on the interpreter: a run paced to the wall
  clock, whose tick has a deadline (:func:`start`). Once on, it stays on.

``LABCLI_JIT=compiled`` compiles from the start, ``LABCLI_JIT=interpreted`` never does
(for profiling the Python, or a machine without numba). The two ways compute the same
numbers: the tests run both on the same inputs and compare them bit for bit. The
compiled kernels are cached per version of their sources (:func:`cache_dir`).
"""

from __future__ import annotations

import hashlib
import os
import types
from collections.abc import Callable
from pathlib import Path

#: labcli's files whose functions are compiled: a kernel has every function it calls
#: compiled into it, so the kernels are cached as one (:func:`cache_dir`)
KERNEL_SOURCES = (
    "jit.py",
    "model.py",
    "tick.py",
    "linear.py",
    "catch_plan.py",
    "backends/sim_kernel.py",
    "backends/sim_fast.py",
    "identification/replay.py",
)

#: seconds that importing numba and loading the cached kernels costs
LOAD_COST = 0.39

#: seconds saved per unit of work by compiling it, for :func:`use_for`; measured on the
#: two-core machine of benchmarks/README.md ("compiled or interpreted"), as LOAD_COST
RIG_TICK = 40e-6  # one simulated rig, one tick of a linear law: read, tick, write, integrate
INTEGRATOR_TICK = 16e-6  # one simulated rig, one tick of a law in Python: the integrator
FILTER_SAMPLE = 1.5e-6  # one sample of one output of a prediction's recursive filter

_on = False
_PACKAGE = Path(__file__).resolve().parent
#: told once, in a line, when the kernels are compiled for this machine (no cache yet);
#: the CLI sets it for a person at a terminal, None says nothing
announce: Callable[[str], None] | None = None


MODES = ("auto", "compiled", "interpreted")


def mode() -> str:
    """``auto`` (the default), ``compiled`` or ``interpreted``, from ``LABCLI_JIT``.

    Raises
    ------
    UsageError
        For any other value.
    """
    value = os.environ.get("LABCLI_JIT", "").strip().lower() or "auto"
    if value not in MODES:
        from labcli.errors import UsageError

        raise UsageError(
            f"LABCLI_JIT={os.environ['LABCLI_JIT']!r} is not a mode: use auto, compiled or "
            "interpreted"
        )
    return value


def compiled() -> bool:
    """True once the kernels run compiled in this process (see the module docstring);
    always with ``LABCLI_JIT=compiled``, never with ``LABCLI_JIT=interpreted``."""
    how = mode()
    if how == "interpreted":
        return False
    if how == "compiled":
        start()
    return _on


def start() -> bool:
    """Run the kernels compiled from now on, unless ``LABCLI_JIT=interpreted`` or numba
    is missing; returns whether they do."""
    global _on
    if mode() == "interpreted":
        return False
    if _on:
        return True
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency; this is a fallback
        return False
    folder = cache_dir(numba.__version__)
    numba.config.CACHE_DIR = str(folder)
    if announce is not None and not (folder.is_dir() and any(folder.iterdir())):
        announce(
            "compiling the simulator's and the loop's code for this machine (once, about "
            "10 s; kept in " + str(folder.parent) + ")"
        )
    _on = True
    return True


def source_digest(folder: Path, numba_version: str) -> str:
    """A digest of the kernel sources (:data:`KERNEL_SOURCES`) in ``folder`` (labcli's
    package folder) and of numba's version."""
    digest = hashlib.sha256(numba_version.encode())
    for name in KERNEL_SOURCES:
        digest.update(name.encode() + b"\0" + (folder / name).read_bytes())
    return digest.hexdigest()[:16]


def cache_dir(numba_version: str) -> Path:
    """Where numba keeps labcli's compiled kernels: ``~/.cache/labcli/numba`` (or
    ``$NUMBA_CACHE_DIR``), in a folder per version of the kernel sources.

    numba's own cache checks only the timestamp of the compiled function's file, while the
    functions it calls from other files are compiled into it (numba issue 1833): after a
    change to ``model.py`` a cached integrator would go on running the old physics. A
    folder named by a digest of every kernel source is never stale.
    """
    root = os.environ.get("NUMBA_CACHE_DIR") or (
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "labcli" / "numba"
    )
    return Path(root) / source_digest(_PACKAGE, numba_version)


def tier(wanted: bool | None) -> bool:
    """Whether a kernel runs compiled when ``wanted`` is True (then compiling starts,
    unless ``LABCLI_JIT=interpreted``), False, or None (as :func:`compiled` says)."""
    if wanted is None:
        return compiled()
    return wanted and start()


def use_for(saving: float) -> bool:
    """Whether the next piece of work runs compiled: it does when compiling is on already,
    or when compiling it would save more than loading numba costs (:data:`LOAD_COST`).

    Parameters
    ----------
    saving
        What compiling the work would save [s], e.g. ``rigs * ticks * RIG_TICK``.
    """
    if compiled():
        return True
    if mode() == "auto" and saving > LOAD_COST:
        return start()
    return False


def bind(fn: Callable, **calls: Callable) -> Callable:
    """A copy of ``fn`` whose global names ``calls`` are the functions given: one source,
    calling the interpreted or the compiled versions of the functions it calls."""
    scope = dict(fn.__globals__)
    scope.update(calls)
    copy = types.FunctionType(fn.__code__, scope, fn.__name__, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = fn.__qualname__
    copy.__doc__ = fn.__doc__
    copy.__module__ = fn.__module__
    return copy


def njit(fn: Callable, nogil: bool = False, **calls: Callable) -> Callable:
    """``fn`` (with ``calls`` bound, see :func:`bind`) compiled by numba, cached on disk;
    ``nogil`` releases Python's lock while it runs (threads may run it side by side)."""
    import numba

    source = Path(fn.__code__.co_filename).resolve()
    if source.relative_to(_PACKAGE).as_posix() not in KERNEL_SOURCES:
        # its changes would not reach the cache (cache_dir)
        raise ValueError(f"{source.name} compiles a kernel and is not in KERNEL_SOURCES")
    return numba.njit(cache=True, nogil=nogil)(bind(fn, **calls) if calls else fn)
