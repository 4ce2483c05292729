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
    Outside the main thread (where Python handles no signals) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
