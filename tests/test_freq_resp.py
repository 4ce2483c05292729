"""freq-resp: the cart's closed-loop frequency response, measured against the model's.

The model's numbers are checked against python-control; the measured response on the
ideal virtual rig (no friction, no noise) against the model within what a 1 kHz sampled
loop allows; on the shipped rig, the points the voltage limit spoils are left out.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from conftest import IDEAL

from labcli.model import cart_transfer_function
from labcli.params import load_params
from labcli.storage import read_run


def _closed_loop(controller):
    num, den = cart_transfer_function(load_params().plant)
    return control.feedback(controller * control.tf(num, den), 1)


P_LOOP = _closed_loop(control.tf([16.2], [1]))
PD_LOOP = _closed_loop(control.tf([5.62, 5.62 * 12.0], [1 / 200.0, 1]))


def _model(loop, omegas):
    mag, phase, _ = control.frequency_response(loop, omegas)
    return np.asarray(mag).ravel(), np.degrees(np.asarray(phase).ravel())


def test_the_pre_lab_gives_python_controls_bandwidth_and_points(cli):
    r = cli("freq-resp", "--no-run", "--json")
    assert r.code == 0, r.err
    doc = r.json
    assert doc["design"]["controller"] == "P" and doc["design"]["K"] == 16.2
    assert doc["predicted"]["bandwidth"] == pytest.approx(control.bandwidth(P_LOOP), rel=1e-4)
    points = doc["predicted"]["frequency_response"]
    omegas = [p["omega"] for p in points]
    assert omegas == [1.0, 2.0, 5.0, 10.0]  # the sheet's default frequencies
    gain, phase = _model(P_LOOP, omegas)
    assert np.allclose([p["gain"] for p in points], gain, rtol=1e-9)
    assert np.allclose([p["phase_deg"] for p in points], phase, atol=1e-7)


def test_pd_with_a_chirp_predicts_over_the_band(cli):
    r = cli(
        "freq-resp", "--kd", "5.62", "--zero", "12", "--chirp", "0.5:20rad/s", "--no-run", "--json"
    )
    assert r.code == 0, r.err
    doc = r.json
    assert doc["design"]["controller"] == "PD" and doc["design"]["chirp"] == [0.5, 20.0]
    assert doc["predicted"]["bandwidth"] == pytest.approx(control.bandwidth(PD_LOOP), rel=1e-4)
    # the peak of the PD loop (a gain of 1.019 near 4.7 rad/s)
    w = np.logspace(-1, 2, 30001)
    gain, _ = _model(PD_LOOP, w)
    assert doc["predicted"]["peak_gain"] == pytest.approx(gain.max(), rel=1e-4)
    assert doc["predicted"]["peak_omega"] == pytest.approx(w[np.argmax(gain)], rel=0.01)
    points = doc["predicted"]["frequency_response"]
    assert points[0]["omega"] == pytest.approx(0.5) and points[-1]["omega"] == pytest.approx(20)


def test_sine_runs_on_the_ideal_rig_measure_the_models_gain_and_phase(cli, tmp_path):
    r = cli(
        "freq-resp", "--params", str(IDEAL), "--omega", "1,3,8rad/s", "--out", "fr.h5", "--json"
    )
    assert r.code == 0, r.err
    doc = r.json
    measured = doc["measured"]["frequency_response"]
    assert [m["omega"] for m in measured] == [1.0, 3.0, 8.0]
    gain, phase = _model(P_LOOP, [1.0, 3.0, 8.0])
    # the loop is sampled at 1 kHz: a lag of about half a tick, 0.23 deg at 8 rad/s
    assert np.allclose([m["gain"] for m in measured], gain, rtol=0.01)
    assert np.allclose([m["phase_deg"] for m in measured], phase, atol=1.0)
    assert all(m["excluded"] is None for m in measured)
    # the file holds one run per frequency, and analyze finds what the run measured
    run = read_run(tmp_path / "fr.h5")
    assert [sub.attrs["settings"]["omega"] for sub in run.runs] == [1.0, 3.0, 8.0]
    a = cli("analyze", "fr.h5", "--json")
    assert a.code == 0 and a.json[0]["metrics"] == doc["measured"]


def test_a_chirp_on_the_ideal_rig_measures_the_bandwidth(cli):
    r = cli("freq-resp", "--params", str(IDEAL), "--chirp", "0.5:20rad/s", "--no-save", "--json")
    assert r.code == 0, r.err
    doc = r.json
    assert doc["measured"]["bandwidth"] == pytest.approx(control.bandwidth(P_LOOP), rel=0.03)
    points = [p for p in doc["measured"]["frequency_response"] if p["excluded"] is None]
    assert len(points) >= 20
    gain, _ = _model(P_LOOP, [p["omega"] for p in points])
    db = 20 * np.log10([p["gain"] for p in points]) - 20 * np.log10(gain)
    assert np.abs(db).max() < 0.5
    assert min(p["coherence"] for p in points) > 0.95


def test_points_taken_at_the_voltage_limit_are_left_out_and_said(cli):
    r = cli(
        "freq-resp", "--kd", "5.62", "--zero", "12", "--chirp", "0.5:20rad/s", "--no-save", "--json"
    )
    assert r.code == 0, r.err
    doc = r.json
    points = doc["measured"]["frequency_response"]
    spoiled = [p for p in points if p["excluded"]]
    assert spoiled and all("at the 6 V limit" in p["excluded"] for p in spoiled)
    assert min(p["omega"] for p in spoiled) > 5.0  # the PD asks for more than 6 V up high
    assert all(p["saturated_share"] <= 0.01 for p in points if not p["excluded"])
    # a bandwidth the measurement cannot show is not invented
    assert doc["measured"]["bandwidth"] is None


def test_the_figure_is_the_bode_of_the_model_and_the_measured_points(cli, tmp_path):
    from test_plotting import _image, _pixels

    r = cli("freq-resp", "--omega", "1,2,5", "--no-save", "--plot", "bode.png")
    assert r.code == 0, r.err
    image = _image(tmp_path / "bode.png")
    assert _pixels(image, "tab:orange") > 1500  # the model's gain and phase
    assert _pixels(image, "tab:blue") > 150  # the measured points
    r = cli("freq-resp", "--no-run", "--plot", "pre.png")
    assert r.code == 0, r.err
    pre = _image(tmp_path / "pre.png")
    assert _pixels(pre, "tab:orange") > 1500 and _pixels(pre, "tab:blue") < 20


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--k", "10", "--kd", "3"], "--k goes with P control; give --kd and --zero for PD"),
        (["--pole", "100"], "--pole goes with PD control (--kd, --zero)"),
        (["--omega", "1", "--chirp", "1:5"], "--omega and --chirp are two ways to measure"),
        (["--chirp", "20:0.5"], "the band's low end must be positive and below its high end"),
        (["--chirp", "5"], "is not a band; write low:high"),
        (["--omega", "400rad/s"], "a frequency lies in (0, 314.2] rad/s"),
        (["--omega", "100rad/s", "--rate", "200Hz"], "a frequency lies in (0, 62.83] rad/s"),
        (["--omega", "1,,2"], "'1,,2' has an empty item"),
        (
            ["--chirp", "0.5:20rad/s", "--duration", "1s"],
            "--duration: a chirp from 0.5 rad/s sweeps for at least one period of it (12.57 s),"
            " then holds 2 s at 20 rad/s: give at least 14.57s, got 1 s",
        ),
        (  # the second case: it ran, then aborted on a non-finite u_cmd
            ["--chirp", "0.5:20rad/s", "--duration", "2s"],
            "give at least 14.57s, got 2 s",
        ),
        (["--k", "-1"], "--k: the gain must be positive"),
        (["--amp", "0"], "--amp: the amplitude must not be zero"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(cli, args, message):
    r = cli("freq-resp", *args, "--no-run")
    assert r.code == 2, (r.out, r.err)
    assert r.err.count("\n") == 1 and message in r.err and "Traceback" not in r.err
