"""Lab 6d on the virtual rig: the swing-up, the catch, the track, Monte Carlo."""

import math

import numpy as np
import pytest
from conftest import IDEAL

from labcli.experiment import RunOptions
from labcli.labs.swingup import run_swingup, swingup_metrics
from labcli.params import coast_distance, load_params
from labcli.storage import read_run


def test_default_swingup_catches_and_balances_on_the_track(params, tmp_path):
    path = tmp_path / "swing.h5"
    r = run_swingup(RunOptions(params=params, out=path))
    m = r.measured
    assert r.status == "complete" and m["balanced"] is True
    assert m["catch_time"] is not None and m["catch_time"] <= 10.0
    assert max(abs(m["x_min"]), abs(m["x_max"])) <= 0.35
    assert m["u_max"] <= 6.0 and m["rms_theta"] < 0.02
    run = read_run(path)
    s = run.signals
    assert s["theta"][0] == pytest.approx(math.pi)  # zeroed hanging: theta = pi + measured
    assert s["energy"][0] == pytest.approx(-2 * 0.23 * 9.81 * 0.3302, rel=1e-3)
    assert set(np.unique(s["mode"])) == {0.0, 1.0} and abs(s["energy"][-1]) < 0.05
    assert run.units["energy"] == "J" and abs(s["x"]).max() <= 0.35
    assert r.design["velocity_filter"]["c"] == pytest.approx(
        math.tan(math.radians(5)) / math.sqrt(9.81 / 0.3302)
    )


def test_catch_works_from_both_swing_directions(params, tmp_path):
    # the first swing's direction decides the side the pendulum is caught on: the two
    # kicks are caught on opposite sides, and both balance
    sides = []
    for thetadot0 in (2.0, -2.0):
        path = tmp_path / f"dir{thetadot0:+g}.h5"
        r = run_swingup(RunOptions(params=params, out=path, duration=14.0), thetadot0=thetadot0)
        s = read_run(path).signals
        sides.append(float(np.sign(s["theta"][int(np.argmax(s["mode"] > 0))])))
        assert r.measured["balanced"]
    assert sorted(sides) == [-1.0, 1.0]


def test_knocked_down_pendulum_is_swung_up_again(params):
    r = run_swingup(
        RunOptions(params=params, no_save=True, duration=30.0), push=[13.0], push_size=3.0
    )
    m = r.measured
    assert m["switches"] >= 3  # catch, fall out, catch again
    assert m["last_catch_time"] > 13.0 and m["balanced"] and r.status == "complete"
    # read a chunk at a time (an hour's run is not loaded whole), whatever the chunks'
    # size, the metrics are those of the whole record
    s = r.recording.signals
    for size in (1, 7, 4096):
        assert swingup_metrics(s, 5.0, "complete", size=size) == _whole_record_metrics(s)


def _whole_record_metrics(s, balanced_for=5.0, last=5.0):
    """swingup_metrics as the whole record in memory gives them (the reference)."""
    t, mode = s["t"], s["mode"]
    entering = np.flatnonzero(np.diff(mode) > 0) + 1
    catch = float(t[0]) if mode[0] == 1 else (float(t[entering[0]]) if len(entering) else None)
    last_catch = float(t[entering[-1]]) if len(entering) else catch
    ends = bool(mode[-1] == 1)
    tail = t >= t[-1] - last
    return {
        "catch_time": catch,
        "last_catch_time": last_catch,
        "switches": int(np.count_nonzero(np.diff(mode))),
        "x_min": float(s["x"].min()),
        "x_max": float(s["x"].max()),
        "u_max": float(np.abs(s["u"]).max()),
        "rms_x": float(np.sqrt(np.mean(s["x"][tail] ** 2))) if ends else None,
        "rms_theta": float(np.sqrt(np.mean(s["theta"][tail] ** 2))) if ends else None,
        "balanced": ends and t[-1] - last_catch >= balanced_for,
    }


