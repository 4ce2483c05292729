"""Lab 3 part A on the simulator: the simulated hand, the result, the file, --save-params."""

import math

import pytest

from labcli.errors import UsageError
from labcli.experiment import RunOptions
from labcli.labs.calibrate_encoder import calibrated_params, minimum_jerk, run_calibrate
from labcli.params import dump_params, load_params
from labcli.storage import read_run

KEYS = {"counts_per_m", "counts_per_cm", "counts_per_rev", "error_percent"}


def test_cart_calibration_is_close_to_nominal_and_stores_every_trial(params, tmp_path):
    opts = RunOptions(params=params, out=tmp_path / "cal.h5", seed=3)
    r = run_calibrate(opts, length=0.2794, trials=3)
    m = r.measured
    assert r.status == "complete" and KEYS <= set(m)
    assert abs(m["error_percent"]) < 1.0  # the course: under 1 % from nominal
    assert m["counts_per_cm"] == pytest.approx(m["counts_per_m"] / 100)
    assert m["counts_per_rev"] == pytest.approx(m["counts_per_m"] * 2 * math.pi * 0.01482975)
    assert len(m["trials"]) == 3 and all(KEYS <= set(t) for t in m["trials"])
    assert len({t["counts"] for t in m["trials"]}) > 1  # each trial's hand errs differently
    run = read_run(tmp_path / "cal.h5")
    assert [s.attrs["label"] for s in run.runs] == ["trial 1", "trial 2", "trial 3"]
    assert all(len(s.signals["t"]) == 5000 for s in run.runs)
    assert run.metrics["counts_per_rev"] == pytest.approx(m["counts_per_rev"])
    trial = run.runs[0]
    assert trial.signals["counts"][0, 0] == 0  # zeroed at the start of each trial
    assert trial.signals["u"].max() == 0.0  # the motor stays unpowered


def test_pendulum_calibration_counts_per_radian(params):
    r = run_calibrate(
        RunOptions(params=params, no_save=True), angle=2 * math.pi, channel="pendulum"
    )
    assert r.measured["counts_per_rad"] == pytest.approx(651.9, rel=0.02)
    assert r.measured["direction"] == -1  # counts down as theta grows (LABBOOK wiring)


def test_saved_parameters_carry_the_calibration(params, tmp_path):
    opts = RunOptions(params=params, no_save=True)
    r = run_calibrate(opts, length=0.2794)
    new = calibrated_params(opts, r)
    f = tmp_path / "rig.toml"
    f.write_text(dump_params(new))
    again = load_params(f)
    assert again.rig.cart_counts_per_m == pytest.approx(r.measured["counts_per_m"])
    assert again.plant == params.plant


def test_no_run_gives_the_nominal_conversion(params):
    r = run_calibrate(RunOptions(params=params, no_run=True), length=0.2794)
    assert r.predicted["counts_per_rev"] == pytest.approx(4096)
    assert r.predicted["counts_per_cm"] == pytest.approx(439.59, abs=0.01)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"length": 0.0}, "--length: the distance moved must be positive"),
        ({"length": 0.5}, "more than the cart may travel"),
        ({"trials": 0}, "--trials: from 1 to 100 trials, got 0"),
    ],
)
def test_bad_input(params, kwargs, message):
    with pytest.raises(UsageError, match=message):
        run_calibrate(RunOptions(params=params, no_save=True), **kwargs)


def test_minimum_jerk_path_is_smooth_and_ends_at_the_distance():
    path = minimum_jerk(0.3, 1.0, 2.0)
    assert path(0.5) == 0.0 and path(3.5) == pytest.approx(0.3)
    assert path(2.0) == pytest.approx(0.15)
