"""Lab 6b: observer design, prediction and an observer-based run."""

import numpy as np

from labcli.experiment import RunOptions
from labcli.labs.observer import run_observer
from labcli.storage import read_run


def test_design_and_prediction(params):
    r = run_observer(RunOptions(params=params, no_run=True))
    d = r.design
    assert d["ctrb_rank"] == 4 and d["obsv_rank"] == 4
    want = sorted([[-10, 15], [-10, -15], [-12, 17], [-12, -17]])
    assert np.abs(np.array(sorted(d["observer_poles"])) - np.array(want)).max() < 1e-6
    assert np.array(d["L"]).shape == (4, 2) and "Yang-Tits" in d["method"]
    assert 0 < r.predicted["convergence_time"] < 1.0


def test_run_stores_estimates_beside_derivatives_and_observer_is_quieter(params, tmp_path):
    path = tmp_path / "obs.h5"
    r = run_observer(RunOptions(params=params, out=path))
    assert r.status == "complete"
    m = r.measured
    assert m["thetadot_noise_observer"] < 0.2 * m["thetadot_noise_derivative"]
    assert m["xdot_noise_observer"] < m["xdot_noise_derivative"]
    run = read_run(path)
    assert run.signals["x_hat"].shape == (10000, 4)
    assert "thetadot_est" in run.signals
    assert run.predicted["estimation_error"].shape[1] == 4
    # the estimates follow the measured positions closely
    assert np.abs(run.signals["x_hat"][1000:, 2] - run.signals["theta"][1000:]).max() < 0.01
