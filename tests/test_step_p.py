"""The step-p lab end to end on the simulator."""

import numpy as np
import pytest

from labcli.errors import UsageError
from labcli.labs.common import RunOptions
from labcli.labs.step_p import run_step_p
from labcli.storage import read_run


def test_ideal_simulator_matches_the_prediction_within_1_mm(ideal, tmp_path):
    opts = RunOptions(params=ideal, out=tmp_path / "ideal.h5")
    result = run_step_p(opts, K=16.2, step=0.15)
    assert result.status == "complete"
    run = read_run(result.run)
    measured, predicted = run.signals["x"], run.predicted["x"]
    assert len(measured) == len(predicted) == 3000
    assert np.abs(measured - predicted).max() < 1e-3
    assert result.measured["rise_time"] == pytest.approx(result.predicted["rise_time"], abs=0.005)


def test_no_run_predicts_without_a_backend(params):
    result = run_step_p(RunOptions(params=params, no_run=True), K=16.2, step=1.0)
    assert result.measured is None and result.run is None
    assert result.predicted["rise_time"] == pytest.approx(0.4195, abs=0.002)


def test_a_step_beyond_the_track_is_refused_before_running(params, tmp_path):
    with pytest.raises(UsageError, match="software track limit"):
        run_step_p(RunOptions(params=params, out=tmp_path / "x.h5"), K=16.2, step=1.0)
    assert not (tmp_path / "x.h5").exists()


def test_realistic_rig_leaves_a_steady_state_error(params, tmp_path):
    result = run_step_p(RunOptions(params=params, no_save=True), K=16.2, step=0.15)
    assert result.run is None
    assert result.measured["steady_state_error"] > 0.001  # friction stops the cart short