@pytest.mark.parametrize(
    "mode",
    [
        [1, 1, 0, 0, 1, 1, 1, 1, 1, 1],  # balancing from the first sample, lost, caught
        [0, 0, 0, 1, 1, 1, 0, 0, 0, 1],  # caught on a chunk's first sample (size 3)
        [0, 0, 0, 0, 0, 0, 0, 0, 0, 0],  # never caught
        [0, 1, 0, 1, 0, 1, 0, 1, 0, 0],  # caught and lost, ending pumping
    ],
)
def test_the_metrics_read_by_chunks_are_the_whole_records(mode):
    t = np.arange(10.0)
    rng = np.random.default_rng(1)
    s = {"t": t, "mode": np.array(mode, float), "x": rng.normal(size=10)}
    s |= {"u": rng.normal(size=10), "theta": rng.normal(size=10)}
    for size in (1, 2, 3, 4, 10):
        got = swingup_metrics(s, 3.0, "complete", last=2.0, size=size)
        assert got == _whole_record_metrics(s, balanced_for=3.0, last=2.0), size


def test_course_law_on_the_ideal_rig_is_stopped_at_the_track_limit(tmp_path):
    path = tmp_path / "course.h5"
    r = run_swingup(RunOptions(params=load_params(IDEAL), out=path), law="course")
    assert r.status == "aborted" and "end stop" in r.reason
    run = read_run(path)
    assert run.status == "aborted" and "end stop" in run.reason
    # stopped where it would coast past the coast limit at 0 V, short of the end stop
    s, rig = run.signals, load_params(IDEAL).rig
    assert s["u"][-1] == 0.0 and abs(s["x"][-1]) < rig.track_limit
    coasts = coast_distance(s["xdot_est"][-1], rig.braking_time, rig.braking_friction)
    assert abs(s["x"][-1] + coasts) > rig.coast_limit


def test_the_monte_carlo_table_says_how_each_run_ended(params, tmp_path):
    import h5py

    from labcli.experiment import RunOptions
    from labcli.labs.swingup import run_swingup

    out = tmp_path / "mc.h5"
    # rigs scattered by 60 %, far beyond the course's: some fail, in more than one way
    r = run_swingup(RunOptions(params=params, out=out, seed=0), monte_carlo=20, perturb=0.6)
    m = r.measured
    failures = m["failures"]
    assert sum(failures.values()) == m["runs"] - m["successes"] > 0
    with h5py.File(out) as f:
        rows = f["monte_carlo"][()]
    outcomes = [o.decode() for o in rows["outcome"]]
    assert outcomes.count("caught and balanced") == m["successes"]
    for text in outcomes:
        assert text in (
            "caught and balanced",
            "never caught",
            "caught, then fell back to pumping",
        ) or text.startswith(("aborted: ", "balanced for less than 5 s")), text
    assert any(note.startswith("failed runs: ") for note in r.notes)


def test_a_study_run_in_batches_equals_one_batch(params, tmp_path, monkeypatch):
    # a Monte Carlo steps its rigs STUDY_BATCH at a time and analyses each batch as it
    # ends (its memory is one batch's): every rig gets its own parameters and seed, so
    # the batches of 3 and 2 measure and store exactly what one batch of 5 does
    import h5py

    from labcli import experiment
    from labcli.experiment import RunOptions
    from labcli.labs.swingup import run_swingup

    def study(batch, name):
        monkeypatch.setattr(experiment, "STUDY_BATCH", batch)
        out = tmp_path / name
        r = run_swingup(
            RunOptions(params=params, out=out, seed=0, duration=6.0),
            monte_carlo=5,
            perturb=0.3,
            keep_signals=True,
        )
        with h5py.File(out) as f:
            rows = f["monte_carlo"][()]
            x = {i: f[f"runs/{i:03d}/signals/x"][()] for i in (0, 2, 4)}
        return r.measured, rows, x

    one, rows_one, x_one = study(100, "one.h5")
    parts, rows_parts, x_parts = study(3, "parts.h5")
    assert str(parts) == str(one)  # (NaN where a rig never caught)
    assert str(rows_parts.tolist()) == str(rows_one.tolist())
    for i in x_one:
        assert np.array_equal(x_parts[i], x_one[i])
    outcomes = {r[-1] for r in rows_one.tolist()}
    assert len(outcomes) > 1, outcomes  # the rigs end differently


