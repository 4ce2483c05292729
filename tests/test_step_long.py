"""Step metrics of a long record read in chunks equal those of the whole record."""

from __future__ import annotations

import numpy as np
import pytest

from labcli.analysis import NOISE_SAMPLES_MAX, step_metrics
from labcli.step_long import chunks, step_metrics_long

RNG = np.random.default_rng(7)
T = np.arange(120_000) * 1e-3  # two minutes at 1 kHz
RESPONSE = 0.15 * (1 - np.exp(-4 * T) * np.cos(5 * T))


class Sliced:
    """A record that can only be read by slices, and says the longest slice read."""

    def __init__(self, values: np.ndarray) -> None:
        self.values, self.longest = values, 0

    def __len__(self) -> int:
        return len(self.values)

    def __getitem__(self, index):
        if isinstance(index, slice):
            a, b, _ = index.indices(len(self.values))
            self.longest = max(self.longest, b - a)
        return self.values[index]


RECORDS = {
    "clean": (T, RESPONSE, {"reference": 0.15}),
    "noisy": (T, RESPONSE + RNG.normal(0, 1e-4, len(T)), {"reference": 0.15}),
    "quantised": (T, np.round(RESPONSE / 2.2e-5) * 2.2e-5, {"reference": 0.15}),
    "downward and noisy": (T, -RESPONSE + RNG.normal(0, 3e-4, len(T)), {"reference": -0.15}),
    "given final and initial": (
        T,
        0.01 + RESPONSE + RNG.normal(0, 1e-4, len(T)),
        {"reference": 0.16, "final": 0.16, "initial": 0.01},
    ),
    "never settles": (T, RESPONSE + 0.02 * np.sin(0.3 * T), {"reference": 0.15}),
    "creeps (no reference)": (T, RESPONSE * (1 + 1e-3 * T), {}),
    "discrete": (T[:4000], RESPONSE[:4000], {"reference": 0.15, "discrete": True}),
    "never moves": (T, np.zeros_like(T), {"reference": 0.15}),
    "a few samples": (T[:6], RESPONSE[:6], {"reference": 0.15}),
    "a 5 % band": (T, RESPONSE, {"reference": 0.15, "settling_band": 0.05}),
}


@pytest.mark.parametrize("name", list(RECORDS))
@pytest.mark.parametrize("chunk", [997, 8192])
def test_the_chunked_metrics_are_the_whole_record_s(name: str, chunk: int, same_metrics) -> None:
    t, y, kw = RECORDS[name]
    whole = step_metrics(t, y, **kw).to_dict()
    same_metrics(step_metrics_long(t, y, chunk=chunk, **kw).to_dict(), whole)


def test_a_long_record_is_read_a_chunk_at_a_time() -> None:
    """Nothing but a chunk (with half a smoothing window either side), the tail and the
    quiet end is read at once: not the whole record."""
    n = 1_000_000
    t = np.arange(n) * 1e-3
    y = 0.15 * (1 - np.exp(-4 * t) * np.cos(5 * t)) + RNG.normal(0, 1e-4, n)
    ts, ys = Sliced(t), Sliced(y)
    long = step_metrics_long(ts, ys, reference=0.15, chunk=4096)
    assert long == step_metrics(t, y, reference=0.15)
    assert long.rise_time == pytest.approx(0.2331, abs=1e-3)
    assert ys.longest <= NOISE_SAMPLES_MAX < n // 2
    assert ts.longest <= 2**16 + 1


def test_chunks_cover_the_record_once() -> None:
    spans = list(chunks(10, 3))
    assert spans == [(0, 3), (3, 6), (6, 9), (9, 10)]
    assert list(chunks(0, 3)) == []
