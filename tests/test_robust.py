"""labcli.robust: P(meet) of a design on rigs drawn from what is not known, checked
against brute force (each design run alone through the public API on a fine grid of the
uncertain key), and its intervals against what their label claims."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import labcli
from labcli.backends.base import BackendRequest
from labcli.controllers import ProportionalController
from labcli.errors import UsageError
from labcli.robust import clopper_pearson, draw_rigs, parse_scatter, robust_search, rounds

GAINS = np.array([12.5, 13.5, 14.5])
#: the one uncertain key: the actuator's gain, over a range where P is neither 0 nor 1
LOW, HIGH = 1.1, 1.6
TR_MAX, OS_MAX, DURATION = 0.5, 4.5, 2.0


def _search(params, scatter, rigs, grid=GAINS, tr_max=TR_MAX, os_max=OS_MAX):
    return robust_search(
        params,
        BackendRequest(params=params),
        [{"K": float(k)} for k in grid],
        lambda d: ProportionalController(np.asarray(grid)[d]),
        0.15,
        1000.0,
        DURATION,
        0,
        scatter,
        rigs,
        tr_max,
        os_max,
    )


def _meets_alone(params, K, gain):
    """Design K run alone on the rig of actuator gain ``gain``, as a user would run it:
    ``labcli.step_p(k=K, params=that rig)``; True if it meets both limits."""
    rig = params.replace(sim=dataclasses.replace(params.sim, actuator_gain=gain))
    doc = labcli.step_p(k=K, params=rig, duration=DURATION, save=False)
    m = doc["measured"]
    return (
        doc["status"] == "complete"
        and m["rise_time"] is not None
        and m["rise_time"] <= TR_MAX
        and m["overshoot"] is not None
        and m["overshoot"] <= OS_MAX
    )


@pytest.fixture(scope="module")
def brute(params):
    """P of each gain by brute force: 21 rigs at the midpoints of 21 equal shares of the
    range (the uniform draw's integral), each design run alone through the public API."""
    gains = LOW + (np.arange(21) + 0.5) * (HIGH - LOW) / 21
    return {float(K): np.mean([_meets_alone(params, K, g) for g in gains]) for K in GAINS}


def test_p_agrees_with_brute_force_and_its_intervals_hold_it(params, brute):
    rigs = 200
    answer = _search(params, {"sim.actuator_gain": (LOW, HIGH)}, rigs)
    assert 0.1 < min(brute.values()) and max(brute.values()) < 0.95  # P is not trivial here
    held = 0
    for c in answer.candidates:
        truth = brute[c.settings["K"]]
        sigma = np.sqrt(truth * (1 - truth) / c.rigs)  # a design left by the race ran on fewer
        assert abs(c.p_meet - truth) <= 3.5 * sigma + 0.04, (c.settings, c.p_meet, truth)
        low, high = c.interval()
        held += low <= truth <= high
        assert c.rigs in rounds(rigs)
    assert held >= 0.8 * len(answer.candidates)
    assert brute[answer.best.settings["K"]] >= max(brute.values()) - 0.05
    assert answer.best.rigs == rigs


def test_the_race_spends_the_rigs_on_the_designs_that_may_win(params):
    """A design whose interval's top falls below the leader's bottom stops early; the
    rest run on every rig (the race's rounds: 50, then 100, then 200)."""
    assert rounds(200) == [50, 100, 200] and rounds(40) == [40] and rounds(120) == [50, 100, 120]
    grid = np.array([10.0, 12.5, 14.5, 20.0])  # 10 V/m: too slow on every rig
    answer = _search(params, {"sim.actuator_gain": (LOW, HIGH)}, 200, grid=grid)
    runs = {c.settings["K"]: c.rigs for c in answer.candidates}
    assert runs[10.0] == 50 and runs[20.0] == 200
    assert answer.to_dict()["rig_runs"] == sum(runs.values()) < 4 * 200


def test_a_zero_width_scatter_is_the_rigs_own_run(params):
    """Every drawn rig is the params file's own: P is exactly 0 or 1, and each design's
    metrics are those of its run alone on the simulator."""
    answer = _search(params, {"sim.actuator_gain": (1.375, 1.375)}, 5)
    for c in answer.candidates:
        assert c.p_meet in (0.0, 1.0)
        doc = labcli.step_p(k=c.settings["K"], params=params, duration=DURATION, save=False)
        assert np.all(c.rise_time == pytest.approx(doc["measured"]["rise_time"], abs=1e-12))
        assert np.all(c.overshoot == pytest.approx(doc["measured"]["overshoot"], abs=1e-9))
    rig = _search(params, {}, 1)
    assert [c.p_meet for c in rig.candidates] == [c.p_meet for c in answer.candidates]
    assert rig.best.settings == answer.best.settings


def test_an_impossible_spec_has_no_answer(params):
    answer = _search(params, {"sim.actuator_gain": (LOW, HIGH)}, 20, tr_max=0.05)
    assert answer.best is None and all(c.p_meet == 0 for c in answer.candidates)
    assert answer.to_dict()["best"] is None


def test_rigs_are_a_latin_hypercube_over_each_range(params):
    drawn = draw_rigs(params, {"sim.actuator_gain": (1.0, 2.0), "plant.M": (0.8, 1.0)}, 50, 3)
    for key, (lo, hi) in (("sim.actuator_gain", (1.0, 2.0)), ("plant.M", (0.8, 1.0))):
        shares = np.floor((drawn[key] - lo) / (hi - lo) * 50).astype(int)
        assert sorted(shares) == list(range(50)), key  # one rig in each fiftieth
    again = draw_rigs(params, {"sim.actuator_gain": (1.0, 2.0), "plant.M": (0.8, 1.0)}, 50, 3)
    assert all(np.array_equal(drawn[k], again[k]) for k in drawn)  # common random numbers


def test_clopper_pearson_covers_at_least_its_level():
    """The exact interval's claim, tested: over 4000 binomial draws at each true share,
    the 95 % interval holds it at least 95 % of the time (it is conservative)."""
    rng = np.random.default_rng(1)
    n = 40
    for p in (0.05, 0.3, 0.5, 0.9):
        ks = rng.binomial(n, p, 4000)
        table = {k: clopper_pearson(k, n) for k in set(ks.tolist())}
        covered = np.mean([table[k][0] <= p <= table[k][1] for k in ks])
        assert covered >= 0.95, (p, covered)
    assert clopper_pearson(0, 10)[0] == 0.0 and clopper_pearson(10, 10)[1] == 1.0
    assert clopper_pearson(5, 10) == pytest.approx((0.187086, 0.812914), abs=1e-6)


@pytest.mark.parametrize(
    ("texts", "message"),
    [
        (["sim.nope=1:2"], "--scatter: 'sim.nope' is not a key labcli scatters; give one of"),
        (["sim.actuator_gain"], "--scatter: 'sim.actuator_gain' is not KEY=LOW:HIGH or KEY=PCT%"),
        (["sim.actuator_gain=:"], "is not KEY=LOW:HIGH or KEY=PCT%"),
        (["sim.actuator_gain=1.6:1.2"], "sim.actuator_gain=1.6:1.2 is reversed or not finite"),
        (["sim.actuator_gain=-1:2"], "leaves the key's allowed range (0, 10]"),
        (["plant.M=150%"], "a share lies in [0%, 100%), got 150%"),
        (["plant.M=5%", "plant.M=6%"], "--scatter: plant.M is given twice"),
        (["rig.vmax=5%"], "'rig.vmax' is not a key labcli scatters"),
    ],
)
def test_a_bad_scatter_is_one_line(params, texts, message):
    with pytest.raises(UsageError) as caught:
        parse_scatter(texts, params)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_a_scatter_is_absolute_or_a_share_and_defaults_to_the_files_intervals(params):
    got = parse_scatter(["sim.actuator_gain=1.2:1.6", "plant.M=10%"], params)
    assert got == {"sim.actuator_gain": (1.2, 1.6), "plant.M": pytest.approx((0.846, 1.034))}
    spread = dataclasses.replace(params, intervals={"sim.actuator_gain": (1.2, 1.6)})
    assert parse_scatter(None, spread) == {"sim.actuator_gain": (1.2, 1.6)}
    assert parse_scatter(None, params) == {}


def test_progress_hears_of_every_rig_run(params):
    heard = []
    robust_search(
        params, BackendRequest(params=params), [{"K": float(k)} for k in GAINS],
        lambda d: ProportionalController(GAINS[d]), 0.15, 1000.0, 1.0, 0,
        {"sim.actuator_gain": (LOW, HIGH)}, 120, TR_MAX, OS_MAX,
        progress=lambda what, done, total: heard.append((what, done, total)),
    )  # fmt: skip
    done = [d for _, d, _ in heard]
    assert done == sorted(done) and heard[0][1:] == (0, 3 * 120)
    assert heard[-1][1] == heard[-1][2]  # the total shrinks as the race leaves designs
