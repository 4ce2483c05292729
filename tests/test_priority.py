"""labcli.backends.priority: the loop's priority raised as far as allowed, and given back."""

from __future__ import annotations

import os
import threading

from labcli.backends.priority import HOW_TO_ALLOW, raise_priority, summary


def test_raised_and_given_back_for_every_thread():
    """What the system allows (root: SCHED_FIFO for this thread and the process's other
    Python threads; else a raised niceness or nothing), and everything back after."""
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        before = os.sched_getscheduler(0), os.sched_getscheduler(other.native_id)
        nice = os.getpriority(os.PRIO_PROCESS, 0)
        got, restore = raise_priority()
        if os.geteuid() == 0:
            assert got["realtime"] and got["policy"] == "SCHED_FIFO"
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
            assert os.sched_getscheduler(other.native_id) == os.SCHED_FIFO  # the writer's
        restore()
        restore()  # twice is harmless
        after = os.sched_getscheduler(0), os.sched_getscheduler(other.native_id)
        assert after == before and os.getpriority(os.PRIO_PROCESS, 0) == nice
    finally:
        stop.set()
        other.join()


def test_the_line_says_what_was_given_and_how_to_allow_more():
    assert (
        summary(
            {
                "raised": True,
                "realtime": True,
                "policy": "SCHED_FIFO",
                "priority": 40,
                "memory_locked": False,
            }
        )
        == "real-time priority: yes (SCHED_FIFO 40)"
    )
    text = summary({"raised": True, "realtime": False, "niceness": -10, "why": "EPERM"})
    assert text == f"real-time priority: no (EPERM): the loop runs at niceness -10; {HOW_TO_ALLOW}"