# 10 % and 20 % on seed 0 are the README's own commands (tests/test_readme.py); every
# seed of the table: benchmarks/run_all.py
def test_a_study_in_memory_keeps_its_samples_only_if_asked(params, monkeypatch):
    # a study drops each batch's samples once analysed; --no-save --keep-signals has no
    # file to keep them in, so they stay in memory (its figure and the API read them)
    from labcli import experiment
    from labcli.experiment import RunOptions
    from labcli.labs.swingup import run_swingup

    monkeypatch.setattr(experiment, "STUDY_BATCH", 2)
    for keep, samples in ((True, 2000), (False, 0)):
        r = run_swingup(
            RunOptions(params=params, no_save=True, seed=0, duration=2.0),
            monte_carlo=3,
            perturb=0.1,
            keep_signals=keep,
        )
        assert [len(s.signals.get("x", ())) for s in r.recording.runs] == [samples] * 3
        assert r.measured["runs"] == 3 and len(r.recording.runs) == 3


@pytest.mark.parametrize(("spread", "seed", "at_least"), [(0.2, 3, 49), (0.3, 0, 45), (0.3, 4, 45)])
def test_the_swing_up_catches_on_scattered_rigs(params, spread, seed, at_least):
    # 50 virtual rigs with masses, friction and motor constants scattered by the spread
    # and encoder noise on: the catch must hold on nearly all of them, and no cart may
    # pass the track limit (the benchmark prints every seed: 500 of 500 at 20 %)
    r = run_swingup(
        RunOptions(params=params, no_save=True, seed=seed), monte_carlo=50, perturb=spread
    )
    m = r.measured
    assert m["successes"] >= at_least, m["failures"]
    assert m["x_extreme"] < params.rig.track_limit
    assert not any("track limit" in reason for reason in m["failures"] or {})


def test_without_the_pumps_velocity_loop_rigs_unlike_the_model_stall(params, monkeypatch):
    # the loop is what catches the 30 % rigs: with it off, rigs with a weaker motor or
    # more damping than the model's never get the pendulum up (41 of 50 caught; 49 with it)
    import copy

    from labcli.labs import swingup

    sheet = copy.deepcopy(swingup.load_sheet("swingup"))
    sheet["pump"]["k_velocity"] = 0.0
    monkeypatch.setattr(swingup, "load_sheet", lambda lab: sheet)
    r = run_swingup(RunOptions(params=params, no_save=True, seed=0), monte_carlo=50, perturb=0.3)
    m = r.measured
    assert m["successes"] <= 42 and m["failures"]["never caught"] >= 5, m["failures"]


def test_the_prelab_figure_is_the_swing_up_simulated_on_the_ideal_rig(params, tmp_path):
    from labcli.controllers import BALANCE
    from labcli.plotting import plot_runs

    plain = run_swingup(RunOptions(params=params, no_run=True))
    assert plain.preview is None  # nothing is simulated unless a figure is asked for
    r = run_swingup(RunOptions(params=params, no_run=True, prelab=True, duration=8.0))
    s = r.preview.predicted_limited
    assert r.run is None and not r.preview.signals
    caught = np.flatnonzero(s["mode"] == BALANCE)
    assert len(caught) and 2.0 < s["t"][caught[0]] < 8.0  # pumped up, then caught
    assert abs(s["theta"][-1]) < 0.05 and np.abs(s["x"]).max() < params.rig.track_limit
    assert s["energy"][0] == pytest.approx(r.design["energy_hanging"], rel=0.02)
    fig = plot_runs([r.preview], tmp_path / "pre.png")
    assert (tmp_path / "pre.png").stat().st_size > 10_000
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels == ["theta [rad]", "energy [J]", "mode (1 balance)", "x [m]", "u [V]"]
    assert any("caught at" in t.get_text() for t in fig.axes[2].texts)
