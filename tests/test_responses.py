"""FrequencyResponse: the data, its bandwidth and peak against python-control, points in
and out, the chirp estimate, and its Bode figure."""

from __future__ import annotations

import control
import numpy as np
import pytest

from labcli.responses import COHERENCE_MIN, FrequencyResponse, chirp_response, log_grid
from labcli.signals import Chirp

W = log_grid(0.01, 1000.0, 4000)


def _of(sys, omega=W, label="model"):
    mag, phase, _ = control.frequency_response(sys, omega)
    return FrequencyResponse(omega, np.ravel(mag), np.degrees(np.ravel(phase)), label=label)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7, 1.0])
def test_bandwidth_and_peak_are_matlabs_on_second_order_systems(zeta):
    wn = 5.0
    sys = control.tf([wn**2], [1, 2 * zeta * wn, wn**2])
    fr = _of(sys)
    assert fr.bandwidth() == pytest.approx(control.bandwidth(sys), rel=1e-4)
    if zeta < 1 / np.sqrt(
        2
    ):  # a resonant peak at wn sqrt(1 - 2 zeta^2), of 1/(2 zeta sqrt(1 - zeta^2))
        assert fr.peak()[0] == pytest.approx(wn * np.sqrt(1 - 2 * zeta**2), rel=2e-3)
        assert fr.peak()[1] == pytest.approx(1 / (2 * zeta * np.sqrt(1 - zeta**2)), rel=1e-5)
    summary = fr.summary()
    assert summary["bandwidth"] == fr.bandwidth() and summary["peak_db"] == pytest.approx(
        20 * np.log10(fr.peak()[1])
    )


def test_a_response_that_never_falls_3_db_has_no_bandwidth():
    fr = _of(control.tf([1], [1 / 100.0, 1]), log_grid(0.1, 10.0, 50))
    assert fr.bandwidth() is None


def test_points_are_sorted_and_excluded_points_do_not_count():
    fr = FrequencyResponse(
        [5.0, 1.0, 2.0],
        [0.5, 1.0, 0.9],
        [-90.0, -10.0, -30.0],
        ("saturated", None, None),
        measured=True,
    )
    assert fr.omega.tolist() == [1.0, 2.0, 5.0] and fr.excluded == (None, None, "saturated")
    assert fr.included.tolist() == [True, True, False]
    assert fr.peak() == (1.0, 1.0)
    assert fr.bandwidth() is None  # the only point below -3 dB does not count
    with pytest.raises(ValueError, match="same length"):
        FrequencyResponse([1.0, 2.0], [1.0], [0.0, 0.0])


def test_points_round_trip_through_json_dicts():
    stored = [
        {"omega": 2.0, "gain": 0.8, "phase_deg": -40.0, "excluded": None, "residual": 0.01},
        {"omega": 1.0, "gain": None, "phase_deg": None, "excluded": None},
        None,
        {"omega": 5.0, "gain": 0.3, "phase_deg": -100.0, "excluded": "fit residual 0.2"},
    ]
    fr = FrequencyResponse.from_points(stored)
    assert fr.measured and fr.omega.tolist() == [1.0, 2.0, 5.0]
    assert fr.excluded == ("no fit", None, "fit residual 0.2")
    out = fr.points()
    assert (
        out[1] == stored[0] and out[0]["gain"] is None and out[2]["excluded"] == "fit residual 0.2"
    )
    assert FrequencyResponse.from_points(out).points() == out


def test_at_interpolates_on_a_log_scale():
    sys = control.tf([1], [1 / 10.0, 1])
    fr = _of(sys, log_grid(0.1, 100.0, 300))
    gain, phase = fr.at(7.0)
    mag, ph, _ = control.frequency_response(sys, [7.0])
    assert gain == pytest.approx(float(np.ravel(mag)[0]), rel=1e-3)
    assert phase == pytest.approx(float(np.degrees(np.ravel(ph)[0])), abs=0.05)


def _chirp_record(sys, disturbance=0.0):
    """A 40 s chirp from 0.5 to 20 rad/s through ``sys``, plus a cart disturbance of
    ``disturbance`` [m] at 12 rad/s that the reference does not explain."""
    c = Chirp(0.05, 0.5, 20.0, 40.0)
    t = np.arange(0.0, 42.0, 1e-3)
    r = c.values(t)
    y = control.forced_response(sys, t, r).outputs
    return t, r, y + disturbance * np.sin(12.0 * t + 0.3)


def test_a_chirp_gives_the_systems_response_over_the_band():
    sys = control.tf([26.0], [1, 7.18, 26.0])
    t, r, y = _chirp_record(sys)
    fr = chirp_response(t, r, y, (0.5, 20.0))
    gain = np.ravel(control.frequency_response(sys, fr.omega)[0])
    assert fr.measured and len(fr) >= 25
    assert np.abs(fr.gain_db - 20 * np.log10(gain)).max() < 0.3
    assert all(e is None for e in fr.excluded)
    assert fr.bandwidth() == pytest.approx(control.bandwidth(sys), rel=0.02)


def test_where_a_disturbance_drowns_the_response_the_points_are_excluded_by_coherence():
    sys = control.tf([26.0], [1, 7.18, 26.0])
    t, r, y = _chirp_record(sys, disturbance=0.02)
    fr = chirp_response(t, r, y, (0.5, 20.0))
    coherence = np.array([e["coherence"] for e in fr.extra])
    low = coherence < COHERENCE_MIN
    assert low.any()
    # only around the disturbance's 12 rad/s, and each said
    assert np.all(np.abs(np.log(fr.omega[low] / 12.0)) < np.log(1.5))
    assert all(fr.excluded[i].startswith("coherence") for i in np.flatnonzero(low))
    assert coherence[fr.omega < 5.0].min() > 0.95


def test_plot_draws_the_model_and_the_measured_points():
    model = _of(control.tf([26.0], [1, 7.18, 26.0]), log_grid(0.1, 100.0, 200))
    measured = FrequencyResponse([1.0, 2.0, 5.0], [1.0, 0.99, 0.72], [-16, -33, -88], measured=True)
    fig = model.plot(measured, title="t")
    gain_axis = fig.axes[0]
    assert gain_axis.get_title() == "t" and len(gain_axis.lines) >= 2
    points = [line for line in gain_axis.lines if line.get_marker() == "o"]
    assert points and list(points[0].get_xdata()) == [1.0, 2.0, 5.0]
