"""Step metrics of a record too long to hold in memory, read in chunks.

:func:`step_metrics_long` gives what :func:`labcli.analysis.step_metrics` gives on the
whole record, with the record read twice, a chunk at a time (an hour at 1 kHz is 3.6
million samples, 29 MB per signal). It does not approximate: it reduces the record to
the samples the metrics can depend on, and the same core measures the reduced record.

- Pass 1 reads the start, the tail (the last 10 % by time: the final value, the settled
  test and the steady-state error are taken over all of it), the first sample steps
  (the sample interval) and the quiet end whose second differences give the noise
  (:func:`labcli.analysis.noise_region`). A noisy record is smoothed chunk by chunk,
  each chunk read with half a window either side, so that every smoothed sample is the
  one the whole record's smoothing gives.
- Pass 2 knows the start and the final value, so each chunk's samples are measured in
  step sizes as the core measures them, and only these are kept: each chunk's greatest
  and least value (in step sizes and as recorded) and its greatest absolute value (the
  peak, overshoot, undershoot, range); the first samples at 10 % and 90 % of the step
  with the sample before each (the rise); the samples' extremes from the 90 % crossing
  on (settling min and max); the last sample outside the settling band and the one
  after it (the settling time); the whole tail; the first and last samples.

The reduced record has the same first and last times, so its tail is the same samples;
every index the core picks (an extreme, a first crossing, a last excursion) is a kept
sample with its neighbour where the core interpolates.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from labcli.analysis import (
    DT_SAMPLES,
    TAIL_SAMPLES_MIN,
    StepMetrics,
    first_metrics,
    noise_figures,
    noise_region,
    savgol,
    step_metrics_batch,
)

#: samples read at a time (512 kB per signal)
CHUNK = 2**16


class Samples(Protocol):
    """A one-dimensional record read by slices: an array, or an HDF5 dataset."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: Any) -> Any: ...


def chunks(n: int, size: int = CHUNK) -> Iterator[tuple[int, int]]:
    """``(start, stop)`` of consecutive chunks of ``size`` covering ``range(n)``.

    Examples
    --------
    >>> list(chunks(5, 2))
    [(0, 2), (2, 4), (4, 5)]
    """
    for a in range(0, n, size):
        yield a, min(a + size, n)


def _read(values: Samples, a: int, b: int) -> NDArray:
    return np.asarray(values[a:b], dtype=float)


class _Smoothed:
    """The record as :func:`labcli.analysis.step_metrics_batch` smooths it (a cubic
    Savitzky-Golay filter of ``window`` samples), a chunk at a time; the record itself
    where it is quiet (``window`` 0)."""

    def __init__(self, y: Samples, n: int, window: int) -> None:
        self.y, self.n, self.window = y, n, window

    def __getitem__(self, span: tuple[int, int]) -> NDArray:
        a, b = span
        if not self.window:
            return _read(self.y, a, b)
        h = self.window // 2
        lo, hi = max(0, a - h), min(self.n, b + h)
        # at least a whole window to fit (a chunk at an end of the record)
        lo, hi = max(0, min(lo, hi - self.window)), min(self.n, max(hi, lo + self.window))
        out = savgol(_read(self.y, lo, hi)[None], self.window, 3)[0]
        return out[a - lo : b - lo]


def _tail_indices(t: Samples, n: int, tail: float, size: int) -> NDArray:
    """The indices of the record's tail, as the core picks them."""
    t0, t_end = float(t[0]), float(t[n - 1])
    threshold = (1.0 - tail) * (t_end - t0)
    found = [a + np.flatnonzero((_read(t, a, b) - t0) >= threshold) for a, b in chunks(n, size)]
    idx = np.concatenate(found) if found else np.zeros(0, dtype=int)
    if len(idx) < TAIL_SAMPLES_MIN:
        idx = np.union1d(idx, np.arange(n - min(TAIL_SAMPLES_MIN, n - 1), n))
    return idx


def _gather(source: _Smoothed, idx: NDArray, n: int, size: int) -> NDArray:
    """``source``'s samples at the sorted indices ``idx``, read chunk by chunk."""
    out = np.empty(len(idx))
    for a, b in chunks(n, size):
        lo, hi = np.searchsorted(idx, [a, b])
        if hi > lo:
            out[lo:hi] = source[a, b][idx[lo:hi] - a]
    return out


