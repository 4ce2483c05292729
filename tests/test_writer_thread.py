"""The writer thread: a paced run's file writes and panel drawing, off the loop."""

from __future__ import annotations

import errno
import sys
import threading

import pytest

from labcli.writer_thread import SWITCH_INTERVAL, BackgroundSink


class Recording:
    def __init__(self, fail_at=None, panel_error_at=None):
        self.calls, self.threads = [], set()
        self.fail_at, self.panel_error_at = fail_at, panel_error_at

    def append(self, run, block, start=None):
        self.threads.add(threading.current_thread().name)
        if len(self.calls) == self.fail_at:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.calls.append(("append", run, block["x"], start))

    def flush(self):
        if len(self.calls) == self.panel_error_at:
            raise ValueError("the panel could not draw")
        self.calls.append(("flush",))


def test_appends_and_flushes_arrive_in_order_from_another_thread():
    before = sys.getswitchinterval()
    sink = Recording()
    bg = BackgroundSink(sink)
    assert sys.getswitchinterval() == pytest.approx(SWITCH_INTERVAL)
    for i in range(50):
        bg.append(0, {"x": i}, i)
        if i % 10 == 9:
            bg.flush()
    bg.close()
    assert [c[2] for c in sink.calls if c[0] == "append"] == list(range(50))
    assert sum(c[0] == "flush" for c in sink.calls) == 5 and sink.calls[-1] == ("flush",)
    assert sink.threads == {"labcli-writer"}
    assert sys.getswitchinterval() == before


def test_a_full_disk_is_raised_in_the_loops_thread_and_nothing_follows_it():
    sink = Recording(fail_at=3)
    bg = BackgroundSink(sink)
    for i in range(3):
        bg.append(0, {"x": i})
    bg.append(0, {"x": 3})  # fails in the thread
    bg.append(0, {"x": 4})
    with pytest.raises(OSError, match="No space left"):
        bg.close()
    assert [c[2] for c in sink.calls] == [0, 1, 2]
    with pytest.raises(OSError):
        bg.append(0, {"x": 5})


def test_a_panel_that_fails_does_not_stop_the_file():
    sink = Recording(panel_error_at=2)
    bg = BackgroundSink(sink)
    bg.append(0, {"x": 0})
    bg.append(0, {"x": 1})
    bg.flush()  # the panel fails here
    bg.append(0, {"x": 2})
    bg.close()
    assert [c[2] for c in sink.calls if c[0] == "append"] == [0, 1, 2]
    assert bg.errors == ["ValueError: the panel could not draw"]
