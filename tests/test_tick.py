"""The compiled tick (labcli.tick) against the Python reference: the controllers, the
derivative filter and the supervisor of labcli, stepped side by side on the same inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labcli.backends.base import counts_to_si
from labcli.controllers import (
    LeadController,
    Measurement,
    ProportionalController,
    StateFeedbackController,
    ZeroController,
)
from labcli.estimation import DerivativeFilter
from labcli.labs.kit import pendulum
from labcli.params import coast_distance
from labcli.runner import STALL_BAND, Supervisor, stall_ticks
from labcli.tick import CompiledTick, kernels, limits

DT = 1e-3
TICKS = 1500


@pytest.fixture(autouse=True)
def _compiled(monkeypatch):
    """Every kernel compiled (labcli.jit): a short run would otherwise be interpreted, and
    these tests are about the compiled code (test_jit.py compares the two)."""
    monkeypatch.setenv("LABCLI_JIT", "compiled")


def _controllers(params):
    from labcli.state_feedback import design_place

    K, _ = design_place(
        params.plant, pendulum.poles_from("-1.9+10j,-1.9-10j,-1.6+1.3j,-1.6-1.3j", (), "--poles")
    )
    p_obs = pendulum.poles_from("-10+15j,-10-15j,-12+17j,-12-17j", (), "--observer-poles")
    return {
        "zero": (ZeroController(), False),
        "proportional per rig": (ProportionalController([16.2, 29.3, 70.0]), False),
        "lead": (LeadController([5.0, 4.7, 5.62], [12.0, 12.0, 15.0], 200.0), False),
        "state feedback": (StateFeedbackController(K), True),
        "observer": (pendulum.controller(params.plant, K, "observer", p_obs), True),
    }


def _inputs(n: int, balancing: bool):
    """Positions and angles of ``n`` rigs over the ticks, with a rig that passes the
    track limit, one whose angle goes non-finite and (balancing) one that falls."""
    t = np.arange(TICKS) * DT
    rng = np.random.default_rng(3)
    x = 0.1 * np.sin(3 * t)[:, None] + 1e-4 * rng.standard_normal((TICKS, n))
    theta = 0.02 * np.cos(5 * t)[:, None] + 1e-3 * rng.standard_normal((TICKS, n))
    x[900:, 0] = 0.5  # past the 0.37 m track limit from tick 900
    theta[1100, 1] = math.nan
    if balancing:
        theta[1300:, 2] = 0.6  # fallen
    else:
        x[400:, 2] = x[400, 2]  # held still short of its reference: a stall if driven hard
    if n > 3:  # heading for the limit at 1.5 m/s: stopped before it, where it can brake
        x[:, 3] = np.minimum(0.0 + 1.5 * t, 0.36)
    ref = np.where(t >= 0.2, 0.15, 0.0)[:, None] * np.ones(n)
    return t, x, theta, ref


@pytest.mark.parametrize(
    "name", ["zero", "proportional per rig", "lead", "state feedback", "observer"]
)
def test_the_compiled_tick_equals_the_python_tick(params, name):
    controller, balancing = _controllers(params)[name]
    rig, n = params.rig, 4 if name in ("zero", "state feedback", "observer") else 3
    t, x, theta, ref = _inputs(n, balancing)
    vmax = rig.vmax

    # the Python reference: what run_loop did before the tick was compiled
    velocity = DerivativeFilter(0.005, DT)
    supervisor = Supervisor(rig, balancing, 1 / DT)
    controller.reset(n, DT)
    active = np.ones(n, bool)
    py = {k: np.zeros((TICKS, n)) for k in ("xdot", "thetadot", "u_cmd", "u")}
    py_hat, py_stops = np.zeros((TICKS, n, 4)), {}
    for k in range(TICKS):
        xd, td = velocity.update_pair(x[k], theta[k])
        meas = Measurement(t[k], x[k], xd, theta[k], td)
        u_cmd = np.broadcast_to(np.asarray(controller.step(meas, ref[k]), float), (n,))
        stops = supervisor.check(x[k], theta[k], u_cmd, xd)
        for i, why in enumerate(stops or []):
            if why is not None and active[i]:
                active[i] = False
                py_stops[i] = (k, why)
        u = np.where(active, np.clip(u_cmd, -vmax, vmax), 0.0)
        controller.applied(u)
        py["xdot"][k], py["thetadot"][k], py["u_cmd"][k], py["u"][k] = xd, td, u_cmd, u
        if "x_hat" in controller.record():
            py_hat[k] = controller.record()["x_hat"]

    # the compiled tick on the same inputs
    controller.reset(n, DT)
    velocity = DerivativeFilter(0.005, DT)
    consts = limits(
        velocity._a,
        velocity._b,
        vmax,
        rig.track_limit,
        rig.pendulum_fallen_angle,
        balancing,
        rig.braking_time,
        rig.stall_volts,
        stall_ticks(rig, 1 / DT),
        STALL_BAND,
        rig.coast_limit,
        rig.braking_friction,
    )
    tick = CompiledTick(controller.linear_law(n, DT), n, consts)
    active = np.ones(n, bool)
    c = {k: np.zeros((TICKS, n)) for k in py}
    c_hat, c_stops = np.zeros((TICKS, n, 4)), {}
    for k in range(TICKS):
        out, verdict = tick(x[k], theta[k], theta[k], ref[k], active)
        for i in np.flatnonzero(verdict):
            c_stops[i] = (
                k,
                supervisor.reason(
                    int(verdict[i]), x[k, i], theta[k, i], out[i, 2], out[i, 0], out[i, 2]
                ),
            )
        for j, key in enumerate(("xdot", "thetadot", "u_cmd", "u")):
            c[key][k] = out[:, j]
        if tick.law.records:
            c_hat[k] = tick.used
    for key in py:
        np.testing.assert_allclose(c[key], py[key], rtol=1e-12, atol=1e-12, err_msg=key)
    np.testing.assert_allclose(c_hat, py_hat, rtol=1e-12, atol=1e-12)
    assert c_stops == py_stops
    assert c_stops[0][0] == 900 and "track limit" in c_stops[0][1]
    assert c_stops[1][0] == 1100 and c_stops[1][1].startswith("non-finite value of theta")
    if n > 3:  # stopped where 1.5 m/s still coasts to the coast limit at 0 V
        k, why = c_stops[3]
        assert why.startswith("cart stopped short of the end stop")
        coasts = coast_distance(1.5, rig.braking_time, rig.braking_friction)
        assert x[k, 3] == pytest.approx(rig.coast_limit - coasts, abs=2e-3)
    if name == "proportional per rig":  # 70 V/m against a held cart: 4 V
        k, why = c_stops[2]
        assert why.startswith("cart stalled: end stop or blocked")
        assert k == 400 + stall_ticks(rig, 1 / DT) - 1


def test_the_compiled_counts_conversion_is_the_python_one(params):
    rng = np.random.default_rng(0)
    counts = np.column_stack(
        [rng.integers(-20000, 20000, 500), rng.integers(-9000, 9000, 500)]
    ).astype(float)
    counts[0, 1] = -2048.0  # exactly pi from hanging: wraps to +pi
    for pose in ("hanging", "upright"):
        si = np.zeros((500, 3))
        kernels()["counts_to_si"](
            counts,
            params.rig.cart_counts_per_m,
            params.rig.pendulum_counts_per_rad,
            pose == "hanging",
            si,
        )
        x, theta, cont = counts_to_si(counts, params.rig, pose)
        assert np.array_equal(si[:, 0], x)
        assert np.array_equal(si[:, 2], cont)
        np.testing.assert_allclose(si[:, 1], theta, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("name", "pose", "seconds", "step"),
    [
        ("lead", "absent", 2.0, 0.1),
        ("observer", "upright", 3.0, 0.1),
        ("state feedback", "upright", 3.0, 0.1),
        ("proportional per rig", "absent", 2.0, 0.1),
        ("proportional per rig", "absent", 2.0, 0.36),  # K = 70 overshoots: stopped short
    ],
)
def test_the_simulators_compiled_loop_equals_the_python_loop(
    params, monkeypatch, name, pose, seconds, step
):
    """The same rigs (noise, quantisation, friction, delay: the default realism) run by
    the Python loop, which calls the compiled tick once a tick as on the rig, and by the
    simulator's compiled block loop: every recorded sample is the same."""
    from labcli.backends.sim import SimBackend, Start
    from labcli.runner import MemorySink, RunSpec, run_loop
    from labcli.signals import Step

    def run(blocks: bool):
        monkeypatch.setattr(SimBackend, "runs_blocks", property(lambda self: blocks))
        controller, balancing = _controllers(params)[name]
        backend = SimBackend(
            params,
            n=3,
            start=Start(pendulum=pose, theta=0.03 if pose == "upright" else 0.0),
            seeds=[4, 5, 6],
        )
        sink = MemorySink()
        spec = RunSpec(rate=1000.0, duration=seconds, balancing=balancing)
        out = run_loop(backend, controller, Step(step, start=0.5).values, spec, params.rig, sink)
        return out, [sink.signals(i) for i in range(3)]

    slow, slow_signals = run(False)
    fast, fast_signals = run(True)
    if step > 0.3:
        reason = fast.rigs[2].reason
        assert fast.rigs[2].status == "aborted" and (
            "track limit" in reason or "end stop" in reason
        )
    assert (fast.status, fast.reason) == (slow.status, slow.reason)
    assert [(r.status, r.reason, r.samples) for r in fast.rigs] == [
        (r.status, r.reason, r.samples) for r in slow.rigs
    ]
    for a, b in zip(fast_signals, slow_signals, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            if key == "compute_time":
                continue
            assert np.array_equal(a[key], b[key], equal_nan=True), key


@pytest.mark.parametrize(
    "name", ["zero", "proportional per rig", "lead", "state feedback", "observer"]
)
def test_a_runs_first_tick_compiles_nothing(params, name):
    """numba compiles a new signature on a call with new argument types; the tick is
    warmed before a board opens, so a run's first tick must hit that signature (a
    compile inside the board's watchdog would stop the run)."""
    controller, balancing = _controllers(params)[name]
    tick = kernels()["tick"]
    known = set(tick.signatures)
    n = 3
    controller.reset(n, DT)
    velocity = DerivativeFilter(0.005, DT)
    consts = limits(velocity._a, velocity._b, 6.0, 0.37, 0.5, balancing)
    compiled = CompiledTick(controller.linear_law(n, DT), n, consts)
    # what the run loop hands it: a backend's reading, the reference as run_loop makes it
    counts = np.array([[100, 7], [-50, 3], [0, 0]], dtype=np.int64)
    x, theta, cont = counts_to_si(counts, params.rig, "upright")
    ref = np.full(n, np.asarray(0.1, dtype=float))
    compiled(x, theta, cont, ref, np.ones(n, dtype=bool))
    assert set(tick.signatures) == known
