"""Stopping cleanly: the signals that stop labcli, and teardowns they cannot cut short."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: the signals that stop a run like Ctrl-C does (SIGTERM, SIGHUP raise ``Interrupted``)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextmanager
def uninterruptible() -> Iterator[None]:
    """Hold the stop signals during the block; one that arrives is acted on after it.

    Used around every teardown (0 V, closing the device, the last samples and the file's
    status) so that a second Ctrl-C cannot leave the motor driven or the file unfinished.
    The signals' handlers are swapped for one that notes them (a signal mask would not
    do: the kernel hands a process's signal to any of its threads, and numerical
    libraries start threads of their own); the first one noted is raised again at the
    end, where its own handler acts on it. Outside the main thread (where Python handles
    no signals) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []

    def hold(signum: int, frame: object) -> None:
        held.append(signum)

    previous = {s: signal.signal(s, hold) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if held:
            signal.raise_signal(held[0])
