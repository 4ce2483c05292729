"""Work on many files in worker processes (``analyze --jobs``, the report's figures).

A worker that dies (a file that crashes the HDF5 library, memory) costs only the tasks
it had not finished: they are retried in order on one worker, and a task that kills its
worker again is handed to ``died``. Stopping is left to the parent: the workers ignore Ctrl-C, which
reaches the whole process group.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any


def _worker_init() -> None:
    """A worker leaves stopping to labcli: Ctrl-C reaches the whole process group, and
    only the parent acts on it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for stop in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(stop, signal.SIG_DFL)


def _many(work: Callable[[Any], Any], tasks: list[Any]) -> list[Any]:
    return [work(task) for task in tasks]


def map_tasks(
    work: Callable[[Any], Any],
    tasks: Sequence[Any],
    jobs: int,
    died: Callable[[Any], Any],
    advance: Callable[[int], None] | None = None,
) -> list[Any]:
    """``[work(task) for task in tasks]`` on up to ``jobs`` processes (at most one per
    CPU), in the order of ``tasks``.

    Parameters
    ----------
    work
        A function importable by name (a worker process calls it).
    died
        The result of a task whose worker died twice (run alone the second time).
    advance
        Called with the number of tasks done, as they finish (a progress bar).
    """
    advance = advance or (lambda n: None)
    jobs = max(1, min(jobs, os.cpu_count() or 1, len(tasks)))
    results: list[Any] = [None] * len(tasks)
    if jobs == 1:
        for i, task in enumerate(tasks):
            results[i] = work(task)
            advance(1)
        return results
    size = max(1, len(tasks) // (jobs * 16))
    chunks = [list(range(k, min(k + size, len(tasks)))) for k in range(0, len(tasks), size)]
    pending = _pooled(work, tasks, chunks, jobs, results, advance)
    # the tasks of a broken pool again, one at a time on one worker: it runs them in
    # order, so the first that is not done when it dies is the one that killed it; only
    # a death costs a new process (a pool per task cost a start-up of labcli per task)
    while pending:
        lost = _pooled(work, tasks, [[i] for i in pending], 1, results, advance)
        if not lost:
            break
        results[lost[0]] = died(tasks[lost[0]])
        advance(1)
        pending = lost[1:]
    return results


def _pooled(
    work: Callable[[Any], Any],
    tasks: Sequence[Any],
    chunks: list[list[int]],
    jobs: int,
    results: list[Any],
    advance: Callable[[int], None],
) -> list[int]:
    """Run the chunks on a pool; returns the indices of tasks whose worker died."""
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool
    from functools import partial

    from labcli.interrupts import uninterruptible

    lost: list[int] = []
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init)
    try:
        # a Ctrl-C inside submit() could leave the pool's lock held and the shutdown
        # below waiting on it for ever: it is held until every chunk is submitted
        futures = {}
        with uninterruptible():
            for k, c in enumerate(chunks):
                try:
                    futures[pool.submit(partial(_many, work), [tasks[i] for i in c])] = c
                except BrokenProcessPool:  # a worker died while the chunks went out
                    lost.extend(i for rest in chunks[k:] for i in rest)
                    break
        for future, chunk in futures.items():
            try:
                for i, value in zip(chunk, future.result(), strict=True):
                    results[i] = value
                advance(len(chunk))
            except BrokenProcessPool:
                lost.extend(chunk)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return sorted(lost)  # in the tasks' order: the retry finds the one that kills
