import math

import numpy as np
import pytest

from labcli.estimation import DerivativeFilter, tau_for_phase_lag


def test_filtered_derivative_of_a_ramp_converges_to_its_slope():
    f = DerivativeFilter(tau=0.005, dt=1e-3)
    out = [f.update(np.array([0.3 * k * 1e-3]))[0] for k in range(200)]
    assert out[0] == 0.0
    assert out[-1] == pytest.approx(0.3, rel=1e-6)


def test_filter_phase_lag_matches_its_design():
    omega, dt = 5.45, 1e-4
    tau = tau_for_phase_lag(5.0, omega)
    f = DerivativeFilter(tau, dt)
    t = np.arange(0, 20, dt)
    v = np.array([f.update(np.array([math.sin(omega * tk)]))[0] for tk in t])
    tail = t > 10
    # fit v = a cos + b sin; the lag of the derivative's cosine is atan(-b/a)
    M = np.column_stack([np.cos(omega * t[tail]), np.sin(omega * t[tail])])
    a, b = np.linalg.lstsq(M, v[tail], rcond=None)[0]
    assert math.degrees(math.atan2(b, a)) == pytest.approx(5.0, abs=0.05)


def test_bad_filter():
    with pytest.raises(ValueError):
        DerivativeFilter(0, 1e-3)
