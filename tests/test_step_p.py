"""The step-p lab end to end on the simulator."""

import numpy as np
import pytest

from labcli.errors import UsageError
from labcli.experiment import RunOptions
from labcli.labs.step_p import run_step_p
from labcli.storage import read_run


def test_ideal_simulator_matches_the_prediction_within_1_mm(ideal, tmp_path):
    opts = RunOptions(params=ideal, out=tmp_path / "ideal.h5")
    result = run_step_p(opts, K=16.2, step=0.15)
    assert result.status == "complete"
    run = read_run(result.run)
    measured, predicted = run.signals["x"], run.predicted["x"]
    assert len(measured) == len(predicted) == 3000
    assert np.abs(measured - predicted).max() < 1e-3
    assert result.measured["rise_time"] == pytest.approx(result.predicted["rise_time"], abs=0.005)


def test_no_run_predicts_without_a_backend(params):
    result = run_step_p(RunOptions(params=params, no_run=True), K=16.2, step=1.0)
    assert result.measured is None and result.run is None
    assert result.predicted["rise_time"] == pytest.approx(0.4195, abs=0.002)


def test_a_step_beyond_the_track_is_refused_before_running(params, tmp_path):
    with pytest.raises(UsageError, match="software track limit"):
        run_step_p(RunOptions(params=params, out=tmp_path / "x.h5"), K=16.2, step=1.0)
    assert not (tmp_path / "x.h5").exists()


def test_realistic_rig_leaves_a_steady_state_error(params, tmp_path):
    result = run_step_p(RunOptions(params=params, no_save=True), K=16.2, step=0.15)
    assert result.run is None
    assert result.measured["steady_state_error"] > 0.001  # friction stops the cart short


def test_search_and_then_run_with_the_found_gain(params):
    r = run_step_p(RunOptions(params=params, no_save=True), search=True, os_max=4.5, tr_max=0.5)
    assert r.design["K"] == 16.2 and r.design["feasible"]
    assert r.design["bounds"] == {"rise_time": [13.7, 20.0], "overshoot": [1.0, 16.2]}
    assert r.measured is not None and r.status == "complete"


def test_infeasible_search_runs_nothing(params, tmp_path):
    r = run_step_p(
        RunOptions(params=params, out=tmp_path / "x.h5"),
        search=True,
        os_max=5.0,
        tr_max=0.2,
        k_range=list(np.arange(1.0, 101.0)),
    )
    assert r.design["K"] is None and r.design["feasible"] is False
    assert r.design["bounds"]["rise_time"][0] == 39.0
    assert r.design["zeta_min"] == pytest.approx(0.6901, abs=1e-3)
    assert r.design["omega_n_min"] == pytest.approx(10.484, abs=1e-3)
    assert r.measured is None and not (tmp_path / "x.h5").exists()


def test_run_sweep_is_one_batch_equal_to_single_runs(params, tmp_path):
    path = tmp_path / "sweep.h5"
    r = run_step_p(RunOptions(params=params, out=path), sweep=[20.0, 30.0, 40.0], run_sweep=True)
    entries = r.extra["sweep"]
    assert [e["K"] for e in entries] == [20.0, 30.0, 40.0]
    assert all(e["measured"] and e["predicted"] for e in entries)
    run = read_run(path)
    assert [s.attrs["settings"]["K"] for s in run.runs] == [20.0, 30.0, 40.0]
    single = run_step_p(RunOptions(params=params, out=tmp_path / "k30.h5"), K=30.0)
    assert (
        np.abs(read_run(tmp_path / "k30.h5").signals["x"] - run.runs[1].signals["x"]).max() < 1e-9
    )
    assert single.measured["rise_time"] == pytest.approx(entries[1]["measured"]["rise_time"])


