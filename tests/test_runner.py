"""The one run loop: supervisor stops, failures and interrupts end with 0 V and a file."""

import dataclasses

import numpy as np
import pytest

from labcli.backends.base import counts_to_si, wrap_angle
from labcli.backends.sim import SimBackend, Start
from labcli.controllers import ProportionalController
from labcli.runner import (
    ABORTED,
    COMPLETE,
    INTERRUPTED,
    Interrupted,
    MemorySink,
    RunSpec,
    Supervisor,
    run_loop,
)
from labcli.storage import RunPlan, RunWriter, read_run


class Constant:
    """A controller that commands a constant voltage, optionally failing at a tick."""

    signals = ()

    def __init__(self, volts, fail_at=None, exc=None):
        self.volts, self.fail_at, self.k = volts, fail_at, 0
        self.exc = exc if exc is not None else RuntimeError("boom")

    def reset(self, n, dt):
        self.k = 0

    def step(self, meas, ref):
        if self.fail_at is not None and self.k == self.fail_at:
            raise self.exc
        self.k += 1
        return np.full(len(meas.x), self.volts)

    def applied(self, volts):
        self.last_applied = volts.copy()

    def record(self):
        return {}

    def describe(self):
        return {"type": "constant"}


class SpyBackend(SimBackend):
    """The simulator, remembering every voltage written and whether it was closed."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.written, self.closed = [], False

    def write_volts(self, volts):
        self.written.append(np.array(volts))
        super().write_volts(volts)

    def close(self):
        self.closed = True
        super().close()


def test_a_complete_run_records_every_tick(params):
    sink = MemorySink()
    backend = SpyBackend(params)
    out = run_loop(
        backend,
        ProportionalController(16.2),
        lambda t: 0.1,
        RunSpec(rate=500, duration=1.0),
        params.rig,
        sink,
    )
    assert out.status == COMPLETE and out.rigs[0].samples == 500
    s = sink.signals(0)
    assert len(s["t"]) == 500 and s["t"][1] == pytest.approx(0.002)
    assert s["u"][0] == pytest.approx(16.2 * 0.1)
    assert backend.closed and backend._volts[0] == 0.0


def test_output_is_clipped_to_vmax_and_commanded_value_kept(params):
    sink = MemorySink()
    run_loop(
        SimBackend(params),
        ProportionalController(100.0),
        lambda t: 0.3,
        RunSpec(rate=1000, duration=0.05),
        params.rig,
        sink,
    )
    s = sink.signals(0)
    assert s["u"].max() == params.rig.vmax and s["u_cmd"][0] == pytest.approx(30.0)


def test_supervisor_stops_at_the_track_limit_with_0_V(ideal):
    """The position alone: a cart pushed past the limit is stopped there with 0 V."""
    sink = MemorySink()
    backend = SpyBackend(ideal, start=Start(x=0.0))
    rig = dataclasses.replace(ideal.rig, braking_time=1e-9)  # judge the position only
    out = run_loop(
        backend, Constant(6.0), lambda t: 0.0, RunSpec(rate=1000, duration=5.0), rig, sink
    )
    assert out.status == ABORTED
    assert "software track limit" in out.reason and "0.370 m" in out.reason
    s = sink.signals(0)
    assert abs(s["x"][-1]) > ideal.rig.track_limit
    assert s["u"][-1] == 0.0 and backend.written[-1][0] == 0.0
    assert len(s["t"]) == out.rigs[0].samples < 5000


def _coast(backend: SimBackend, seconds: float) -> float:
    """Let the cart run on at 0 V after a run; returns where it comes to rest [m] (from
    the encoder's zero)."""
    for _ in range(int(seconds / backend.dt)):
        backend.write_volts(np.zeros(1))
        backend.advance()
    return float(backend.read().x[0])


@pytest.mark.parametrize("name", ["ideal", "params"])
def test_a_fast_cart_is_stopped_where_it_can_still_brake_before_the_limit(name, request):
    """At full voltage the cart is stopped once it would coast past rig.coast_limit (10 mm
    inside the end stops) at 0 V (its rest point x + braking_time * xdot), so it comes to
    rest short of the end stop: on the book's model exactly (viscous braking), on the
    course's rig sooner (its Coulomb friction)."""
    p = request.getfixturevalue(name)
    sink = MemorySink()
    backend = SpyBackend(p)
    out = run_loop(
        backend, Constant(6.0), lambda t: 0.0, RunSpec(rate=1000, duration=5.0), p.rig, sink
    )
    assert out.status == ABORTED
    assert out.reason.startswith("cart stopped short of the end stop: at x = +")
    assert "past ±0.397 m (rig.coast_limit)" in out.reason
    s = sink.signals(0)
    assert s["x"][-1] < p.rig.track_limit - 0.04  # stopped before the track limit
    assert s["u"][-1] == 0.0 and backend.written[-1][0] == 0.0
    rest = _coast(backend, 2.0)
    assert rest <= p.rig.coast_limit + 0.002  # one tick's travel at most
    assert rest < p.plant.half_track  # short of the end stop
    assert rest > s["x"][-1] + 0.02  # it did coast


def test_a_cart_pinned_on_an_end_stop_ends_the_run_as_stalled(params):
    """Started 0.3 m off centre, a step toward the near end stop pins the cart there: the
    motor pushing with the cart not moving for rig.stall_time ends the run at 0 V."""
    sink = MemorySink()
    backend = SpyBackend(params, start=Start(x=0.3))  # 0.107 m from the +x end stop
    out = run_loop(
        backend,
        ProportionalController(100.0),  # 4.3 V on the end stop
        lambda t: 0.15,
        RunSpec(rate=500, duration=4.0),
        params.rig,
        sink,
    )
    assert out.status == ABORTED
    assert out.reason.startswith("cart stalled: end stop or blocked")
    s = sink.signals(0)
    assert s["x"][-1] == pytest.approx(params.plant.half_track - 0.3, abs=2e-4)
    pinned = np.flatnonzero(np.abs(s["x"] - s["x"][-1]) < 1e-3)
    # ended rig.stall_time after the cart stopped against it, with 0 V
    assert (len(s["t"]) - pinned[0]) / 500 == pytest.approx(params.rig.stall_time, abs=0.01)
    assert s["u"][-1] == 0.0 and s["u"][-2] > 4.0


def test_a_gently_driven_cart_at_rest_is_not_a_stall(params):
    """Below rig.stall_volts a cart held by its friction is a cart at rest, not a stall."""
    sink = MemorySink()
    out = run_loop(
        SpyBackend(params, start=Start(x=0.3)),
        Constant(params.rig.stall_volts * 0.9),
        lambda t: 0.0,
        RunSpec(rate=500, duration=2.0),
        dataclasses.replace(params.rig, track_limit=0.4),
        sink,
    )
    assert out.status == "complete", out.reason


def test_supervisor_stops_a_balancing_run_when_the_pendulum_falls(ideal):
    sink = MemorySink()
    backend = SpyBackend(ideal, start=Start(pendulum="upright", theta=0.05))
    out = run_loop(
        backend,
        Constant(0.0),
        lambda t: 0.0,
        RunSpec(rate=1000, duration=5.0, balancing=True),
        ideal.rig,
        sink,
    )
    assert out.status == ABORTED and out.reason.startswith("pendulum fell")
    assert backend.written[-1][0] == 0.0


def test_non_finite_command_is_stopped(params):
    out = run_loop(
        SimBackend(params),
        Constant(np.nan),
        lambda t: 0.0,
        RunSpec(rate=1000, duration=1.0),
        params.rig,
        MemorySink(),
    )
    assert out.status == ABORTED and "non-finite value of u_cmd" in out.reason


def test_controller_exception_ends_with_0_V_and_a_valid_file(params, tmp_path):
    path = tmp_path / "r.h5"
    writer = RunWriter(path, {"lab": "test"}, [RunPlan()])
    backend = SpyBackend(params)
    out = run_loop(
        backend,
        Constant(2.0, fail_at=700),
        lambda t: 0.0,
        RunSpec(rate=1000, duration=2.0),
        params.rig,
        writer,
    )
    writer.finish(out.status, out.reason, {})
    assert out.status == ABORTED and "RuntimeError: boom" in out.reason
    assert backend._volts[0] == 0.0 and backend.closed
    run = read_run(path)
    assert run.status == "aborted" and len(run.signals["t"]) == 700


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), Interrupted("terminated by signal SIGTERM")])
def test_interrupt_keeps_every_sample_up_to_it(params, exc):
    sink = MemorySink()
    backend = SpyBackend(params)
    out = run_loop(
        backend,
        Constant(1.0, fail_at=321, exc=exc),
        lambda t: 0.0,
        RunSpec(rate=1000, duration=2.0),
        params.rig,
        sink,
    )
    assert out.status == INTERRUPTED
    assert len(sink.signals(0)["t"]) == 321
    assert backend._volts[0] == 0.0
    assert ("SIGTERM" in out.reason) == isinstance(exc, Interrupted)


