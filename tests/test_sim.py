"""The virtual IP02: accuracy of the integration and each realism term."""

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from labcli.backends.sim import Push, SimBackend, Start
from labcli.model import derivatives


def _voltage(k):
    """A piecewise-constant test voltage, one value per 1 ms tick."""
    return 1.5 * np.sin(2 * np.pi * 0.7 * k * 1e-3) + (0.8 if (k // 1500) % 2 else -0.4)


def _reference(plant, x0, pendulum, ticks):
    """Tight-tolerance reference: solve_ivp over each tick with the voltage held."""
    state = np.array(x0, dtype=float)
    out = [state.copy()]
    for k in range(ticks):
        v = _voltage(k)
        sol = solve_ivp(
            lambda t, s, v=v: derivatives(s, v, plant, pendulum=pendulum),
            (0, 1e-3),
            state,
            method="DOP853",
            rtol=1e-12,
            atol=1e-13,
        )
        state = sol.y[:, -1]
        out.append(state.copy())
    return np.array(out)


@pytest.mark.parametrize("pose", ["absent", "hanging"])
def test_fixed_step_integration_is_accurate_to_1e_6_m_over_10_s(ideal, pose):
    ticks = 10_000
    sim = SimBackend(ideal, start=Start(pendulum=pose, theta=0.2 if pose == "hanging" else 0))
    sim.open(1000.0)
    states = [sim.state[0].copy()]
    for k in range(ticks):
        sim.write_volts(np.array([_voltage(k)]))
        sim.advance()
        states.append(sim.state[0].copy())
    ref = _reference(ideal.plant, states[0], pose != "absent", ticks)
    err = np.abs(np.array(states)[:, 0] - ref[:, 0]).max()
    assert err < 1e-6
    if pose == "hanging":
        assert np.abs(np.array(states)[:, 2] - ref[:, 2]).max() < 1e-6


def test_static_friction_holds_a_cart_under_a_small_voltage(params):
    sim = SimBackend(params)
    sim.open(1000.0)
    gain = params.plant.force_per_volt * params.sim.actuator_gain
    small = 0.9 * params.sim.cart_static_friction / gain
    for _ in range(1000):
        sim.write_volts(np.array([small]))
        sim.advance()
    assert sim.state[0, 0] == 0.0 and sim.state[0, 1] == 0.0
    for _ in range(200):  # above the breakaway force it moves
        sim.write_volts(np.array([3 * small]))
        sim.advance()
    assert sim.state[0, 0] > 1e-4


def test_a_sliding_cart_comes_to_rest_under_coulomb_friction(params):
    sim = SimBackend(params)
    sim.open(1000.0)
    sim.state[0, 1] = 0.2
    for _ in range(2000):
        sim.write_volts(np.zeros(1))
        sim.advance()
    assert sim.state[0, 1] == 0.0 and 0 < sim.state[0, 0] < 0.05


def test_encoder_quantisation_gives_whole_counts(params, ideal):
    sim = SimBackend(params, start=Start(pendulum="upright", theta=0.01))
    sim.open(1000.0)
    sim.state[0, 0] = 0.123456
    counts = sim.read_counts()
    assert counts.dtype == np.int64
    assert counts[0, 0] == round(0.123456 * params.plant.nominal_counts_per_m)
    # pendulum counts down as theta grows (LABBOOK wiring)
    assert counts[0, 1] == round(-0.01 * params.plant.nominal_counts_per_rad)
    raw = SimBackend(ideal)
    raw.open(1000.0)
    raw.state[0, 0] = 0.123456
    assert raw.read_counts()[0, 0] == pytest.approx(0.123456 * ideal.plant.nominal_counts_per_m)


def test_hanging_start_zeroes_the_pendulum_encoder_hanging(params):
    sim = SimBackend(params, start=Start(pendulum="hanging"))
    sim.open(1000.0)
    assert sim.state[0, 2] == pytest.approx(np.pi)
    assert sim.read_counts()[0, 1] == 0


def test_noise_is_deterministic_for_a_seed(params):
    noisy = params.replace(sim=dataclasses.replace(params.sim, cart_noise_counts=3.0))

    def counts(seed):
        sim = SimBackend(noisy, seeds=[seed])
        sim.open(1000.0)
        out = []
        for _ in range(50):
            out.append(sim.read_counts()[0, 0])
            sim.write_volts(np.zeros(1))
            sim.advance()
        return np.array(out)

    assert np.array_equal(counts(4), counts(4))
    assert not np.array_equal(counts(4), counts(5))
    assert counts(4).std() > 1


def test_end_stops_hold_the_cart_on_the_track(params):
    sim = SimBackend(params)
    sim.open(1000.0)
    for _ in range(3000):
        sim.write_volts(np.array([6.0]))
        sim.advance()
    assert sim.state[0, 0] == pytest.approx(params.plant.half_track)
    assert sim.state[0, 1] == 0.0


def test_output_saturation_clips_at_the_dac_range_and_the_amplifier_limit(params, ideal):
    dac_only = ideal.replace(sim=dataclasses.replace(ideal.sim, output_saturation=True))
    clipped = SimBackend(dac_only)
    clipped.open(1000.0)
    clipped.write_volts(np.array([50.0]))
    assert clipped._volts[0] == params.rig.dac_range
    real = SimBackend(params)
    real.open(1000.0)
    real.write_volts(np.array([3.0]))
    assert real._volts[0] == pytest.approx(3.0 * params.sim.actuator_gain)
    real.write_volts(np.array([-6.0]))
    assert real._volts[0] == -params.sim.amplifier_limit
    free = SimBackend(ideal)
    free.open(1000.0)
    free.write_volts(np.array([20.0]))
    assert free._volts[0] == 20.0


def test_actuation_delay_shifts_the_voltage_by_whole_ticks(ideal):
    delayed = ideal.replace(sim=dataclasses.replace(ideal.sim, actuation_delay=0.003))
    sim = SimBackend(delayed)
    sim.open(1000.0)
    applied = []
    for k in range(6):
        sim.write_volts(np.array([float(k + 1)]))
        applied.append(sim._volts[0])
        sim.advance()
    assert applied == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0]


def test_push_changes_the_pendulum_rate(ideal):
    sim = SimBackend(ideal, start=Start(pendulum="hanging"), pushes=[Push(0.005, 0.5)])
    sim.open(1000.0)
    for _ in range(10):
        sim.write_volts(np.zeros(1))
        sim.advance()
    assert abs(sim.state[0, 3]) > 0.4


def test_a_batch_equals_the_same_rigs_run_one_by_one(params):
    noisy = params.replace(
        sim=dataclasses.replace(params.sim, cart_noise_counts=0.7, pendulum_noise_counts=0.7)
    )
    volts = np.array([0.2, 1.0, -2.5])
    batch = SimBackend(noisy, n=3, start=Start(pendulum="hanging", theta=0.1), seeds=[7, 8, 9])
    singles = [
        SimBackend(noisy, start=Start(pendulum="hanging", theta=0.1), seeds=[s]) for s in (7, 8, 9)
    ]
    batch.open(1000.0)
    for s in singles:
        s.open(1000.0)
    for _ in range(800):
        cb = batch.read_counts()
        for i, s in enumerate(singles):
            assert np.array_equal(cb[i], s.read_counts()[0])
            s.write_volts(volts[i : i + 1])
            s.advance()
        batch.write_volts(volts)
        batch.advance()
    for i, s in enumerate(singles):
        assert np.allclose(batch.state[i], s.state[0], rtol=0, atol=1e-12)
