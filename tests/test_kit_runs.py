"""kit.runs: one reference per run of a file, and the voltage limit a run was made with."""

from __future__ import annotations

import numpy as np

from labcli.labs.kit.runs import references, vmax_of
from labcli.signals import Sine, Step
from labcli.storage import Run


def test_one_run_gets_its_own_reference_and_a_batch_one_value_per_run():
    of = references([Step(0.1), Sine(0.2, 1.0), Step(0.3)])
    t = np.linspace(0.0, 3.0, 7)
    assert np.allclose(of([1])(t), Sine(0.2, 1.0).values(t))  # one run: the reference itself
    both = of([0, 2])
    assert np.allclose(both(0.5), [0.1, 0.3])


def test_the_voltage_limit_of_a_run_or_none_when_not_recorded():
    assert vmax_of(Run(None, {"params": {"rig": {"vmax": 6.0}}}, {}, {}, {}, {})) == 6.0
    assert vmax_of(Run(None, {}, {}, {}, {}, {})) is None
