"""The replay of a recorded voltage is the simulator itself: a run made on the virtual
IP02 replays to its own recorded positions, compiled and interpreted alike."""

from __future__ import annotations

import numpy as np

from labcli.backends.sim import SimBackend
from labcli.backends.sim_kernel import actuator, pack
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
    act = actuator(p.rig, p.sim, 1)  # the simulator's own actuator path
    args = (u, P, act, np.zeros(1, int), 1000.0, False, p.plant.half_track, np.zeros(4))
    xc, _ = replay(*args, compiled=True)
    xi, _ = replay(*args, compiled=False)
    counts = 1.0 / p.rig.cart_counts_per_m
    assert np.max(np.abs(xc[0] - x)) <= counts  # the recording is whole encoder counts
    assert np.array_equal(xc, xi)


def test_every_realism_key_replays_as_the_simulator_ran_it(tmp_path):
    """Issue 38 point 1: the simulator and identify's replay build the rig in one place
    (the kernel's table and :func:`actuator`): a run with every realism key away from
    the book (friction, static friction, pivot damping, actuator gain, an amplifier
    limit the run reaches, the DAC's range, a 3 ms delay), recorded without
    quantisation or noise, replays through identify's own path to its recorded
    positions, to rounding."""
    import dataclasses

    from labcli.identification.fit import Replayer
    from labcli.identification.records import load_records
    from labcli.params import dump_params

    p = load_params()
    sim = dataclasses.replace(
        p.sim,
        cart_viscous_damping=1.3,
        cart_coulomb_friction=0.6,
        cart_static_friction=0.8,
        pivot_damping=0.004,
        actuator_gain=1.7,
        amplifier_limit=4.0,
        actuation_delay=0.003,
        encoder_quantisation=False,
        cart_noise_counts=0.0,
    )
    rig = p.replace(sim=sim)
    (tmp_path / "rig.toml").write_text(dump_params(rig))
    from labcli.cli.main import main

    try:
        main(["step-p", "--k", "40", "--duration", "1s", "--params", str(tmp_path / "rig.toml"),
              "--out", str(tmp_path / "run.h5")])  # fmt: skip
    except SystemExit as exc:
        assert exc.code in (0, None)
    (record,) = load_records([tmp_path / "run.h5"])
    assert np.max(np.abs(record.u)) * rig.sim.actuator_gain > rig.sim.amplifier_limit
    x, _ = Replayer(load_params(tmp_path / "rig.toml"), [record]).simulate({}, 1, record)
    # the encoder reads the true position through its nominal counts per metre, and the
    # run converts with the rig's calibrated figure: the recording is that much scaled
    read_as = p.plant.nominal_counts_per_m / abs(p.rig.cart_counts_per_m)
    assert np.max(np.abs(x[0] * read_as - record.x)) <= 1e-12
