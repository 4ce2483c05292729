"""Long runs: kept on disk, read in chunks, held in memory at a bounded resolution.

A run of more than :data:`LONG_RECORD` samples (about 4 minutes at 1 kHz; a run may last
an hour, 3.6 million samples, 29 MB per signal) is not held in memory: its samples stay
in its run file (in a scratch file with ``--no-save``, :class:`ScratchSink`), its
analysis reads them a chunk at a time (:mod:`labcli.step_long`), and what the command
keeps afterwards for its figures is every k-th sample, at most :data:`VIEW_SAMPLES`
(:func:`thinned`). Predictions of such a run are made and stored at that resolution too.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labcli.step_long import CHUNK, Samples, chunks

#: a run of more samples than this is kept on disk and analysed a chunk at a time
LONG_RECORD = 2**18
#: the most samples a long run's prediction, or its view in memory, holds per signal
VIEW_SAMPLES = 2**16


def is_long(samples: int) -> bool:
    """True for a run of ``samples`` too long to hold in memory (:data:`LONG_RECORD`).

    Examples
    --------
    >>> is_long(10_000), is_long(3_600_000)
    (False, True)
    """
    return samples > LONG_RECORD


def stride(n: int, most: int | None = None) -> int:
    """Every how many samples a record of ``n`` is kept to hold at most ``most`` (default
    :data:`VIEW_SAMPLES`; 1: all).

    Examples
    --------
    >>> stride(10_000), stride(3_600_000)
    (1, 55)
    """
    return max(1, math.ceil(n / (VIEW_SAMPLES if most is None else most)))


def thinned(signals: Mapping[str, Samples], most: int | None = None) -> dict[str, NDArray]:
    """Every k-th sample of each signal (read a chunk at a time), at most ``most``
    (default :data:`VIEW_SAMPLES`) and the last: a long run's view for its figures."""
    out: dict[str, NDArray] = {}
    for name, values in signals.items():
        n = len(values)
        k = stride(n, most)
        if k == 1:
            out[name] = np.asarray(values[:n])
            continue
        idx = np.unique(np.append(np.arange(0, n, k), n - 1))
        parts = []
        for a, b in chunks(n, CHUNK):
            inside = idx[(idx >= a) & (idx < b)]
            parts.append(np.asarray(values[a:b])[inside - a])
        out[name] = np.concatenate(parts)
    return out


class Window:
    """The samples ``[start, stop)`` of a record read by slices (an HDF5 dataset), itself
    read by slices: a run's signal without loading it."""

    def __init__(self, values: Any, start: int = 0, stop: int | None = None) -> None:
        self.values = values
        self.start = start
        self.stop = len(values) if stop is None else stop
        self.dtype = values.dtype
        self.shape = (self.stop - self.start, *values.shape[1:])

    def __len__(self) -> int:
        return self.stop - self.start

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, slice):
            a, b, step = index.indices(len(self))
            if step != 1:
                return np.asarray(self.values[self.start + a : self.start + b])[::step]
            return self.values[self.start + a : self.start + max(a, b)]
        i = int(index)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"sample {index} of a record of {len(self)}")
        return self.values[self.start + i]

    def __array__(self, dtype: Any = None, copy: Any = None) -> NDArray:
        return np.asarray(self.values[self.start : self.stop], dtype=dtype)


def on_disk(values: Any) -> bool:
    """True for a signal read from disk by slices (not an array in memory)."""
    return not isinstance(values, np.ndarray)


def first_not_finite(values: Samples) -> int | None:
    """The first sample (row) of ``values`` with a NaN or infinite value, read a chunk at
    a time; None if every one is finite."""
    n = len(values)
    for a, b in chunks(n):
        part = np.asarray(values[a:b])
        bad = ~np.isfinite(part.reshape(len(part), -1)).all(axis=1)
        if bad.any():
            return a + int(np.argmax(bad))
    return None


def first_not_increasing(t: Samples) -> int | None:
    """The first sample of the time axis ``t`` that is not after the one before it (or
    not finite), read a chunk at a time; None if it increases throughout."""
    n = len(t)
    before = -np.inf
    for a, b in chunks(n):
        part = np.asarray(t[a:b], dtype=float)
        bad = ~np.isfinite(part)
        bad[1:] |= ~(np.diff(part) > 0)
        bad[0] |= a > 0 and not part[0] > before
        if bad.any():
            return a + int(np.argmax(bad))
        before = part[-1]
    return None


def first_at_or_after(t: Samples, time: float) -> int:
    """The index of the first sample of the increasing time axis ``t`` at or after
    ``time`` [s] (``len(t)``: none), read a chunk at a time."""
    n = len(t)
    for a, b in chunks(n):
        part = np.asarray(t[a:b])
        if part[-1] >= time:
            return a + int(np.searchsorted(part, time, side="left"))
    return n


