"""Runtime controllers: the discrete laws behave as designed."""

import math

import numpy as np
import pytest

from labcli.controllers import (
    BALANCE,
    PUMP,
    LeadController,
    LuenbergerObserver,
    Measurement,
    ProportionalController,
    StateFeedbackController,
    SwingUpController,
    ZeroController,
)
from labcli.model import linearise, output_matrix
from labcli.state_feedback import observer_gain


def meas(x=0.0, xdot=0.0, theta=0.0, thetadot=0.0, t=0.0):
    a = lambda v: np.atleast_1d(np.asarray(v, float))  # noqa: E731
    return Measurement(t, a(x), a(xdot), a(theta), a(thetadot))


def test_proportional_and_zero():
    p = ProportionalController(np.array([10.0, 20.0]))
    assert p.step(meas(x=[0.0, 0.05]), np.array([0.1, 0.1])).tolist() == pytest.approx([1, 1])
    assert ZeroController().step(meas(x=[1.0]), np.zeros(1)).tolist() == [0.0]


def test_lead_controller_dc_gain_is_kd_times_a():
    c = LeadController(5.62, 12.0, 200.0)
    c.reset(1, 1e-3)
    for _ in range(5000):
        u = c.step(meas(x=0.0), np.array([0.01]))
    assert u[0] == pytest.approx(5.62 * 12.0 * 0.01, rel=1e-6)


def test_observer_converges_to_a_true_linear_trajectory(params):
    A, B = linearise(params.plant)
    C = output_matrix()
    L, _ = observer_gain(A, C, [-10 + 15j, -10 - 15j, -12 + 17j, -12 - 17j])
    obs = LuenbergerObserver(A, B, C, L)
    dt = 1e-3
    obs.reset(1, dt)
    from labcli.linear import discretise
    from labcli.state_feedback import LqrWeights, lqr

    w = LqrWeights()
    K = lqr(A, B, w.Q, w.R)
    Phi, Gam = discretise(A, B, dt)
    x = np.array([0.05, 0.0, 0.02, 0.0])
    for k in range(3000):  # a bounded trajectory: LQR plus a sine on the input
        u = float(-(K @ x)[0]) + 0.5 * math.sin(3 * k * dt)
        obs.update(np.array([u]), (C @ x)[None, :])
        x = Phi @ x + Gam[:, 0] * u
    scale = np.array([0.01, 0.1, 0.01, 0.1])  # the trajectory's size per state
    assert np.all(np.abs(obs.x_hat[0] - x) < 0.02 * scale)


def test_state_feedback_uses_the_reference_on_x_only():
    c = StateFeedbackController([[-1.0, -2.0, -3.0, -4.0]])
    c.reset(1, 1e-3)
    u = c.step(meas(x=0.1, xdot=0.2, theta=0.3, thetadot=0.4), np.array([0.5]))
    assert u[0] == pytest.approx(-1 * 0.4 + 2 * 0.2 + 3 * 0.3 + 4 * 0.4)


def _swing(params, law):
    A, B = linearise(params.plant)
    C = output_matrix()
    L, _ = observer_gain(A, C, [-10 + 15j, -10 - 15j, -12 + 17j, -12 - 17j])
    pump = {
        "a_max": 2.5,
        "k_energy": 40.0,
        "energy_ref": 0.2,
        "k_x": 2.0,
        "k_v": 1.0,
        "k_brake": 4.0,
        "x_soft": 0.3,
        "catch_energy": 0.05,
        "return_time": 3.0,
        "k_velocity": 4.0,
        "velocity_leak": 0.3,
    }
    c = SwingUpController(
        params.plant,
        np.zeros((1, 4)),
        LuenbergerObserver(A, B, C, L),
        law,
        6.0,
        math.radians(15),
        math.radians(30),
        pump,
    )
    c.reset(1, 1e-3)
    return c


def test_course_law_kicks_from_rest_and_pumps_with_the_right_sign(params):
    c = _swing(params, "course")
    assert c.step(meas(theta=math.pi), np.zeros(1))[0] == 6.0  # at rest: the kick is +Vmax
    # hanging (cos < 0) and swinging with thetadot > 0: thetadot cos theta < 0 -> +Vmax
    assert c.step(meas(theta=math.pi - 0.2, thetadot=1.0), np.zeros(1))[0] == 6.0
    assert c.step(meas(theta=math.pi - 0.2, thetadot=-1.0), np.zeros(1))[0] == -6.0
    assert c.step(meas(theta=2.0, thetadot=10.0), np.zeros(1))[0] == 0.0  # E >= 0


def test_mode_switches_with_hysteresis(params):
    c = _swing(params, "track")
    fast = meas(theta=0.2, thetadot=-3.0)  # inside 15 deg with energy to spare
    c.step(fast, np.zeros(1))
    assert c.mode[0] == BALANCE and c.switches[0] == 1
    c.step(meas(theta=0.4), np.zeros(1))  # 23 deg: still inside the release angle
    assert c.mode[0] == BALANCE
    c.step(meas(theta=0.6), np.zeros(1))  # 34 deg: fell out
    assert c.mode[0] == PUMP and c.switches[0] == 2
    c.step(meas(theta=0.2, thetadot=-0.1), np.zeros(1))  # too slow to reach the top
    assert c.mode[0] == PUMP


