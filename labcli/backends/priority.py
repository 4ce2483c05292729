"""The loop's own time on a busy PC: a real-time (or raised) priority and locked memory.

QUARC runs its models at a real-time priority; a labcli run on the board asks for the
same, as far as the system allows, and gives it back when the board closes:

- Linux: ``SCHED_FIFO`` for the loop's thread (and the process's other Python threads:
  the run's writer) when the user's ``rtprio`` limit allows it (``ulimit -r``; root
  always), else the lowest niceness the ``nice`` limit allows (at most
  :data:`NICE_BOOST` below the current one). The process's memory is locked
  (``mlockall``) only with ``LABCLI_LOCK_MEMORY=1``: measured on this project's two-core
  machine, locking a 1-2 GB process (numba, scipy, h5py loaded) made loops beside two
  busy processes miss 70-155 ms (3 to 5 of 99 board tests failed; none without it).
- Windows: the process's high priority class and a 1 ms timer resolution.

docs/hardware.md says how to allow it. What the run got is stored in its timing
(``priority``) and printed once per process.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

#: the SCHED_FIFO priority asked for (of 1-99; the kernel's own threads run at 50)
FIFO_PRIORITY = 40
#: how far the niceness is lowered when a real-time priority is not allowed
NICE_BOOST = 10
#: how to allow a real-time priority, said when it was not given
HOW_TO_ALLOW = (
    "allow it with a line '<user> - rtprio 40' in /etc/security/limits.conf (then log in "
    "again), or run labcli as an administrator on Windows (docs/hardware.md)"
)


def raise_priority() -> tuple[dict[str, Any], Callable[[], None]]:
    """Raise the calling thread's priority as far as the system allows.

    Returns
    -------
    got, restore
        ``got``: ``{raised, realtime, memory_locked, ...}`` with ``policy`` and
        ``priority`` (a real-time one), ``niceness`` (a raised nice) or ``why`` (what
        refused it); ``restore()`` gives everything back (never raises).
    """
    got: dict[str, Any] = {"raised": False, "realtime": False, "memory_locked": False}
    undo: list[Callable[[], None]] = []
    if sys.platform == "win32":  # pragma: no cover - exercised on Windows only
        _windows(got, undo)
    else:
        _realtime(got, undo)
        if not got["realtime"]:
            _nice(got, undo)
        if os.environ.get("LABCLI_LOCK_MEMORY") == "1":
            _lock_memory(got, undo)

    def restore() -> None:
        for step in reversed(undo):
            try:
                step()
            except Exception:
                pass
        undo.clear()

    return got, restore


def summary(got: dict[str, Any]) -> str:
    """The line printed once per process: ``real-time priority: yes (...)`` or ``no``
    with what the loop got instead and how to allow it.

    Examples
    --------
    >>> summary({"raised": True, "realtime": True, "policy": "SCHED_FIFO", "priority": 40,
    ...          "memory_locked": True})
    'real-time priority: yes (SCHED_FIFO 40, memory locked)'
    """
    if got.get("realtime"):
        locked = ", memory locked" if got.get("memory_locked") else ""
        return f"real-time priority: yes ({got['policy']} {got['priority']}{locked})"
    instead = f"niceness {got['niceness']}" if got.get("raised") else "the normal priority"
    why = f" ({got['why']})" if got.get("why") else ""
    return f"real-time priority: no{why}: the loop runs at {instead}; {HOW_TO_ALLOW}"


def _threads() -> list[int]:
    """The calling thread first, then every other Python thread of the process (the
    run's writer among them: a thread at a lower priority holding the interpreter's
    lock would hold the loop up, a priority inversion)."""
    import threading

    me = threading.get_native_id()
    others = [t.native_id for t in threading.enumerate() if t.native_id not in (None, me)]
    return [me, *others]


def _realtime(got: dict[str, Any], undo: list[Callable[[], None]]) -> None:
    if not hasattr(os, "sched_setscheduler"):
        got["why"] = "not on this system"
        return
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
        allowed = FIFO_PRIORITY if soft == resource.RLIM_INFINITY else min(soft, FIFO_PRIORITY)
    except (ImportError, AttributeError, OSError, ValueError):
        allowed = FIFO_PRIORITY
    if allowed <= 0 and os.geteuid() != 0:
        got["why"] = "the rtprio limit is 0"
        return
    priority = FIFO_PRIORITY if os.geteuid() == 0 else int(allowed)
    for i, tid in enumerate(_threads()):
        try:
            policy, param = os.sched_getscheduler(tid), os.sched_getparam(tid)
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            if i == 0:  # the loop's own thread: no real-time priority
                got["why"] = getattr(exc, "strerror", None) or str(exc)
                return
            continue  # a thread that ended meanwhile
        undo.append(
            lambda tid=tid, policy=policy, param=param: os.sched_setscheduler(tid, policy, param)
        )
    got.update(raised=True, realtime=True, policy="SCHED_FIFO", priority=priority)


def _nice(got: dict[str, Any], undo: list[Callable[[], None]]) -> None:
    try:
        old = os.getpriority(os.PRIO_PROCESS, 0)
        os.setpriority(os.PRIO_PROCESS, 0, old - NICE_BOOST)
    except (AttributeError, OSError) as exc:  # not POSIX, or not permitted
        got.setdefault(
            "why", "not on this system" if isinstance(exc, AttributeError) else exc.strerror
        )
        return
    got.update(raised=True, niceness=old - NICE_BOOST)
    # raising one's niceness back is always allowed
    undo.append(lambda: os.setpriority(os.PRIO_PROCESS, 0, old))


def _lock_memory(got: dict[str, Any], undo: list[Callable[[], None]]) -> None:
    """``mlockall(MCL_CURRENT)``; a refusal (the memlock limit) is no error."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(1) != 0:  # MCL_CURRENT
            got["memory_lock_refused"] = os.strerror(ctypes.get_errno())
            return
    except (OSError, AttributeError):
        return
    got["memory_locked"] = True
    undo.append(lambda: libc.munlockall())


def _windows(got: dict[str, Any], undo: list[Callable[[], None]]) -> None:  # pragma: no cover
    import ctypes

    kernel32 = ctypes.windll.kernel32  # type: ignore[attr-defined]
    process = kernel32.GetCurrentProcess()
    old = kernel32.GetPriorityClass(process)
    if kernel32.SetPriorityClass(process, 0x80):  # HIGH_PRIORITY_CLASS
        got.update(raised=True, policy="HIGH_PRIORITY_CLASS")
        undo.append(lambda: kernel32.SetPriorityClass(process, old))
    else:
        got["why"] = "SetPriorityClass was refused"
    winmm = ctypes.windll.winmm  # type: ignore[attr-defined]
    if winmm.timeBeginPeriod(1) == 0:
        got["timer_ms"] = 1
        undo.append(lambda: winmm.timeEndPeriod(1))