class ScratchSink:
    """Keeps every sample in a scratch HDF5 file, removed by :meth:`close` (a long run
    with ``--no-save``); its :meth:`signals` are read from there by slices.

    Blocks are gathered in memory and written a chunk (:data:`CHUNK` samples) at a time:
    the run loop hands over a block every 250 ms, and a write per block per signal
    would cost more than the simulation.

    Parameters
    ----------
    folder
        Where the scratch file is made (default: the system's temporary folder).
    """

    def __init__(self, folder: str | Path | None = None) -> None:
        import h5py

        fd, name = tempfile.mkstemp(prefix="labcli-scratch-", suffix=".h5", dir=folder)
        os.close(fd)
        self.path = Path(name)
        # no chunk cache: each write is a whole chunk or more, each read one pass
        self._file = h5py.File(self.path, "w", rdcc_nbytes=0)
        self._sets: dict[tuple[int, str], Any] = {}
        self._stored: dict[tuple[int, str], int] = {}  # samples on disk
        self._pending: dict[tuple[int, str], list[NDArray]] = {}
        self._waiting: dict[tuple[int, str], int] = {}  # samples gathered, not written

    def append(self, run: int, block: dict[str, NDArray], start: int | None = None) -> None:
        """Take the block at sample ``start`` (after what is stored: None); a block
        handed over again (the loop's final flush) is written over its first copy."""
        for name, values in block.items():
            key = (run, name)
            values = np.array(values)
            if key not in self._sets:
                self._sets[key] = self._file.require_group(str(run)).create_dataset(
                    name,
                    shape=(0, *values.shape[1:]),
                    maxshape=(None, *values.shape[1:]),
                    dtype=values.dtype,
                    chunks=(CHUNK, *values.shape[1:]),
                )
                self._stored[key], self._pending[key], self._waiting[key] = 0, [], 0
            end = self._stored[key] + self._waiting[key]
            at = end if start is None else start
            if at != end:  # not where the last one ended: written where it belongs
                self._write(key)
                self._put(key, at, values)
                continue
            self._pending[key].append(values)
            self._waiting[key] += len(values)
            if self._waiting[key] >= CHUNK:
                self._write(key)

    def _put(self, key: tuple[int, str], at: int, values: NDArray) -> None:
        ds = self._sets[key]
        if at + len(values) > ds.shape[0]:
            ds.resize(at + len(values), axis=0)
        ds[at : at + len(values)] = values
        self._stored[key] = ds.shape[0]

    def _write(self, key: tuple[int, str]) -> None:
        if self._waiting[key]:
            self._put(key, self._stored[key], np.concatenate(self._pending[key]))
            self._pending[key], self._waiting[key] = [], 0

    def flush(self) -> None:
        """Nothing must be durable: the file is scratch."""

    def drop(self, run: int) -> None:
        """Forget stored run ``run``."""
        for key in [k for k in self._sets if k[0] == run]:
            for table in (self._sets, self._stored, self._pending, self._waiting):
                table.pop(key)
        self._file.pop(str(run), None)

    def signals(self, run: int) -> dict[str, Window]:
        """The samples of stored run ``run``, read from the scratch file by slices (all
        signals cut to the shortest: a block may have reached some of them only)."""
        keys = [k for k in self._sets if k[0] == run]
        for key in keys:
            self._write(key)
        if not keys:
            return {}
        n = min(self._stored[k] for k in keys)
        return {name: Window(self._sets[(r, name)], 0, n) for r, name in keys}

    def close(self) -> None:
        """Close and remove the scratch file."""
        try:
            self._file.close()
        finally:
            self.path.unlink(missing_ok=True)


def loaded(run: Any, names: Any = None) -> Any:
    """``run`` with its signals in memory (read whole if they are on disk; only those
    of ``names`` then, when given): for an analysis that does not read in chunks."""
    from dataclasses import replace

    if not any(on_disk(v) for v in run.signals.values()):
        return run
    kept = {k: v for k, v in run.signals.items() if names is None or k in names}
    return replace(run, signals={k: np.asarray(v) for k, v in kept.items()})


def read_view(path: Any) -> Any:
    """A run file as its figures need it: a long run's signals every k-th sample
    (:func:`thinned`, read a chunk at a time), a short run's whole; the file is closed."""
    from labcli.storage import read_run

    run = read_run(path, lazy=True)
    try:
        for sub in (run, *run.runs):
            sub.signals = {
                k: thinned({k: v})[k] if is_long(len(v)) else np.asarray(v)
                for k, v in sub.signals.items()
            }
    finally:
        run.close()
    return run
