"""The replay of a recorded voltage is the simulator itself: a run made on the virtual
IP02 replays to its own recorded positions, compiled and interpreted alike."""

from __future__ import annotations

import numpy as np

from labcli.backends.sim import SimBackend
from labcli.backends.sim_kernel import pack
from labcli.controllers import ProportionalController
from labcli.identification.replay import replay
from labcli.params import load_params
from labcli.runner import MemorySink, RunSpec, run_loop


def test_a_simulated_run_replays_to_its_own_positions():
    p = load_params()
    sink = MemorySink()
    run_loop(
        SimBackend(p, n=1), ProportionalController(20.0), lambda t: 0.15,
        RunSpec(rate=1000.0, duration=0.8), p.rig, sink,
    )  # fmt: skip
    u, x = sink.signals(0)["u"], sink.signals(0)["x"]
    P = pack(p.plant, p.sim, 1)
    act = np.array(
        [
            [
                1.0 / p.rig.amplifier_gain,
                p.rig.dac_range,
                p.rig.amplifier_gain * p.sim.actuator_gain,
                p.sim.amplifier_limit,
            ]
        ]
    )
    args = (u, P, act, np.zeros(1, int), 1000.0, False, p.plant.half_track, np.zeros(4))
    xc, _ = replay(*args, compiled=True)
    xi, _ = replay(*args, compiled=False)
    counts = 1.0 / p.rig.cart_counts_per_m
    assert np.max(np.abs(xc[0] - x)) <= counts  # the recording is whole encoder counts
    assert np.array_equal(xc, xi)
