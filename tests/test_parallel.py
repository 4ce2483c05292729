"""Work in worker processes (labcli.parallel): results in order, and a task that kills
its worker costs only itself."""

from __future__ import annotations

import os

from labcli.parallel import map_tasks


def square(x: int) -> int:
    return x * x


def fragile(x: int) -> int:
    if x == 7:
        os._exit(3)  # a crash in native code, as a damaged HDF5 file can cause
    return x * x


def test_results_come_in_the_order_of_the_tasks():
    done = []
    assert map_tasks(square, list(range(40)), 2, lambda t: None, done.append) == [
        x * x for x in range(40)
    ]
    assert sum(done) == 40


def test_a_task_that_kills_its_worker_is_handed_to_died_and_the_others_finish():
    out = map_tasks(fragile, list(range(20)), 2, lambda t: f"died on {t}")
    assert out[7] == "died on 7"
    assert [v for i, v in enumerate(out) if i != 7] == [x * x for x in range(20) if x != 7]


def test_one_job_runs_in_this_process():
    assert map_tasks(os.getpid().__add__, [0], 1, lambda t: None) == [os.getpid()]


def pid_or_crash(x: int) -> int:
    if x in (50, 120):
        os._exit(3)
    return os.getpid()


def test_the_tasks_a_death_left_undone_are_retried_on_one_worker_not_one_each():
    out = map_tasks(pid_or_crash, list(range(200)), 2, lambda t: f"died on {t}")
    assert out[50] == "died on 50" and out[120] == "died on 120"
    pids = {v for v in out if isinstance(v, int)}
    # two workers first, then one worker for the retry and one more after each death;
    # a process per retried task (the old retry) started over a hundred
    assert len(out) == 200 and len(pids) <= 2 + 1 + 2


def test_a_worker_dying_while_the_chunks_go_out_loses_no_task(monkeypatch):
    """A worker killed while the pool is still being handed its chunks breaks the pool
    inside ``submit``: the chunks not yet handed over are run again, in order, like those
    of a worker that dies later (the analyze run killed under load ended in an internal
    error, BrokenProcessPool)."""
    import concurrent.futures
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    class BreaksOnThirdSubmit:
        submitted = 0

        def __init__(self, max_workers, initializer):
            pass

        def submit(self, fn, *args):
            BreaksOnThirdSubmit.submitted += 1
            if BreaksOnThirdSubmit.submitted == 3:
                raise BrokenProcessPool("a child process terminated abruptly")
            done = Future()
            done.set_result(fn(*args))
            return done

        def shutdown(self, wait=True, cancel_futures=False):
            pass

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", BreaksOnThirdSubmit)
    tasks = list(range(200))
    assert map_tasks(square, tasks, 2, died=lambda t: None) == [t * t for t in tasks]
