"""Design on the model reproduces the lab book's (model) numbers."""

import control
import numpy as np
import pytest

from labcli.design import (
    complex_pairs,
    metrics_row,
    pd_loop,
    predict,
    proportional_design,
    proportional_loop,
    search_grid,
    second_order_bounds,
    state_feedback_loop,
    step_sweep,
)
from labcli.signals import Step


def test_k_16_2_predicts_the_lab_book_response(params):
    m = metrics_row(step_sweep(proportional_loop(params.plant, 16.2), 0.15), 0)
    assert m.rise_time == pytest.approx(0.4195, abs=0.002)
    assert m.overshoot == pytest.approx(4.44, abs=0.02)
    d = proportional_design(params.plant, 16.2)
    assert d["zeta"] == pytest.approx(0.704, abs=1e-3)
    assert d["closed_loop_tf"]["den"][1] == pytest.approx(7.177, abs=1e-3)


def test_pd_a12_kd5_62_predicts_the_lab_book_response(params):
    m = metrics_row(step_sweep(pd_loop(params.plant, 5.62, 12.0, 200.0), 0.15), 0)
    assert m.rise_time == pytest.approx(0.1415, abs=0.002)
    assert m.overshoot == pytest.approx(5.31, abs=0.05)


def test_gain_search_finds_16_2_and_lab4_bounds(params):
    grid = np.round(np.arange(1, 20.0001, 0.1), 6)
    found = search_grid(grid, step_sweep(proportional_loop(params.plant, grid), 1.0), 0.5, 4.5)
    assert found.best == 16.2 and found.feasible
    grid = np.arange(1.0, 101.0)
    found = search_grid(grid, step_sweep(proportional_loop(params.plant, grid), 1.0), 0.2, 5.0)
    assert not found.feasible and found.best is None
    assert found.bounds["rise_time"][0] == 39.0
    b = second_order_bounds(5.0, 0.2)
    assert b["zeta_min"] == pytest.approx(0.6901, abs=1e-4)
    assert b["omega_n_min"] == pytest.approx(10.484, abs=1e-3)


def test_sweep_matches_python_control_step_info_on_a_sample_of_designs(params):
    kd = np.array([2.5, 4.0, 5.62])
    sweep = step_sweep(pd_loop(params.plant, kd, 12.0, 200.0), 1.0)
    for i, k in enumerate(kd):
        loop = pd_loop(params.plant, k, 12.0, 200.0)
        sys = control.ss(loop.A[0], loop.B[0], loop.C[0, :1], loop.D[0, :1, None])
        t = np.arange(0, 5, 1e-3)
        info = control.step_info(control.step_response(sys, t).outputs, t, yfinal=1.0)
        assert sweep["rise_time"][i] == pytest.approx(info["RiseTime"], abs=1e-3)
        assert sweep["overshoot"][i] == pytest.approx(info["Overshoot"], abs=0.01)
        assert sweep["settling_time"][i] == pytest.approx(info["SettlingTime"], abs=1e-3)


def test_prediction_on_the_run_grid(params):
    pred = predict(proportional_loop(params.plant, 16.2), Step(0.15), 500.0, 2.0)
    assert len(pred.t) == 1000 and pred.t[1] == 0.002 and pred.x[0] == 0.0
    assert pred.u[0] == pytest.approx(16.2 * 0.15)


def test_response_shape_does_not_depend_on_step_size(params):
    loop = proportional_loop(params.plant, 29.3)
    small, large = step_sweep(loop, 0.05), step_sweep(loop, 0.3)
    assert small["rise_time"][0] == pytest.approx(large["rise_time"][0], rel=1e-9)
    assert small["overshoot"][0] == pytest.approx(large["overshoot"][0], rel=1e-9)


def test_unstable_designs_have_no_metrics(params):
    sweep = step_sweep(pd_loop(params.plant, np.array([-1.0, 5.0]), 12.0, 200.0), 1.0)
    assert np.isnan(sweep["rise_time"][0]) and np.isfinite(sweep["rise_time"][1])


def test_complex_pairs_are_sorted_json_pairs():
    assert complex_pairs([1 - 2j, -3 + 0j, 1 + 2j]) == [[-3, 0], [1, -2], [1, 2]]


OMEGAS = [0.1, 1.0, 2.0, 5.0, 10.0, 50.0]


def _control_response(sys, omegas):
    mag, phase, _ = control.frequency_response(sys, omegas)
    return np.asarray(mag).ravel(), np.degrees(np.unwrap(np.asarray(phase).ravel()))


@pytest.mark.parametrize("which", ["P", "PD"])
def test_a_loops_frequency_response_is_python_controls(params, which):
    from labcli.model import cart_transfer_function

    num, den = cart_transfer_function(params.plant)
    cart = control.tf(num, den)
    if which == "P":
        loop, controller = proportional_loop(params.plant, 16.2), control.tf([16.2], [1])
    else:
        loop = pd_loop(params.plant, 5.62, 12.0, 200.0)
        controller = control.tf([5.62, 5.62 * 12.0], [1 / 200.0, 1])
    fr = loop.frequency_response(OMEGAS, label=which)
    gain, phase = _control_response(control.feedback(controller * cart, 1), OMEGAS)
    assert fr.label == which and not fr.measured
    np.testing.assert_allclose(fr.gain, gain, rtol=1e-9)
    np.testing.assert_allclose(np.degrees(np.unwrap(np.radians(fr.phase_deg))), phase, atol=1e-7)


def test_the_state_feedback_loop_from_r1_is_python_controls(params):
    from labcli.model import linearise
    from labcli.state_feedback import ackermann

    A, B = linearise(params.plant)
    K = ackermann(A, B, np.array([-1.9 + 10j, -1.9 - 10j, -1.6 + 1.3j, -1.6 - 1.3j]))
    fr = state_feedback_loop(A, B, K).frequency_response(OMEGAS)
    sys = control.ss(A - B @ K, B * K[0, 0], [[1, 0, 0, 0]], [[0]])
    gain, phase = _control_response(sys, OMEGAS)
    np.testing.assert_allclose(fr.gain, gain, rtol=1e-9)
    assert fr.gain[0] == pytest.approx(1.0, abs=1e-2)  # the cart follows a slow reference
    np.testing.assert_allclose(np.degrees(np.unwrap(np.radians(fr.phase_deg))), phase, atol=1e-7)
