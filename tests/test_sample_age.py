"""The age of a board's sample, judged by the board's count (labcli.backends.sample_age)."""

from __future__ import annotations

import numpy as np
import pytest

from labcli.backends.sample_age import SampleAge


def _reads(rate, drift, first, pauses=(), seconds=60.0, latency=2e-5, seed=0):
    """When a program that keeps up reads each sample of a board whose crystal is off by
    ``drift`` and whose first sample comes ``first`` periods after its start, with the
    program paused ``(at sample, for s)``; returns the read times and the true ages."""
    rng = np.random.default_rng(seed)
    period = (1.0 + drift) / rate
    n = int(seconds * rate)
    taken = 10.0 + (np.arange(n) + first) * period  # the board's truth, on the PC's clock
    reads = np.empty(n)
    free = 0.0
    for k in range(n):
        free = max(free, taken[k]) + latency * rng.uniform(0.5, 1.5)
        for at, length in pauses:
            if k == at:
                free += length
        reads[k] = free
        free += 0.2 / rate  # the tick's work
    return reads, reads - taken


@pytest.mark.parametrize("drift", [0.005, -0.005, 1e-4])
@pytest.mark.parametrize("first", [0, 1])
def test_a_drifting_clock_and_a_late_first_sample_do_not_age_fresh_samples(drift, first):
    reads, truth = _reads(1000.0, drift, first)
    ages = SampleAge(1000.0)
    est = np.array([ages.read(k, t) for k, t in enumerate(reads)])
    # a minute at 0.5 %: the old estimate (t - t0 - kP) would be 300 ms off by now; the
    # drift over the 0.2 s window errs only to the safe side (an age too large)
    err = est - truth
    assert err.min() > -1e-4 and err.max() < 1e-3 * abs(drift) / 0.005 + 1e-4
    assert est.max() < 1.2e-3


def test_a_pause_ages_the_samples_it_left_waiting_by_as_much():
    reads, truth = _reads(1000.0, 0.005, 1, pauses=[(3000, 0.040), (9000, 0.012)], seconds=12)
    ages = SampleAge(1000.0)
    est = np.array([ages.read(k, t) for k, t in enumerate(reads)])
    err = est - truth
    assert err.min() > -1e-4 and err.max() < 1.1e-3  # never younger than it is
    assert est[3000] == pytest.approx(0.040, abs=1.1e-3)
    assert est[9000] == pytest.approx(0.012, abs=1.1e-3)
    assert ages.worst == pytest.approx(0.040, abs=1.1e-3)
    caught_up = 3000 + np.flatnonzero(est[3000:] < 0.0012)[0]
    assert 3040 <= caught_up < 3060  # the samples queued behind it, read one by one


@pytest.mark.parametrize("drift", [0.005, -0.005, 1e-4])
def test_a_pc_busy_for_longer_than_the_window_still_ages_its_samples(drift):
    """Read late for a whole 0.6 s (every sample 6 ms after it was taken: a PC kept busy
    all that time), the window's own smallest offset is late too; the drift-corrected
    reference of the past windows still sees each sample 6 ms old, at any drift."""
    rate = 1000.0
    reads, truth = _reads(rate, drift, 1, seconds=10)
    busy = slice(6000, 6600)
    reads[busy] += 0.006
    truth[busy] += 0.006
    ages = SampleAge(rate)
    est = np.array([ages.read(k, t) for k, t in enumerate(reads)])
    assert est[busy].min() > 0.006 - 2e-4  # 0.2 s window alone: 0 after the first 200
    assert ages.drift * rate == pytest.approx(drift, abs=2e-4)
    err = est - truth
    assert err.min() > -2e-4 and err[:6000].max() < 1.2e-3


def test_the_short_window_alone_would_miss_a_long_busy_stretch():
    """What the second reference is for: with no past windows kept, a long busy stretch
    reads as fresh once it has filled the window."""
    reads, _ = _reads(1000.0, 0.0, 1, seconds=10)
    reads[6000:6600] += 0.006
    ages = SampleAge(1000.0, history=0.0)  # no past windows: the window alone
    est = np.array([ages.read(k, t) for k, t in enumerate(reads)])
    assert est[6400] < 1e-3
