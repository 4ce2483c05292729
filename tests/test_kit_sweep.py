"""kit.sweep: one sine run per frequency, planned, fitted and gathered."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labcli.errors import UsageError
from labcli.labs.kit.sweep import (
    MAX_RUNS,
    excluded_notes,
    measured_response,
    plan_sweep,
    sine_point,
    sweep_points,
)
from labcli.storage import Run


def test_a_sweep_plans_one_labelled_run_per_frequency():
    sweep = plan_sweep(0.1, [1.0, 2.0, 5.0], transient=4.0, periods=3, rate=1000.0)
    assert sweep.duration == pytest.approx(4.0 + 3 * 2 * math.pi + 0.2)
    assert [r.omega for r in sweep.references] == [1.0, 2.0, 5.0]
    plans = sweep.plans()
    assert [p.label for p in plans] == ["omega=1 rad/s", "omega=2 rad/s", "omega=5 rad/s"]
    assert plans[2].settings == {"omega": 5.0, "amp": 0.1}
    assert plan_sweep(0.1, [1.0], 4.0, 3, 1000.0, duration=9.0).duration == 9.0


@pytest.mark.parametrize(
    ("amp", "omegas", "message"),
    [
        (0.1, [], "--omega: give at least one frequency"),
        (0.1, [0.0], "--omega: a frequency lies in (0, 314.2] rad/s"),
        (0.1, [315.0], "got 315 rad/s"),
        (0.1, [1.0] * (MAX_RUNS + 1), f"at most {MAX_RUNS} frequencies in one file"),
        (0.0, [1.0], "--amp: the amplitude must not be zero"),
    ],
)
def test_a_bad_sweep_is_refused(amp, omegas, message):
    with pytest.raises(UsageError, match=message.replace("(", r"\(").replace(")", r"\)")):
        plan_sweep(amp, omegas, 4.0, 3, 1000.0)


def _run(omega, gain, phase, transient=1.0, settings=True, vmax=6.0, u_peak=1.0):
    t = np.arange(0.0, 8.0, 1e-3)
    ref = 0.1 * np.sin(omega * t)
    x = gain * 0.1 * np.sin(omega * t + math.radians(phase))
    u = u_peak * np.sin(omega * t)
    attrs = {
        "design": {"transient": transient},
        "params": {"rig": {"vmax": vmax}},
        "settings": {"omega": omega} if settings else {},
        "reference": [{"kind": "sine", "amplitude": 0.1, "omega": omega}],
    }
    return Run(None, attrs, {"t": t, "ref": ref, "x": x, "u": u}, {}, {}, {})


def test_a_sine_run_gives_its_gain_and_phase():
    point = sine_point(_run(5.0, 0.7, -60.0))
    assert point["omega"] == 5.0 and point["excluded"] is None
    assert point["gain"] == pytest.approx(0.7, rel=1e-6)
    assert point["phase_deg"] == pytest.approx(-60.0, abs=1e-4)
    # the frequency from the one stored sine reference when the settings do not say it
    assert sine_point(_run(5.0, 0.7, -60.0, settings=False))["omega"] == 5.0


def test_a_saturated_run_is_left_out_and_said():
    point = sine_point(_run(5.0, 0.7, -60.0, u_peak=9.0))
    assert "at the 6 V limit" in point["excluded"]
    notes = excluded_notes([point, None, {"omega": 1.0, "excluded": None}])
    assert notes == [
        f"omega = 5 rad/s: left out of the comparison with the model: {point['excluded']}"
    ]


def test_the_points_of_a_file_keep_the_order_and_say_a_failed_fit():
    per_run = [{"frequency_response": {"omega": 1.0, "gain": 1.0, "phase_deg": -10.0}}, {}]
    points = sweep_points(per_run, [1.0, 2.0])
    assert points[1] == {"omega": 2.0, "gain": None, "phase_deg": None, "residual": None}
    fr = measured_response(points)
    assert fr.omega.tolist() == [1.0, 2.0] and fr.excluded == (None, "no fit")