def test_sweep_without_run_is_prediction_only(params):
    r = run_step_p(RunOptions(params=params, no_save=True), sweep=[10.0, 50.0])
    assert [e["measured"] for e in r.extra["sweep"]] == [None, None]
    assert (
        r.extra["sweep"][1]["predicted"]["overshoot"]
        > r.extra["sweep"][0]["predicted"]["overshoot"]
    )


def test_the_limited_bounds_count_only_their_own_limit(cli):
    # gains 1-4 do not settle within the 3 s run but never overshoot: they meet the
    # overshoot limit, and their not settling is said apart
    r = cli("step-p", "--search", "--design-model", "limited", "--no-run", "--json")
    assert r.code == 0, r.err
    limited = r.json["design"]["limited"]
    assert limited["bounds"]["overshoot"] == [1.0, 16.2]
    assert limited["bounds"]["rise_time"] == [13.7, 20.0]
    assert limited["unsettled"] == [1.0, 4.0]
    assert r.json["design"]["bounds"]["overshoot"] == [1.0, 16.2]  # the linear model's
    r = cli("step-p", "--search", "--design-model", "limited", "--no-run")
    assert "[1, 16.2] (limited)" in r.out
    assert "K in [1, 4] does not settle within its 3 s run" in " ".join(r.out.split())


def test_a_limited_search_for_no_overshoot_answers_a_gain_that_has_none(params, cli):
    from labcli.controllers import ProportionalController
    from labcli.limited import simulate_ideal
    from labcli.signals import Step

    r = cli(
        *("step-p", "--search", "--os-max", "0%", "--tr-max", "1s"),
        *("--k-range", "1:30:0.1", "--design-model", "limited", "--no-run", "--json"),
    )
    assert r.code == 0, r.err
    K = r.json["design"]["K"]
    assert K is not None
    # on a record long enough to show its first peak (8.8, the old answer, peaks at
    # about 3.3 s, 0.0045 % over the step), the answer has none
    for gain, overshoot in ((K, 0.0), (8.8, 0.0045)):
        runs = simulate_ideal(params, ProportionalController(gain), Step(0.15).values, 1000.0, 30.0)
        m = runs.step_metrics(0.15, final=0.15)
        assert m["overshoot"][0] == pytest.approx(overshoot, abs=5e-4), gain
    # with no gain feasible, the limited search says so as the linear one does
    r = cli("step-p", "--search", "--os-max", "0%", "--design-model", "limited", "--no-run")
    assert r.code == 0 and "Traceback" not in r.err and "internal error" not in r.err
    r = cli(
        *("step-p", "--search", "--os-max", "0%", "--tr-max", "0.05s"),
        *("--design-model", "limited", "--no-run", "--json"),
    )
    assert r.code == 0, r.err
    assert r.json["design"]["K"] is None and r.json["design"]["limited"]["feasible"] is False


