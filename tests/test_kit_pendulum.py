"""The shared parts of the balancing labs."""

import numpy as np
import pytest

from labcli.errors import UsageError
from labcli.labs.kit import pendulum


def test_release_and_pushes():
    assert pendulum.release(np.radians(2)) == pytest.approx(np.radians(2))
    with pytest.raises(UsageError, match="too far from upright"):
        pendulum.release(np.radians(30))
    p = pendulum.pushes([3.0, 6.0], 0.5, 10.0)
    assert [(x.time, x.delta) for x in p] == [(3.0, 0.5), (6.0, 0.5)]
    with pytest.raises(UsageError, match="outside the run"):
        pendulum.pushes([12.0], 0.5, 10.0)


def test_velocity_noise_separates_noise_from_motion():
    t = np.arange(0, 5, 1e-3)
    rng = np.random.default_rng(0)
    smooth = np.sin(t)
    s = {
        "t": t,
        "xdot_est": smooth + 0.01 * rng.standard_normal(len(t)),
        "thetadot_est": smooth,
        "x_hat": np.column_stack([0 * t, smooth, 0 * t, smooth]),
    }
    noise = pendulum.velocity_noise(s, 0.05)
    assert noise["xdot"]["derivative"] == pytest.approx(0.01, rel=0.1)
    assert noise["thetadot"]["observer"] < 1e-4


def test_balance_metrics():
    t = np.arange(0, 10, 1e-3)
    s = {
        "t": t,
        "x": 0.01 * np.sin(t),
        "theta": 0 * t,
        "u": np.clip(10 * np.cos(t), -6, 6),
        "u_cmd": 10 * np.cos(t),
    }
    m = pendulum.balance_metrics(s, 6.0)
    assert m["x_max"] == pytest.approx(0.01, rel=1e-3) and m["u_max"] == 6.0
    assert 0 < m["saturated_time"] < 10 and m["balanced_time"] == pytest.approx(10.0)
