"""Lab 6c: LQR design against the lab book, and runs on the virtual rig."""

import numpy as np
import pytest

from labcli.errors import UsageError
from labcli.experiment import RunOptions
from labcli.labs.lqr import run_lqr


def test_nominal_design_and_prediction(params):
    r = run_lqr(RunOptions(params=params, no_run=True), {"q1": 1, "q3": 1, "r": 1})
    K = np.array(r.design["K"])
    book = np.array([-26.6667, -37.1181, -199.7526, -24.9838])
    assert np.abs((K - book) / book).max() < 5e-4
    assert r.predicted["x_max"] == pytest.approx(0.3456, rel=5e-3)
    assert r.predicted["theta_max"] == pytest.approx(0.0514, rel=5e-3)
    assert r.predicted["u_max"] == pytest.approx(17.988, rel=5e-3)
    assert np.array(r.design["Q"]).diagonal() == pytest.approx([1 / 0.09, 0, 400, 0])


@pytest.mark.parametrize(
    ("weights", "settles"),
    [({}, False), ({"q1": 10}, True), ({"q3": 10}, False), ({"r": 10}, False)],
)
def test_balances_and_steps_with_the_6V_limit(params, weights, settles):
    r = run_lqr(RunOptions(params=params, no_save=True), weights)
    m = r.measured
    assert r.status == "complete" and m["balanced_time"] == pytest.approx(10.0)
    assert m["u_max"] <= 6.0 and m["peak"] == pytest.approx(0.3, abs=0.05)
    # with friction the cart still creeps toward the reference at the end of a run with
    # the default weights, by about the 2 % band over its last 10 % (whether it counts as
    # settled lies at that edge); with q1 raised it settles at the reference. Either way
    # nothing is measured against a final value a creeping cart never reached.
    if settles:
        assert m["settled"] is True
    if m["settled"]:
        assert m["final_value"] == pytest.approx(0.3, abs=0.02) and m["rise_time"] > 0
    else:
        assert m["final_value"] is None and m["rise_time"] is None and m["overshoot"] is None
    if not settles:  # the friction holds the cart away from the reference
        assert abs(r.recording.signals["x"][-1] - 0.3) > 0.005


def test_weights_raise_the_expected_gain(params):
    nominal = run_lqr(RunOptions(params=params, no_run=True))
    heavier = run_lqr(RunOptions(params=params, no_run=True), {"q1": 10})
    assert abs(heavier.design["K"][0]) > abs(nominal.design["K"][0])


def test_bad_weight(params):
    with pytest.raises(UsageError, match="--r: the input weight must be positive"):
        run_lqr(RunOptions(params=params, no_run=True), {"r": 0.0})
