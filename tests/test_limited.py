"""The limited prediction: the loop as it runs (sampled, Tustin, the 6 V limit, the
nonlinear model) on the ideal rig, against runs on the ideal rig and the linear model."""

import h5py
import numpy as np
import pytest

from labcli.experiment import RunOptions
from labcli.labs.step_p import run_step_p
from labcli.labs.tune_pd import run_tune_pd
from labcli.limited import ideal_params, simulate_ideal

METRICS = ("rise_time", "settling_time", "overshoot", "peak", "peak_time")


def _close(limited, measured, rel=0.01):
    for name in METRICS:
        assert limited[name] == pytest.approx(measured[name], rel=rel), name


@pytest.mark.parametrize("K", [16.2, 29.3, 70.0])
def test_p_limited_prediction_is_what_the_ideal_rig_does(ideal, K):
    r = run_step_p(RunOptions(params=ideal, no_save=True), K=K)
    assert r.status == "complete"
    _close(r.predicted_limited, r.measured)


@pytest.mark.parametrize(("Kd", "zero"), [(4.7, 12.0), (5.0, 12.0), (4.7, 25.0), (5.0, 25.0)])
def test_pd_limited_prediction_is_what_the_ideal_rig_does(ideal, Kd, zero):
    r = run_tune_pd(RunOptions(params=ideal, no_save=True), Kd=Kd, zero=zero)
    assert r.status == "complete"
    _close(r.predicted_limited, r.measured)


def test_the_linear_model_misses_what_the_limit_does(ideal):
    # the figures: Kd = 5, a = 12 predicted 0.157 s / 4.97 %, run 0.237 s / 2.38 %
    r = run_tune_pd(RunOptions(params=ideal, no_save=True), Kd=5.0, zero=12.0)
    assert r.predicted["rise_time"] == pytest.approx(0.157, abs=1e-3)
    assert r.predicted["overshoot"] == pytest.approx(4.97, abs=0.01)
    assert r.measured["rise_time"] == pytest.approx(0.237, abs=1e-3)
    assert r.measured["overshoot"] == pytest.approx(2.38, abs=0.01)
    assert r.predicted_limited["u_cmd_max"] > 100  # Kd p step through Tustin: 137 V asked
    assert r.predicted_limited["saturated_time"] > 0
    assert any(note.startswith("the design saturates: it asks for up to 137 V") for note in r.notes)
    # P at K = 70: 0.130 s / 32.3 % predicted, 0.156 s / 28.3 % run
    p = run_step_p(RunOptions(params=ideal, no_run=True), K=70.0)
    assert p.predicted["overshoot"] == pytest.approx(32.3, abs=0.05)
    assert p.predicted_limited["overshoot"] == pytest.approx(28.3, abs=0.05)
    assert p.predicted_limited["rise_time"] == pytest.approx(0.156, abs=1e-3)


def test_a_design_within_the_limit_says_nothing_of_saturation(ideal):
    r = run_step_p(RunOptions(params=ideal, no_run=True), K=16.2)
    assert r.predicted_limited["saturated_time"] == 0.0
    assert not any("saturates" in note for note in r.notes)


def test_the_limited_search_matches_a_grid_of_ideal_rig_runs(ideal):
    # high gains, where the 6 V limit slows the rise and trims the overshoot
    gains = list(np.round(np.arange(30.0, 90.0 + 1e-9, 1.0), 6))
    r = run_step_p(
        RunOptions(params=ideal, no_save=True),
        sweep=gains,
        run_sweep=True,
        os_max=25.0,
        tr_max=0.16,
    )
    on_rig = r.measured["bounds"]  # the gains whose ideal-rig runs met each limit
    assert r.design["limited"]["bounds"] == on_rig
    assert on_rig["overshoot"] is not None and on_rig["rise_time"] is not None
    # and the linear model's answer is another one
    assert r.design["bounds"] != on_rig
    for entry in r.extra["sweep"]:
        _close(entry["predicted_limited"], entry["measured"], rel=1e-6)


def test_the_pd_limited_search_interval_is_where_ideal_rig_runs_meet_the_spec(ideal):
    r = run_tune_pd(RunOptions(params=ideal, no_run=True), search=True, zeros=[("15", 15.0)])
    low, high = r.design["limited"]["kd_range"]["15"]
    assert r.design["kd_range"]["15"] is None  # no Kd meets Lab 4's spec on the linear model
    spec = {"tr_max": 0.2, "os_max": 5.0}

    def meets(kd):
        m = run_tune_pd(RunOptions(params=ideal, no_save=True), Kd=kd, zero=15.0).measured
        return m["rise_time"] <= spec["tr_max"] and m["overshoot"] <= spec["os_max"]

    assert meets(low) and meets(high)
    assert not meets(round(low - 0.01, 6))