def _kept(y: _Smoothed, n: int, start: float, final: float, band: float, size: int) -> set[int]:
    """The indices pass 2 keeps (the module's list), beyond the tail and the ends."""
    amplitude = final - start
    scale = (1.0 if amplitude >= 0 else -1.0) / (abs(amplitude) if abs(amplitude) > 1e-12 else 1.0)
    keep: set[int] = set()
    first = {0.1: None, 0.9: None}
    last_out = None
    for a, b in chunks(n, size):
        yc = y[a, b]
        s = yc - start  # as the core measures it, in step sizes
        s *= scale
        for i in (np.argmax(np.abs(yc)), np.argmax(s), np.argmin(s), np.argmax(yc), np.argmin(yc)):
            keep.add(a + int(i))
        for level, found in first.items():
            if found is None and (hit := s >= level).any():
                i = a + int(np.argmax(hit))
                first[level] = i
                keep.update((i, max(i - 1, 0)))
                if level == 0.9:  # its extremes from the crossing on
                    after = yc[i - a :]
                    keep.update((i + int(np.argmax(after)), i + int(np.argmin(after))))
        outside = np.abs(s - 1.0) > band
        if outside.any():
            last_out = a + len(s) - 1 - int(np.argmax(outside[::-1]))
    if last_out is not None:
        keep.update((last_out, min(last_out + 1, n - 1)))
    return keep


def step_metrics_long(
    t: Samples,
    y: Samples,
    reference: float | None = None,
    settling_band: float = 0.02,
    tail: float = 0.10,
    final: float | None = None,
    initial: float | None = None,
    discrete: bool = False,
    chunk: int = CHUNK,
) -> StepMetrics:
    """:func:`labcli.analysis.step_metrics` of a record read ``chunk`` samples at a time.

    Parameters
    ----------
    t, y
        Sample times [s] (increasing) and the response, as arrays or HDF5 datasets of
        the same length.
    reference, settling_band, tail, final, initial, discrete
        As :func:`labcli.analysis.step_metrics`.
    chunk
        Samples read at a time: the memory is a few chunks and the tail.

    Returns
    -------
    StepMetrics
        The metrics the whole record gives.

    Examples
    --------
    >>> import numpy as np
    >>> from labcli.analysis import step_metrics
    >>> t = np.arange(20_000) * 1e-3
    >>> y = 0.15 * (1 - np.exp(-4 * t) * np.cos(5 * t))
    >>> step_metrics_long(t, y, reference=0.15, chunk=1000) == step_metrics(t, y, 0.15)
    True
    """
    n = len(y)
    if n < 2 or len(t) != n:
        return StepMetrics(None, None, None, None, None, None, None)
    raw = _Smoothed(y, n, 0)
    tail_idx = _tail_indices(t, n, tail, chunk)
    start = float(initial) if initial is not None else float(y[0])
    quiet = noise_region(n)
    noisy, noise, window = noise_figures(
        _read(t, 0, DT_SAMPLES + 1),
        _read(y, quiet.start, quiet.stop)[None],
        np.array([_gather(raw, tail_idx, n, chunk).mean() - start]),
        n,
    )
    smoothed = _Smoothed(y, n, window if noisy[0] else 0)
    size = max(chunk, 4 * window)
    y_tail = _gather(smoothed, tail_idx, n, size)
    if noisy[0] and initial is None:
        start = float(smoothed[0, 1][0])
    aim = float(final) if final is not None else float(y_tail.mean())
    keep = _kept(smoothed, n, start, aim, settling_band, size)
    keep.update((0, n - 1, *range(max(0, n - TAIL_SAMPLES_MIN), n)))
    idx = np.union1d(np.fromiter(keep, dtype=int), tail_idx)
    batch = step_metrics_batch(
        _gather(_Smoothed(t, n, 0), idx, n, size),
        _gather(smoothed, idx, n, size)[None],
        reference,
        settling_band,
        tail,
        final,
        initial=initial,
        discrete=discrete,
        noise=(noisy, noise, window),
    )
    return first_metrics(batch, reference)