def test_batch_of_rigs_stops_each_rig_on_its_own(ideal):
    sink = MemorySink()
    gains = np.array([5.0, 200.0])
    out = run_loop(
        SimBackend(ideal, n=2),
        ProportionalController(gains),
        lambda t: 0.1,
        RunSpec(rate=1000, duration=2.0),
        ideal.rig,
        sink,
    )
    assert [r.status for r in out.rigs] == [COMPLETE, COMPLETE]
    # a far reference makes the high-gain rig overshoot past the limit
    out = run_loop(
        SimBackend(ideal, n=2),
        ProportionalController(gains),
        lambda t: 0.369,
        RunSpec(rate=1000, duration=2.0),
        ideal.rig,
        MemorySink(),
    )
    assert out.rigs[0].status == COMPLETE and out.rigs[1].status == ABORTED
    assert out.status == ABORTED and "1 of 2 runs" in out.reason


def test_counts_conversion_and_angle_wrapping(params):
    counts = np.array([[43958.84, -651.8986 * 0.5]])
    x, th, _ = counts_to_si(counts, params.rig, "upright")
    assert x[0] == pytest.approx(1.0) and th[0] == pytest.approx(0.5, rel=1e-6)
    _, th, cont = counts_to_si(
        np.array([[0.0, 0.0], [0.0, -651.8986 * 0.1]]), params.rig, "hanging"
    )
    assert th[0] == pytest.approx(np.pi)
    # 0.1 rad past hanging: wrapped to -pi + 0.1, but continuous for differentiation
    assert th[1] == pytest.approx(-np.pi + 0.1, rel=1e-6)
    assert cont[1] == pytest.approx(np.pi + 0.1, rel=1e-6)
    assert wrap_angle(np.array([-np.pi, 3 * np.pi / 2])).tolist() == pytest.approx(
        [np.pi, -np.pi / 2]
    )


