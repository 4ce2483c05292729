"""The swing-up's catch planned under the voltage limit (labcli.catch_plan): it refuses
the catches that ran rigs off the track though the linear model said they would not, it
follows the nonlinear model under saturation, and it says the same compiled or not."""

from __future__ import annotations

import numpy as np
import pytest

from labcli import jit
from labcli.catch_plan import CatchPlan
from labcli.model import derivatives, linearise
from labcli.state_feedback import LqrWeights, design_lqr

#: catch states (x, xdot, theta, thetadot) of the Monte Carlo at +/-20 % (seed 7) that the
#: linear plan accepted (it put the cart at most 0.33 m out) and that ran to 0.37-0.41 m,
#: and two it accepted that balanced within 0.1 m
OVERRAN = [
    [0.048, -0.356, -0.235, 2.936],
    [-0.056, 0.411, 0.253, -3.059],
    [-0.071, 0.390, 0.258, -2.946],
]
HELD = [[-0.060, 0.856, 0.261, -2.400], [-0.012, -0.643, -0.259, 2.625]]


@pytest.fixture(scope="module")
def catch(params):
    plant = params.plant
    A, B = linearise(plant)
    K, _ = design_lqr(plant, LqrWeights(q1=3.0, q3=3.0))
    return plant, A, B, np.asarray(K, dtype=float).reshape(4)


def _plan(catch, params, track, coast=np.inf):
    _, A, B, K = catch
    rig = params.rig
    return CatchPlan.design(A, B, K, 6.0, track, coast, rig.braking_time, rig.braking_friction)


def _start(states):
    states = np.asarray(states, dtype=float)
    return states[:, 0], np.column_stack([np.zeros(len(states)), states[:, 1:]])


def test_the_catches_that_ran_off_the_track_are_refused_and_the_good_ones_taken(catch, params):
    rig = params.rig
    plan = _plan(catch, params, rig.track_limit - 0.03, rig.coast_limit - 0.03)
    assert plan.keeps_on_track(*_start(OVERRAN)).tolist() == [False] * 3
    assert plan.keeps_on_track(*_start(HELD)).tolist() == [True, True]


def _reach(plan_of, target, start):
    """The plan's farthest |x| [m]: the smallest track limit it accepts (bisection)."""
    lo, hi = 0.0, 2.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if plan_of(mid).keeps_on_track(target, start)[0] else (mid, hi)
    return hi


def _nonlinear_reach(catch, state, dt=1e-3, horizon=2.0):
    """The farthest |x| [m] of the LQR catch from ``state`` on the nonlinear model, the
    voltage clipped to 6 V (RK4)."""
    plant, _, _, K = catch
    s = np.asarray(state, dtype=float)
    target, far = s[0], abs(s[0])
    for _ in range(int(horizon / dt)):
        u = float(np.clip(K @ (np.array([target, 0, 0, 0]) - s), -6.0, 6.0))
        k1 = derivatives(s, u, plant)
        k2 = derivatives(s + dt / 2 * k1, u, plant)
        k3 = derivatives(s + dt / 2 * k2, u, plant)
        k4 = derivatives(s + dt * k3, u, plant)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        far = max(far, abs(s[0]))
    return far


@pytest.mark.parametrize("state", OVERRAN + HELD)
def test_the_plan_follows_the_nonlinear_model_under_saturation(catch, params, state):
    target, start = _start([state])
    planned = _reach(lambda track: _plan(catch, params, track), target, start)
    assert planned == pytest.approx(_nonlinear_reach(catch, state), abs=0.015)


def test_compiled_or_interpreted_the_plan_says_the_same(catch, params, monkeypatch):
    rng = np.random.default_rng(3)
    n = 400
    states = np.column_stack(
        [
            rng.uniform(-0.3, 0.3, n),
            rng.uniform(-1.0, 1.0, n),
            rng.uniform(-0.27, 0.27, n),
            rng.uniform(-4.0, 4.0, n),
        ]
    )
    rig = params.rig
    plan = _plan(catch, params, rig.track_limit - 0.03, rig.coast_limit - 0.03)
    answers = []
    for how in ("interpreted", "compiled"):
        monkeypatch.setenv("LABCLI_JIT", how)
        assert jit.compiled() is (how == "compiled")
        answers.append(plan.keeps_on_track(*_start(states)))
    assert 0.2 < answers[0].mean() < 0.9  # both kinds of catch are in the sample
    np.testing.assert_array_equal(answers[0], answers[1])
