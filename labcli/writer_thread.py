"""A run's samples handed to the run file and the live panel from a thread of their own.

On a paced run (the rig, ``--realtime``) nothing but the tick may come between a sample
and its voltage, nor delay the next read: the run file's appends (h5py) and the panel's
drawing (rich) take milliseconds at times. :class:`BackgroundSink` takes the loop's
appends and flushes into a queue (the loop only copies a block and enqueues it) and a
thread hands them to the real sink in order. While it runs, the interpreter's switch
interval is shortened to :data:`SWITCH_INTERVAL`, so that a thread busy in Python code
yields the interpreter to the loop within that time once the board's sample arrives (a
single h5py call still holds it for its own duration: the pieces are small, one signal of
a quarter second).
"""

from __future__ import annotations

import queue
import sys
import threading
from typing import Any

#: the interpreter's switch interval during a paced run [s] (Python's default is 5 ms)
SWITCH_INTERVAL = 1e-4


class BackgroundSink:
    """A sink whose ``append`` and ``flush`` are done by a thread, in order.

    A failure of the sink (an OSError: the disk is full) is kept and raised by the next
    ``append``, ``flush`` or :meth:`close` in the loop's thread; what is queued after it
    is dropped. :meth:`close` waits for everything queued to be done.
    """

    def __init__(self, sink: Any) -> None:
        self.sink = sink
        self.path = getattr(sink, "path", None)
        self.takes_rigs = getattr(sink, "takes_rigs", False)
        self.failure: OSError | None = None
        self.errors: list[str] = []  # what failed besides the sink (the panel)
        self._queue: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL)
        self._thread = threading.Thread(target=self._work, name="labcli-writer", daemon=True)
        self._thread.start()

    def append(self, run: int, block: dict[str, Any], start: int | None = None) -> None:
        """Queue samples for the sink."""
        self._raise()
        self._queue.put(("append", run, block, start))

    def flush(self) -> None:
        """Queue a flush of the sink (the file's, and the panel's drawing)."""
        self._raise()
        self._queue.put(("flush",))

    def close(self) -> None:
        """Wait for everything queued to be done, and give the interpreter back its
        switch interval; raises the sink's failure, if it had one."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        sys.setswitchinterval(self._interval)
        self._raise()

    def _raise(self) -> None:
        if self.failure is not None:
            raise self.failure

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self.failure is not None:
                continue  # nothing more reaches a sink that failed
            try:
                if item[0] == "append":
                    self.sink.append(*item[1:])
                else:
                    self.sink.flush()
            except OSError as exc:
                self.failure = exc
            except Exception as exc:  # the panel's drawing failed: the file goes on
                self.errors.append(f"{type(exc).__name__}: {exc}")