def test_supervisor_passes_a_healthy_state(params):
    sup = Supervisor(params.rig, balancing=True)
    assert sup.check(np.zeros(3), np.zeros(3), np.zeros(3)) is None  # the fast path


def test_a_write_cut_short_by_a_signal_is_redone_whole(params, tmp_path):
    """A Ctrl-C that lands inside a paced loop's spread write loses no samples: the piece
    it cut short is written again, whole, at its place, by the teardown's flush."""

    class Flaky(MemorySink):
        def __init__(self):
            super().__init__()
            self.cut = False

        def append(self, run, block, start=None):
            super().append(run, block, start)
            if "counts" in block and not self.cut:  # stored, then the signal arrives
                self.cut = True
                raise KeyboardInterrupt

    class Paced(SimBackend):
        paced = True  # the spread writes of a loop paced by a clock, without the waiting

    sink = Flaky()
    backend = Paced(params, start=Start())
    spec = RunSpec(1000, 2.0, hand_over=0.0)  # each block to the sink as it fills
    out = run_loop(backend, ProportionalController(16.2), lambda t: 0.1, spec, params.rig, sink)
    assert out.status == INTERRUPTED
    s = sink.signals(0)
    lengths = {name: len(v) for name, v in s.items()}
    assert len(set(lengths.values())) == 1, lengths  # every signal has every sample
    assert np.allclose(s["t"], np.arange(lengths["t"]) / 1000, atol=1e-12)


def test_an_unpaced_loop_hands_its_blocks_over_together_and_keeps_every_sample(params):
    """The simulator fills a 250 ms block in a millisecond: its blocks reach the sink
    joined (every signal of a stretch in one block), and the sink holds what it holds when
    each block is handed over as it fills."""

    class Counting(MemorySink):
        def __init__(self):
            super().__init__()
            self.appends = 0

        def append(self, run, block, start=None):
            self.appends += 1
            super().append(run, block, start)

    def run(spec: RunSpec) -> Counting:
        sink = Counting()
        backend = SimBackend(params, start=Start(), seeds=[3])
        out = run_loop(backend, ProportionalController(16.2), lambda t: 0.1, spec, params.rig, sink)
        assert out.status == "complete"
        return sink

    joined, each = run(RunSpec(1000, 60.0)), run(RunSpec(1000, 60.0, hand_over=0.0))
    got, expected = joined.signals(0), each.signals(0)
    assert got.keys() == expected.keys() and len(expected["t"]) == 60_000
    for name, values in expected.items():
        if name != "compute_time":  # the wall-clock time a tick took
            assert np.array_equal(got[name], values), name
    # 240 blocks of 14 signals handed over one signal at a time, against at most one
    # append per block (in practice one per 8,192 samples)
    assert joined.appends * 10 <= each.appends
