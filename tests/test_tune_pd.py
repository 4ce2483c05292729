"""Lab 4 on the model and the simulator: PD design, Kd search, every reference signal."""

import numpy as np
import pytest
from conftest import IDEAL

from labcli.errors import UsageError
from labcli.experiment import RunOptions
from labcli.labs.tune_pd import INPUTS, make_reference, run_tune_pd
from labcli.params import load_params
from labcli.storage import read_run


def test_lab_book_prediction(params):
    r = run_tune_pd(RunOptions(params=params, no_run=True), Kd=5.62, zero=12.0)
    assert r.predicted["rise_time"] == pytest.approx(0.1415, abs=0.002)
    assert r.predicted["overshoot"] == pytest.approx(5.31, abs=0.05)
    assert r.design["Kp"] == pytest.approx(5.62 * 12)


def test_search_reports_an_interval_or_none_per_zero(params):
    zeros = [("12", 12.0), ("15", 15.0), ("25", 25.0)]
    r = run_tune_pd(
        RunOptions(params=params, no_run=True), search=True, zeros=zeros, os_max=5.0, tr_max=0.2
    )
    kd = r.design["kd_range"]
    assert set(kd) == {"12", "15", "25"}
    low, high = kd["12"]
    assert 2 <= low < high < 5.62  # 5.62 overshoots by 5.31 %
    assert r.design["feasible"]
    assert all(v is None or v[0] <= v[1] for v in kd.values())


@pytest.mark.parametrize("kind", INPUTS)
def test_every_reference_runs_on_the_simulator_and_is_saved(params, tmp_path, kind):
    path = tmp_path / f"{kind}.h5"
    r = run_tune_pd(RunOptions(params=params, out=path), input_kind=kind)
    assert r.status == "complete" and r.measured
    run = read_run(path)
    assert run.attrs["reference"]["kind"] == kind
    assert len(run.signals["ref"]) == len(run.predicted["x"])
    key = "rise_time" if kind == "step" else "rms_error"
    assert r.measured[key] is not None and r.predicted[key] is not None


def test_sine_gain_and_phase_measured_beside_the_model(params):
    r = run_tune_pd(RunOptions(params=params, no_save=True), input_kind="sine")
    p, m = r.predicted, r.measured
    assert m["gain"] == pytest.approx(p["gain"], rel=0.1)
    assert m["phase_deg"] == pytest.approx(p["phase_deg"], abs=8)
    assert m["residual"] < 0.05 and m["periods"] >= 4


def test_discrete_controller_on_the_ideal_rig_tracks_the_continuous_model():
    # a small step keeps the derivative kick below 6 V, so the loop stays linear
    ideal = load_params(IDEAL)
    r = run_tune_pd(RunOptions(params=ideal, no_save=True), Kd=5.62, zero=12.0, amp=0.005)
    assert r.measured["rise_time"] == pytest.approx(r.predicted["rise_time"], abs=0.003)
    assert r.measured["overshoot"] == pytest.approx(r.predicted["overshoot"], abs=0.3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"zero": -3.0}, "--zero: the zero a (at s = -a) must be positive (1/s), got -3"),
        ({"pole": 0.0}, "--pole: the filtering pole p must be positive (1/s), got 0"),
        ({"Kd": -1.0}, "--kd: the derivative gain must be positive"),
    ],
)
def test_bad_controller(params, kwargs, message):
    with pytest.raises(UsageError, match=message.replace("(", r"\(").replace(")", r"\)")):
        run_tune_pd(RunOptions(params=params, no_run=True), **kwargs)


def test_reference_defaults_and_duty_check():
    p = make_reference("pulse")
    assert (p.amplitude, p.period, p.duty) == (0.075, 3.0, 0.5)
    s = make_reference("sine")
    assert s.amplitude == 0.1 and s.omega == pytest.approx(2 * np.pi)
    with pytest.raises(
        UsageError, match="--duty: the duty cycle lies strictly between 0 and 100 %, got 150 %"
    ):
        make_reference("pulse", duty=1.5)


def test_the_help_examples_figures_are_the_models(cli):
    import re

    r = cli("tune-pd", "--help")
    text = " ".join(r.out.split())  # the help is wrapped to the terminal's width
    found = re.search(
        r"--kd 5\.62 --zero 12 --no-run \(the model: tr ([\d.]+) s, Mp ([\d.]+) %", text
    )
    tr, mp = map(float, found.groups())
    predicted = cli("tune-pd", "--kd", "5.62", "--zero", "12", "--no-run", "--json").json
    assert f"{predicted['predicted']['rise_time']:.4f}" == f"{tr:.4f}"
    assert f"{predicted['predicted']['overshoot']:.2f}" == f"{mp:.2f}"


def test_the_robust_search_shows_the_pre_lab_zero_hopeless_and_finds_one_that_works(cli):
    """Issue 39's seed: on the course rig with its gain, mass, damping and friction each
    within 10 %, the pre-lab zero at 12 meets tr <= 0.2 s and Mp <= 5 % on no rig; at 25
    a larger Kd meets it on most, the group's Kd = 4.7 on far fewer."""
    scatter = []
    for key in ("sim.actuator_gain", "plant.M", "sim.cart_viscous_damping"):
        scatter += ["--scatter", f"{key}=10%"]
    r = cli(
        "tune-pd", "--search", "--zero", "12,25", "--kd-range", "4.7,8", "--design-model",
        "robust", *scatter, "--scatter", "sim.cart_coulomb_friction=10%", "--robust", "60",
        "--json",
    )  # fmt: skip
    assert r.code == 0, r.err
    robust = r.json["design"]["robust"]
    p = {(c["zero"], c["Kd"]): c["p_meet"] for c in robust["candidates"]}
    assert p[(12.0, 4.7)] == 0 and p[(12.0, 8.0)] == 0
    assert p[(25.0, 8.0)] >= 0.7 and p[(25.0, 4.7)] <= 0.6 and p[(25.0, 4.7)] < p[(25.0, 8.0)]
    assert robust["per_zero"]["12"] is None and robust["per_zero"]["25"]["Kd"] == 8.0
    assert robust["best"]["zero"] == 25.0 and robust["rigs"] == 60