def test_search_for_no_overshoot_finds_the_gain_below_critical_damping(cli):
    r = cli(
        "step-p", "--search", "--os-max", "0%", "--tr-max", "1s", "--k-range", "1:30:0.1",
        "--no-run", "--json",
    )  # fmt: skip
    assert r.code == 0 and r.json["design"]["K"] == 8.0  # critical damping at K = 8.03


def test_design_model_limited_runs_the_limited_answer(cli):
    r = cli("step-p", "--search", "--os-max", "0%", "--tr-max", "1s", "--k-range", "1:30:0.1",
            "--design-model", "limited", "--no-run", "--json")  # fmt: skip
    d = r.json["design"]
    assert r.code == 0 and d["design_model"] == "limited"
    # on a record long enough to show the peaks, the limited loop's answer is the linear
    # one's: 8.8 (the answer of the 3 s record) overshoots by 0.0045 % at about 3.3 s
    assert d["K"] == d["limited"]["K"] == 8.0
    bad = cli("step-p", "--search", "--design-model", "exact")
    assert bad.code == 2
    assert bad.err.strip() == (
        "labcli: error: --design-model: 'exact' is not one of linear, limited, rig, robust"
    )


def test_the_run_file_holds_the_limited_prediction(cli, tmp_path):
    r = cli("step-p", "--k", "70", "--params", "ideal", "--out", "k70.h5", "--json")
    assert r.code == 0
    with h5py.File(tmp_path / "k70.h5") as f:
        group = f["predicted_limited"]
        assert set(group) == {"t", "x", "u", "u_cmd", "ref"}
        assert np.abs(group["u"][()]).max() == pytest.approx(6.0)
        assert np.abs(group["u_cmd"][()]).max() == pytest.approx(10.5)
        np.testing.assert_allclose(group["x"][()], f["signals/x"][()], atol=1e-12)
    from labcli.storage import read_run

    run = read_run(tmp_path / "k70.h5")
    assert run.attrs["predicted_limited_metrics"]["overshoot"] == pytest.approx(28.27, abs=0.01)
    assert set(run.predicted_limited) == {"t", "x", "u", "u_cmd", "ref"}


def test_ideal_params_keep_the_plant_and_rig_and_drop_the_realism(params):
    ideal = ideal_params(params)
    assert ideal.plant == params.plant and ideal.rig == params.rig
    assert ideal.sim.cart_coulomb_friction == 0 and not ideal.sim.encoder_quantisation


def test_a_rig_stopped_by_the_supervisor_has_no_metrics(ideal):
    from labcli.controllers import ProportionalController

    # a gain of -5 V/m drives the cart away: the supervisor ends that rig where it could
    # still coast to rest short of the end stop
    runs = simulate_ideal(ideal, ProportionalController(np.array([16.2, -5.0])),
                          lambda t: 0.15, 1000, 3.0, n=2)  # fmt: skip
    assert runs.reasons[0] is None and "end stop" in runs.reasons[1]
    m = runs.step_metrics(0.15)
    assert np.isfinite(m["rise_time"][0]) and np.isnan(m["rise_time"][1])


def test_with_params_the_labs_predict_the_run_on_the_files_own_realism(cli, tmp_path, monkeypatch):
    """--params adds predicted_rig to every lab: the run on the file's own realism
    without noise. On a noise-free file it is what the simulated run measures; it is in
    the JSON, the table, the run file (/predicted_rig and its metrics) and the figure.
    Without --params there is none."""
    from labcli.plotting.runs import plot_run
    from labcli.storage import read_run

    for lab in ("step-p", "tune-pd"):
        doc = cli(lab, "--params", "ip02", "--duration", "1s", "--out", f"{lab}.h5", "--json").json
        rig, measured = doc["predicted_rig"], doc["measured"]
        for name in ("rise_time", "overshoot", "steady_state_error"):
            assert rig[name] == pytest.approx(measured[name], rel=1e-6, abs=1e-9), (lab, name)
        run = read_run(tmp_path / f"{lab}.h5")
        assert run.attrs["predicted_rig_metrics"]["rise_time"] == pytest.approx(rig["rise_time"])
        assert np.allclose(run.predicted_rig["x"], run.signals["x"], atol=1e-12)
        fig = plot_run(run)
        assert "predicted (your rig)" in fig.axes[0].get_legend_handles_labels()[1]
    monkeypatch.setenv("COLUMNS", "160")
    # every lab: a pendulum lab's balance too, in its own figure
    doc = cli("lqr", "--params", "ip02", "--duration", "2s", "--out", "lqr.h5", "--json").json
    assert doc["predicted_rig"]["x_max"] == pytest.approx(doc["measured"]["x_max"])
    fig = plot_run(read_run(tmp_path / "lqr.h5"))
    assert "predicted (your rig)" in fig.axes[0].get_legend_handles_labels()[1]
    table = cli("step-p", "--params", "ip02", "--duration", "1s", "--no-save")
    assert "your rig (--params)" in " ".join(table.out.split())
    plain = cli("step-p", "--duration", "1s", "--no-save", "--json").json
    assert "predicted_rig" not in plain
