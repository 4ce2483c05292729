"""What the step-response labs share: the limits' checks and the step of a stored run."""

from pathlib import Path

import numpy as np
import pytest

from labcli.analysis import AnalysisOptions
from labcli.errors import UsageError
from labcli.labs.kit.step import check_limits, step_analysis, step_of
from labcli.storage import Run


def _run(design, t, x, ref=None):
    signals = {"t": t, "x": x} if ref is None else {"t": t, "x": x, "ref": ref}
    return Run(Path("r.h5"), {"design": design}, signals, {}, {}, {})


def test_limits_are_checked_with_their_ranges():
    check_limits(4.5, 0.5)
    check_limits(None, None)
    with pytest.raises(UsageError, match=r"--os-max: an overshoot limit lies in \[0, 100\) %"):
        check_limits(100.0, None)
    with pytest.raises(UsageError, match="--tr-max: a rise-time limit must be positive"):
        check_limits(None, 0.0)


def test_the_step_is_the_designs_else_the_last_reference_sample():
    t = np.linspace(0, 1, 11)
    assert step_of(_run({"step": 0.15}, t, t, ref=np.full(11, 0.2))) == 0.15
    assert step_of(_run({"imported": True}, t, t, ref=np.full(11, 0.2))) == 0.2
    assert step_of(_run({}, t, t)) is None


def test_step_analysis_of_a_first_order_response_and_from_a_later_step():
    t = np.arange(0, 10, 1e-3)
    x = 0.1 * (1 - np.exp(-t / 0.2))
    m = step_analysis(_run({"step": 0.1}, t, x), AnalysisOptions())
    assert m["rise_time"] == pytest.approx(0.2 * np.log(9), abs=2e-3)  # 10-90 % of e^(-t/tau)
    late = np.where(t >= 2.0, 0.1 * (1 - np.exp(-(t - 2.0) / 0.2)), 0.0)
    m2 = step_analysis(_run({"step": 0.1}, t, late), AnalysisOptions(), since=2.0)
    assert m2["rise_time"] == pytest.approx(m["rise_time"], abs=2e-3)
    assert step_analysis(_run({"step": 0.1}, t[:1], x[:1]), AnalysisOptions()) == {}