def test_the_sweep_table_fits_80_columns_without_cutting_a_value(cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    r = cli("step-p", "--sweep", "10,16.2,25", "--run-sweep", "--no-save", "--duration", "1s")
    assert r.code == 0, r.err
    table = r.out[r.out.index("gain sweep") :]
    assert "…" not in table and max(len(line) for line in table.splitlines()) <= 80
    assert "[mm]" in table and "0.4195" in table  # units in the headers, numbers whole


_ROBUST = ["--search", "--design-model", "robust", "--k-range", "12:15:0.5", "--robust", "40"]
_ROBUST += ["--duration", "2s"]


def test_the_robust_search_gives_each_gain_its_odds_in_json(cli):
    r = cli("step-p", *_ROBUST, "--scatter", "sim.actuator_gain=1.1:1.6", "--no-run", "--json")
    assert r.code == 0, r.err
    robust = r.json["design"]["robust"]
    assert set(robust) == {
        "rigs", "seed", "scatter", "specs", "candidates", "best", "rig_runs", "seconds"
    }  # fmt: skip
    assert robust["rigs"] == 40 and robust["scatter"] == {"sim.actuator_gain": [1.1, 1.6]}
    assert [c["K"] for c in robust["candidates"]] == [12.0, 12.5, 13.0, 13.5, 14.0, 14.5, 15.0]
    assert robust["rig_runs"] == 7 * 40
    for c in robust["candidates"]:
        assert c["p_low"] <= c["p_meet"] <= c["p_high"] and c["rigs"] == 40
        assert set(c["p_each"]) == {"rise_time", "overshoot"}
    best = robust["best"]
    assert best["p_meet"] == max(c["p_meet"] for c in robust["candidates"])
    assert r.json["design"]["K"] == best["K"]


def test_intervals_in_the_params_file_are_the_scatter(cli, tmp_path):
    from labcli.resources import params_path

    text = params_path("ip02").read_text()
    text = text.replace(
        'actuator_gain = { value = 1.375, unit = "V/V",',
        'actuator_gain = { value = 1.375, unit = "V/V", interval = [1.1, 1.6],',
    )
    (tmp_path / "spread.toml").write_text(text)
    given = cli("step-p", *_ROBUST, "--scatter", "sim.actuator_gain=1.1:1.6", "--no-run", "--json")
    read = cli("step-p", *_ROBUST, "--params", "spread.toml", "--no-run", "--json")
    assert given.code == read.code == 0, read.err
    a, b = given.json["design"]["robust"], read.json["design"]["robust"]
    assert a["candidates"] == b["candidates"] and a["best"] == b["best"]


def test_a_spec_no_gain_meets_is_an_answer_and_runs_nothing(cli, tmp_path):
    r = cli("step-p", *_ROBUST, "--scatter", "sim.actuator_gain=10%", "--tr-max", "0.05s", "--json")
    assert r.code == 0, r.err
    assert r.json["design"]["robust"]["best"] is None and r.json["design"]["K"] is None
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").iterdir())


def test_the_chosen_gain_runs_and_says_its_odds(cli, tmp_path):
    import re

    r = cli("step-p", *_ROBUST, "--scatter", "sim.actuator_gain=1.1:1.6", "--out", "odds.h5")
    assert r.code == 0, r.err
    said = " ".join(r.out.split())  # the terminal wraps the notes
    assert "robust search: K = " in said and "of 40 rigs drawn (95 % interval" in said
    best = read_run(tmp_path / "odds.h5").attrs["design"]["robust"]["best"]
    odds = f"{best['p_meet']:.2f} [{best['p_low']:.2f}, {best['p_high']:.2f}] (40 rigs)"
    assert f"P on your rig {odds}" in said  # the design block
    assert re.search(r"this run (meets|misses) ", said)
    assert cli("report", "odds.h5", "-o", "odds.html").code == 0
    assert f'P on your rig</td><td class="name">{odds}' in (tmp_path / "odds.html").read_text()
    assert "robust search: 40 rig(s) (sim.actuator_gain in [1.1, 1.6])" in said  # its table


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--search", "--design-model", "robust"],
            "--design-model robust draws rigs from what is not known about yours: give "
            "--scatter KEY=LOW:HIGH",
        ),
        (["--robust", "10"], "--robust and --scatter go with --search --design-model robust"),
        (
            ["--design-model", "robust", "--scatter", "plant.M=5%"],
            "--design-model robust chooses the gain of --search: give --search",
        ),
        (
            ["--search", "--design-model", "robust", "--scatter", "sim.nope=1:2"],
            "--scatter: 'sim.nope' is not a key labcli scatters",
        ),
        (
            ["--search", "--design-model", "robust", "--scatter", "plant.M=5%", "--robust", "0"],
            "--robust: the rigs drawn lie in [1, 100000], got 0",
        ),
        (["--search", "--design-model", "worst"], "--design-model: 'worst' is not one of"),
    ],
)
def test_bad_robust_options_are_one_line_exit_2(cli, args, message):
    r = cli("step-p", *args, "--no-run")
    assert r.code == 2, r.err
    assert r.err.count("\n") == 1 and message in r.err, r.err
