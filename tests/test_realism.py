"""The default virtual rig reproduces the course's hardware observations (issue: realism)."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import fit_realism


def test_default_realism_meets_every_hardware_observation(params):
    values = {k: float(getattr(params.sim, k)) for k in fit_realism.FIT_KEYS}
    summary = fit_realism.simulate(params, [values])[0]
    assert fit_realism.meets(summary) == {k: True for k in fit_realism.meets(summary)}
    assert summary["tr16"] == pytest.approx(0.40, rel=0.15)
    assert 38 <= summary["k_tr"] <= 65 and 26 <= summary["k_os"] <= 40