def _planned_swing(params):
    """The swing-up as the lab builds it: the sheet's pump, the plan and the rig's limits."""
    from labcli.sheets import load_sheet
    from labcli.state_feedback import LqrWeights, design_lqr

    A, B = linearise(params.plant)
    L, _ = observer_gain(A, output_matrix(), [-10 + 15j, -10 - 15j, -12 + 17j, -12 - 17j])
    K, _ = design_lqr(params.plant, LqrWeights(q1=3.0, q3=3.0))
    rig = params.rig
    c = SwingUpController(
        params.plant,
        K,
        LuenbergerObserver(A, B, output_matrix(), L),
        "track",
        6.0,
        math.radians(15),
        math.radians(30),
        load_sheet("swingup")["pump"],
        x_limit=rig.track_limit,
        coast=(rig.coast_limit, rig.braking_time, rig.braking_friction),
    )
    c.reset(1, 1e-3)
    return c


def test_the_pumps_velocity_loop_adds_what_the_cart_falls_behind_by(params):
    # the pump's volts are the model's for the commanded acceleration plus k_velocity
    # times how far the cart's velocity falls behind what the accelerations add up to
    c = _planned_swing(params)
    p, plant = c.pump, params.plant
    hanging = meas(theta=math.pi - 0.3, thetadot=2.0)  # pumping at a_max
    first = c.step(hanging, np.zeros(1))[0]
    model = (p["a_max"] - p["k_v"] * 0.0) / plant.a / plant.force_per_volt
    assert first == pytest.approx(model, rel=1e-9)  # at rest and on time: the model's
    # the cart did not move in that millisecond (a motor far weaker than the model's)
    again = c.step(meas(theta=math.pi - 0.3, thetadot=2.0, t=1e-3), np.zeros(1))[0]
    behind = p["a_max"] * 1e-3
    assert again - first == pytest.approx(p["k_velocity"] * behind, rel=1e-6)
    # the loop's reference leaks toward the measured velocity: no wind-up
    for k in range(2, 3000):
        c.step(meas(theta=math.pi - 0.3, thetadot=2.0, t=k * 1e-3), np.zeros(1))
    leak_bound = p["a_max"] * p["velocity_leak"]  # the reference's steady lead [m/s]
    assert c._v_ref[0] == pytest.approx(leak_bound, rel=0.01)


def test_a_catch_the_rig_cannot_hold_lets_the_pendulum_go_before_the_end(params):
    # a catch the plan took on the model that a weaker rig cannot hold: the balancing
    # cart nears the end; it lets go and pumps again (braking) rather than be stopped
    rig = params.rig
    c = _planned_swing(params)
    c.step(meas(x=0.0, theta=0.05), np.zeros(1))
    assert c.mode[0] == BALANCE
    inside = rig.track_limit - c.pump["let_go_margin"] - 0.01
    c.step(meas(x=inside, xdot=0.0, theta=0.05, t=0.001), np.zeros(1))
    assert c.mode[0] == BALANCE  # still room: it balances
    u = c.step(meas(x=inside, xdot=0.6, theta=0.05, t=0.002), np.zeros(1))  # would coast out
    assert c.mode[0] == PUMP and c.switches[0] == 2
    assert u[0] < 0  # braked toward the centre


def test_a_pumping_cart_creeping_past_the_margin_is_braked(params):
    # however slowly it heads out past the wall's line, it is braked back
    c = _planned_swing(params)
    past = params.rig.track_limit - c.pump["catch_margin"] + 0.02
    # the pump pushes outward here (thetadot cos theta < 0), faded but not to 0
    u = c.step(meas(x=past, xdot=0.03, theta=2.5, thetadot=0.5), np.zeros(1))
    assert c.mode[0] == PUMP and u[0] < 0


def test_a_catch_the_saturated_plan_refuses_is_put_off_and_planned_again_later(params):
    from labcli.controllers import PLAN_EVERY

    c = _planned_swing(params)
    # rising fast, the cart slow the wrong way: the linear plan said 0.33 m, it ran off
    c.step(meas(x=0.048, xdot=-0.356, theta=-0.235, thetadot=2.936, t=4.0), np.zeros(1))
    assert c.mode[0] == PUMP
    # a moment later, a state the plan would take: not planned again yet
    held = {"x": -0.012, "xdot": -0.643, "theta": -0.259, "thetadot": 2.625}
    c.step(meas(**held, t=4.0 + PLAN_EVERY / 2), np.zeros(1))
    assert c.mode[0] == PUMP
    c.step(meas(**held, t=4.0 + PLAN_EVERY), np.zeros(1))
    assert c.mode[0] == BALANCE and c.switches[0] == 1
