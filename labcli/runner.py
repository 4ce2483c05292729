"""The one run loop, shared by every backend, and its safety supervisor.

Per tick, for ``n`` rigs at once (the hardware is ``n = 1``):

    read (SI, from the backend) -> estimate velocities -> controller -> supervisor
    -> clip to +/- vmax -> write -> record -> advance

The supervisor writes 0 V and ends a rig's run, with the reason recorded, when the cart
passes the software track limit, the pendulum has fallen in a balancing lab, or any
value is not finite. Whatever happens (a normal end, a supervisor stop, an exception in
the controller, Ctrl-C) the backend gets 0 V and is closed, and every recorded sample
reaches the sink.
"""

from __future__ import annotations

import gc
import math
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from labcli import jit
from labcli.backends.base import Backend, BackendUnavailable
from labcli.controllers import Controller, Measurement
from labcli.errors import RunAborted
from labcli.estimation import DerivativeFilter
from labcli.interrupts import uninterruptible
from labcli.params import Rig, coast_distance
from labcli.storage import BASE_SIGNALS, SignalSpec
from labcli.tick import coast_length
from labcli.writer_thread import BackgroundSink

COMPLETE, INTERRUPTED, ABORTED = "complete", "interrupted", "aborted"


class Interrupted(KeyboardInterrupt):
    """Raised by a signal handler (SIGTERM) to stop a run like Ctrl-C does."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Sink(Protocol):
    """Where recorded samples go (a :class:`~labcli.storage.RunWriter` or memory)."""

    def append(self, run: int, block: dict[str, NDArray], start: int | None = None) -> None:
        """Write samples (axis 0) of stored run ``run`` from sample ``start`` on (None:
        after those it has); writing the same piece again must be harmless. A sink with
        a true ``takes_rigs`` attribute is given every rig's samples at once instead
        (axis 1: rig ``offset + i``), samples past a rig's end included."""

    def flush(self) -> None:
        """Make appended samples durable."""


class MemorySink:
    """Keeps every sample in memory (``--no-save`` and batch studies)."""

    def __init__(self) -> None:
        self._blocks: dict[int, dict[str, dict[int, NDArray]]] = {}

    def append(self, run: int, block: dict[str, NDArray], start: int | None = None) -> None:
        """Store a copy of the block (at sample ``start``: storing it again is harmless)."""
        store = self._blocks.setdefault(run, {})
        for name, values in block.items():
            pieces = store.setdefault(name, {})
            at = start if start is not None else sum(len(v) for v in pieces.values())
            pieces[at] = np.array(values)

    def flush(self) -> None:
        """Nothing to do in memory."""

    def drop(self, run: int) -> None:
        """Forget the samples of stored run ``run`` (analysed already)."""
        self._blocks.pop(run, None)

    def signals(self, run: int) -> dict[str, NDArray]:
        """All samples of stored run ``run``, concatenated."""
        return {
            k: np.concatenate([v[at] for at in sorted(v)])
            for k, v in self._blocks.get(run, {}).items()
        }


@dataclass
class RunSpec:
    """How to run: rate [Hz], duration [s] and what the supervisor watches."""

    rate: float
    duration: float
    balancing: bool = False
    velocity_tau: float = 0.005
    flush_interval: float = 0.25
    #: wall-clock time [s] between hand-overs of an unpaced loop's blocks to the sink
    #: (0: each block as it fills, as a paced loop's)
    hand_over: float = 0.25

    @property
    def samples(self) -> int:
        """Number of ticks in the run."""
        return int(round(self.duration * self.rate))


@dataclass
class RigOutcome:
    """How one rig's run ended."""

    status: str
    reason: str | None
    samples: int


@dataclass
class RunOutcome:
    """How a run ended: overall and per rig."""

    status: str
    reason: str | None
    rigs: list[RigOutcome] = field(default_factory=list)
    error: str | None = None
    stop_time: float | None = None  # t of the last recorded tick [s]; 0 V was written after it
    #: a stop signal that came during the teardown, for the caller to act on once the run
    #: is stored
    late: KeyboardInterrupt | None = None


#: a cart that moves less than this [m] while its motor pushes hard is not moving
STALL_BAND = 1e-3


class Supervisor:
    """Safety checks shared by every backend; returns why each rig must stop.

    A rig stops when its cart passes the software track limit, or would coast past
    ``rig.coast_limit`` (just inside the end stops) at 0 V (its rest point, by
    :func:`~labcli.params.coast_distance`); when its motor is driven with
    at least ``rig.stall_volts`` for ``rig.stall_time`` while the cart stays within
    :data:`STALL_BAND` (an end stop, a blocked cart); when the pendulum has fallen in a
    balancing lab; or on any value that is not finite. The compiled tick
    (:mod:`labcli.tick`) makes the same judgments.
    """

    def __init__(self, rig: Rig, balancing: bool, rate: float = 500.0) -> None:
        self.rig = rig
        self.balancing = balancing
        self.stall_ticks = stall_ticks(rig, rate)
        self._anchor: NDArray | None = None
        self._held: NDArray | None = None

    def check(
        self,
        x: NDArray,
        theta: NDArray,
        u_cmd: NDArray,
        xdot: NDArray | None = None,
        volts: NDArray | None = None,
    ) -> list[str | None] | None:
        """Reasons to stop, one per rig; None when every rig may carry on (the fast path).
        ``xdot`` [m/s] is the cart's estimated velocity, ``volts`` [V] what its motor gets
        this tick (default: ``u_cmd`` clipped to the voltage limit)."""
        rig = self.rig
        xdot = np.zeros_like(x) if xdot is None else xdot
        volts = np.clip(u_cmd, -rig.vmax, rig.vmax) if volts is None else volts
        if self._anchor is None or len(self._anchor) != len(x):
            self._anchor, self._held = np.array(x, dtype=float), np.zeros(len(x))
        if len(x) == 1 and self._one_is_fine(x[0], theta[0], u_cmd[0], xdot[0], volts[0]):
            return None  # the rig's common case, in floats: a tick on the rig has a deadline
        if len(x) > 1:
            pushing = (np.abs(volts) >= rig.stall_volts) & (np.abs(x - self._anchor) < STALL_BAND)
            self._held = np.where(pushing, self._held + 1, 0)
            self._anchor = np.where(pushing, self._anchor, x)
        rest = x + coast_distance(xdot, rig.braking_time, rig.braking_friction)
        # one reduction for the common case: |x| and u within bounds (NaN fails both tests)
        worst_x = np.max(np.abs(x))
        worst_u = np.max(np.abs(u_cmd))
        worst_theta = np.max(np.abs(theta))
        ok = worst_x <= rig.track_limit and worst_u < np.inf and worst_theta < np.inf
        ok = ok and np.max(np.abs(rest)) <= rig.coast_limit
        ok = ok and (self.stall_ticks == 0 or np.max(self._held) < self.stall_ticks)
        if self.balancing:
            ok = ok and worst_theta <= rig.pendulum_fallen_angle
        if ok:
            return None
        from labcli.tick import FALLEN, NON_FINITE, OK, PAST_TRACK, STALLED, WOULD_PASS_TRACK

        finite = np.isfinite(u_cmd) & np.isfinite(x) & np.isfinite(theta)
        reasons: list[str | None] = []
        for i in range(len(x)):
            if not finite[i]:
                code = NON_FINITE
            elif abs(x[i]) > rig.track_limit:
                code = PAST_TRACK
            elif abs(rest[i]) > rig.coast_limit:
                code = WOULD_PASS_TRACK
            elif self.balancing and abs(theta[i]) > rig.pendulum_fallen_angle:
                code = FALLEN
            elif self.stall_ticks and self._held[i] >= self.stall_ticks:
                code = STALLED
            else:
                code = OK
            reasons.append(self.reason(code, x[i], theta[i], u_cmd[i], xdot[i], volts[i]))
        return reasons

    def _one_is_fine(self, x: float, theta: float, u_cmd: float, xdot: float, volts: float) -> bool:
        """One rig's stall count updated, and whether it may carry on (False: judge it
        on the arrays, for the reason)."""
        rig = self.rig
        if abs(volts) >= rig.stall_volts and abs(x - self._anchor[0]) < STALL_BAND:
            self._held[0] += 1
        else:
            self._anchor[0], self._held[0] = x, 0
        if not abs(x) <= rig.track_limit or not abs(u_cmd) < math.inf:
            return False
        if not abs(theta) < math.inf or (self.balancing and abs(theta) > rig.pendulum_fallen_angle):
            return False
        if self.stall_ticks and self._held[0] >= self.stall_ticks:
            return False
        speed = abs(xdot)
        coast = coast_length(speed, rig.braking_time, rig.braking_friction)
        return abs(x + math.copysign(coast, xdot)) <= rig.coast_limit

    def reason(
        self,
        code: int,
        x: float,
        theta: float,
        u_cmd: float,
        xdot: float = 0.0,
        volts: float = 0.0,
    ) -> str | None:
        """The one line for a verdict of :mod:`labcli.tick` (None for :data:`OK`)."""
        from labcli.tick import FALLEN, NON_FINITE, PAST_TRACK, STALLED, WOULD_PASS_TRACK

        rig = self.rig
        if code == NON_FINITE:
            names = [
                n for n, v in (("x", x), ("theta", theta), ("u_cmd", u_cmd)) if not math.isfinite(v)
            ]
            return f"non-finite value of {', '.join(names)}"
        if code == PAST_TRACK:
            return (
                f"cart passed the software track limit: |x| = {abs(x):.3f} m > "
                f"{rig.track_limit:.3f} m"
            )
        if code == WOULD_PASS_TRACK:
            return (
                f"cart stopped short of the end stop: at x = {x:+.3f} m and {xdot:+.2f} m/s "
                f"it would coast to "
                f"{x + coast_distance(xdot, rig.braking_time, rig.braking_friction):+.3f} m "
                "at 0 V, past "
                f"±{rig.coast_limit:.3f} m (rig.coast_limit)"
            )
        if code == FALLEN:
            return (
                f"pendulum fell: |theta| = {math.degrees(abs(theta)):.1f} deg > "
                f"{math.degrees(rig.pendulum_fallen_angle):.1f} deg"
            )
        if code == STALLED:
            pushing = min(abs(volts), rig.vmax)
            return (
                f"cart stalled: end stop or blocked (the motor at {pushing:.1f} V or more "
                f"for {rig.stall_time:g} s, the cart within {STALL_BAND * 1000:g} mm of "
                f"x = {x:+.3f} m): centre the cart and check that nothing holds it"
            )
        return None


def stall_ticks(rig: Rig, rate: float) -> int:
    """The ticks at ``rate`` [Hz] a stall must last to end a run (``rig.stall_time``)."""
    return max(1, int(round(rig.stall_time * rate)))


class _Recorder:
    """Collects samples in blocks and hands each rig's valid part to the sink (on a
    paced loop a :class:`~labcli.writer_thread.BackgroundSink`, which writes it from a
    thread of its own)."""

    def __init__(
        self,
        n: int,
        block: int,
        specs: Sequence[SignalSpec],
        sink: Sink | None,
        offset: int,
        counts_dtype: str,
    ) -> None:
        self.n, self.block, self.sink, self.offset = n, block, sink, offset
        self.specs = [s for s in specs if s.name != "t"]
        self.buffers = self._new_buffers(counts_dtype)
        self.counts_dtype = counts_dtype
        self.t = np.zeros(block)
        self.fill = 0
        self.written = 0
        self.pending: list[tuple[int, dict[str, NDArray], int]] = []
        self.failure: str | None = None  # why the sink stopped taking samples
        self.now = 0.0  # time of the newest tick [s]
        #: wall-clock time [s] between hand-overs to the sink (0: every block)
        self.hand_over = 0.0
        self.handed = time.monotonic()
        self.handed_at = 0  # samples written when the queue was last handed over
        self.started: dict[int, float] = {}  # time [s] of each queued block's first sample

    def _new_buffers(self, counts_dtype: str) -> dict[str, NDArray]:
        # sample-major, so that each tick writes contiguous rows
        return {
            s.name: np.zeros(
                (self.block, self.n, *s.shape),
                dtype=counts_dtype if s.name == "counts" else s.dtype,
            )
            for s in self.specs
        }

    def add(self, t: float, values: dict[str, NDArray]) -> bool:
        """Store one tick; True when the block is full and must be flushed."""
        i = self.fill
        self.t[i] = t
        self.now = t
        if self.sink is not None:  # nothing to keep when no one will read it
            for name, value in values.items():
                self.buffers[name][i] = value
        self.fill += 1
        return self.fill == self.block

    def flush(self, ends: Sequence[int], final: bool = False) -> None:
        """Hand the block to the sink (``final``: the last, maybe partial, block)."""
        if self.sink is not None and self.fill and getattr(self.sink, "takes_rigs", False):
            # a sink that takes every rig's samples at once: one piece per signal
            m = self.fill
            at = self.written
            self.pending.append((self.offset, {"t": self.t[:m].copy()}, at))
            for name, values in self.buffers.items():
                self.pending.append((self.offset, {name: values[:m].copy()}, at))
        elif self.sink is not None and self.fill:
            for rig in range(self.n):
                m = max(0, min(self.fill, ends[rig] - self.written))
                if m == 0:
                    continue
                # each piece knows where it goes: one cut short by a signal is written
                # again, whole, by the final flush
                at = self.written
                self.pending.append((self.offset + rig, {"t": self.t[:m].copy()}, at))
                for name, values in self.buffers.items():
                    self.pending.append((self.offset + rig, {name: values[:m, rig].copy()}, at))
        if self.fill:
            self.started[self.written] = float(self.t[0])
        self.written += self.fill
        self.fill = 0
        # an unpaced loop (the simulator) fills a block in a millisecond: its blocks go
        # to the sink together, at most every hand_over seconds of wall-clock time, as
        # a paced loop's one block does (a write per block per signal cost more than the
        # simulation: an hour's run wrote 14,400 blocks of 13 signals)
        now = time.monotonic()
        waiting = self.written - self.handed_at  # samples queued since the last hand-over
        if final or self.hand_over <= 0 or now - self.handed >= self.hand_over:
            waiting = JOIN_MAX
        if waiting >= JOIN_MAX:  # in time, or a joined piece's worth (a bounded queue)
            self.handed, self.handed_at = now, self.written
            self.drain()

    def drain(self) -> None:
        """Hand every queued piece to the sink (the pieces of a signal that follow one
        another as one)."""
        if not self.pending or self.sink is None:
            return
        if self.failure is not None:  # nothing more reaches a sink that failed
            self.pending.clear()
            return
        self.pending = _joined(self.pending)
        try:
            while self.pending:
                run, piece, at = self.pending[0]
                try:
                    self.sink.append(run, piece, at)
                except OSError:
                    n = len(next(iter(piece.values())))
                    if n <= self.block:
                        raise
                    # a joined piece the disk has no room for: block by block, to store
                    # what still fits
                    self.pending[:1] = [
                        (run, {k: v[a : a + self.block] for k, v in piece.items()}, at + a)
                        for a in range(0, n, self.block)
                    ]
                    continue
                self.pending.pop(0)  # only once it is written
            if not self.pending:
                self.sink.flush()
        except OSError as exc:
            # the record stops where the piece that could not be stored begins
            run, piece, at = self.pending[0]
            starts = piece.get("t")
            self.pending.clear()
            stop = self.started.get(at, self.now) if starts is None else float(starts[0])
            self.failure = _storage_failure(exc, self.sink, stop)
            raise RunAborted(self.failure) from None
        finally:
            if not self.pending:
                self.started.clear()


#: the most samples a joined piece holds: a full disk loses at most this many of a run
JOIN_MAX = 8192


def _joined(pieces: list[tuple[int, dict[str, NDArray], int]]) -> list:
    """``pieces`` (run, {name: samples}, start) with each signal's pieces that follow one
    another joined, up to :data:`JOIN_MAX` samples, and the signals of a run that start
    at the same sample in one block, in the order of their starts: the sink takes (or,
    on a full disk, refuses) every signal of a stretch of the run at once.

    Examples
    --------
    >>> p = [(0, {"t": np.arange(2.0)}, 0), (0, {"x": np.ones(2)}, 0),
    ...      (0, {"t": np.arange(2.0, 4.0)}, 2), (0, {"x": np.ones(2)}, 2)]
    >>> [(r, sorted(piece), at, len(piece["t"])) for r, piece, at in _joined(p)]
    [(0, ['t', 'x'], 0, 4)]
    """
    parts: dict[tuple[int, str, int], list[NDArray]] = {}  # (run, name, start): pieces
    ends: dict[tuple[int, str, int], int] = {}
    latest: dict[tuple[int, str], int] = {}  # each signal's latest start
    whole: list[tuple[int, dict[str, NDArray], int]] = []  # pieces of several signals
    for run, piece, at in pieces:
        if len(piece) != 1:
            whole.append((run, piece, at))
            continue
        ((name, values),) = piece.items()
        first = latest.get((run, name))
        key = (run, name, first) if first is not None else None
        if key is not None and ends[key] == at and at + len(values) - first <= JOIN_MAX:
            parts[key].append(values)
            ends[key] += len(values)
            continue
        if (run, name, at) in parts:  # the same piece handed over again: the newer wins
            parts[(run, name, at)] = [values]
            ends[(run, name, at)] = at + len(values)
            continue
        latest[(run, name)] = at
        parts[(run, name, at)] = [values]
        ends[(run, name, at)] = at + len(values)
    blocks: dict[tuple[int, int], dict[str, NDArray]] = {}
    for (run, name, at), values in parts.items():
        blocks.setdefault((at, run), {})[name] = _concatenated(values)
    out = [(run, block, at) for (at, run), block in blocks.items()] + whole
    return sorted(out, key=lambda piece: piece[2])  # stable: by start


def _concatenated(parts: list[NDArray]) -> NDArray:
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _close_background(background: BackgroundSink, rec: _Recorder) -> None:
    """Wait for the writer thread to write every sample queued; a failure of the file
    it met becomes the recorder's (the run ends aborted with its one line)."""
    try:
        background.close()
    except OSError as exc:
        if rec.failure is None:
            rec.failure = _storage_failure(exc, background, rec.now)


#: how the reason of a run stopped because its samples could not be stored begins
STORAGE_FAILURES = ("the disk is full while writing ", "cannot write ")


def _storage_failure(exc: OSError, sink: Any, t: float) -> str:
    """The one line for a sink that cannot take more samples."""
    from labcli.outputs import disk_full

    where = getattr(sink, "path", "the run file")
    text = str(exc)
    if disk_full(exc):
        return f"the disk is full while writing {where}: the run stopped at t = {t:.3f} s"
    return f"cannot write {where}: {exc.strerror or text}: the run stopped at t = {t:.3f} s"


def run_loop(
    backend: Backend,
    controller: Controller,
    reference: Callable[[float], Any],
    spec: RunSpec,
    rig: Rig,
    sink: Sink | None = None,
    offset: int = 0,
) -> RunOutcome:
    """Run ``controller`` on ``backend`` for ``spec.duration`` seconds.

    Parameters
    ----------
    backend
        ``n`` rigs (simulated or real), not yet opened.
    controller
        The runtime controller.
    reference
        ``reference(t)`` -> cart reference [m] (a scalar or one per rig).
    spec
        Rate, duration and what the supervisor watches.
    rig
        Conversions and limits.
    sink
        Where samples go; stored run of rig ``i`` is ``offset + i``.

    Returns
    -------
    RunOutcome
        ``complete`` when every rig ran to the end; ``aborted`` if the supervisor stopped
        any rig or the controller failed; ``interrupted`` on Ctrl-C or SIGTERM.
    """
    n = backend.n
    dt = 1.0 / spec.rate
    total = spec.samples
    specs = (*BASE_SIGNALS, *controller.signals)
    block = max(1, min(total, int(round(spec.flush_interval * spec.rate))))
    paced = backend.paced
    # a paced loop hands the file and the panel to a thread: only the tick runs between
    # a sample and its voltage, and nothing of theirs delays the next read
    background = BackgroundSink(sink) if paced and sink is not None else None
    rec = _Recorder(n, block, specs, background or sink, offset, backend.counts_dtype)
    if not paced:
        rec.hand_over = spec.hand_over
    velocity = DerivativeFilter(spec.velocity_tau, dt)
    supervisor = Supervisor(rig, spec.balancing, spec.rate)
    ends = [total] * n
    reasons: list[str | None] = [None] * n
    active = np.ones(n, dtype=bool)
    status, reason, error = COMPLETE, None, None
    vmax = rig.vmax
    failure: BaseException | None = None
    opened = False
    # A paced loop runs with the cyclic garbage collector off: each tick's arrays are freed
    # by reference counting, and a collection pausing the loop for milliseconds would
    # delay the motor's voltage. It is switched back on when the run ends.
    gc_was_on = gc.isenabled()
    if paced and jit.start():
        # a paced run's tick has a deadline: compiled, and loaded before the board opens
        # (whose watchdog then runs)
        from labcli.tick import kernels

        kernels()
    if paced:
        # a full collection of a large heap takes longer than the board's watchdog allows:
        # it is made before the board opens, and the collector stays off through the run
        gc.collect()
    try:
        try:
            backend.open(spec.rate)  # a device that fails to open raises here
        except (KeyboardInterrupt, BackendUnavailable):
            raise
        except Exception as exc:
            raise BackendUnavailable(
                f"the {backend.name} backend failed to start: {type(exc).__name__}: {exc}"
            ) from exc
        opened = True
        if paced:
            gc.disable()
        controller.reset(n, dt)
        law = _law(controller, n, dt)
        if not paced:
            # compiled if interpreting would take longer than loading numba (labcli.jit)
            jit.use_for(n * total * (jit.RIG_TICK if law is not None else jit.INTEGRATOR_TICK))
        compiled = _compiled_tick(law, n, velocity, rig, spec, vmax)
        held = np.zeros(n)  # the voltage on each motor: 0 V from the open
        clock = time.perf_counter
        blocks = compiled is not None and getattr(backend, "runs_blocks", False)
        # what the compiled tick records beside the base signals (updated in place)
        recorded = (
            {compiled.law.records: compiled.used} if compiled and compiled.law.records else {}
        )
        if blocks:  # the simulator at full speed: whole blocks of ticks, compiled
            _run_blocks(
                backend, compiled, supervisor, reference, rec, total, dt, ends, reasons, active
            )
        # the Python loop, tick by tick (nothing left to do after the compiled blocks)
        for k in range(total if blocks else 0, total):
            t = k * dt
            # the reference is known before the sample comes: not part of the tick's time
            ref = np.asarray(reference(t), dtype=float)
            if ref.shape != (n,):
                ref = np.full(n, ref)
            reading = backend.read()
            sampled = clock()
            x, theta, counts = reading.x, reading.theta, reading.counts
            # a sample too old to act on (after a pause) goes through the filters and
            # the controller with the voltage the motor keeps, and is not acted on
            stale = reading.stale
            if compiled is not None:
                # the tick's arithmetic, compiled (labcli.tick), shared with the simulator
                out, verdict = compiled(
                    x, theta, reading.theta_continuous, ref, active, held if stale else None
                )
                xdot, thetadot, u_cmd, u = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
                # a stop is always written (0 V), and so is a motor held at 0 V: 0 V is
                # safe on a sample of any age, and keeps the watchdog (a run that writes
                # only 0 V is never ended for lag)
                if not stale or verdict.any() or not held.any():
                    if backend.write_volts(u) is False:
                        stale = True  # held up since the read: the motor kept its voltage
                        u[:] = held
                    else:
                        held[:] = u
                compute = clock() - sampled
                if verdict.any():
                    for i in np.flatnonzero(verdict):
                        ends[i] = k + 1
                        reasons[i] = supervisor.reason(
                            int(verdict[i]), x[i], theta[i], u_cmd[i], xdot[i], u_cmd[i]
                        )
                extra = recorded
            else:
                xdot, thetadot = velocity.update_pair(x, reading.theta_continuous)
                meas = Measurement(t, x, xdot, theta, thetadot)
                u_cmd = np.asarray(controller.step(meas, ref), dtype=float)
                if u_cmd.shape != (n,):
                    u_cmd = np.full(n, u_cmd)
                volts = held if stale else np.clip(u_cmd, -vmax, vmax)
                stops = supervisor.check(x, theta, u_cmd, xdot, volts)
                if stops is not None:
                    for i, why in enumerate(stops):
                        if why is not None and active[i]:
                            active[i] = False
                            ends[i] = k + 1
                            reasons[i] = why
                # a non-finite command always stops its rig, so where() never passes a NaN
                u = np.where(active, held if stale else np.clip(u_cmd, -vmax, vmax), 0.0)
                if not stale or stops is not None or not held.any():
                    if backend.write_volts(u) is False:
                        stale = True  # held up since the read: the motor kept its voltage
                        u = held.copy()
                    else:
                        held[:] = u
                compute = clock() - sampled
                controller.applied(u)
                extra = controller.record()
            values = {
                "x": x,
                "theta": theta,
                "u": u,
                "u_cmd": u_cmd,
                "ref": ref,
                "counts": counts,
                "xdot_est": xdot,
                "thetadot_est": thetadot,
                "compute_time": compute,
                "sample_age": reading.age,
                "acted": 0.0 if stale else 1.0,
            }
            values.update(extra)
            if rec.add(t, values):
                rec.flush(ends)
            if not active.any():
                break
            backend.advance()
    except BaseException as exc:
        failure = exc
    # The teardown cannot be cut short: a second Ctrl-C or a SIGTERM during it is held
    # and acted on once the motor has 0 V, the device is released and every sample is
    # with the sink.
    late: KeyboardInterrupt | None = None
    try:
        with uninterruptible():
            backend.safe_stop()
            try:
                backend.close()
            finally:
                if failure is not None:
                    ends = [min(e, rec.written + rec.fill) for e in ends]
                try:
                    rec.flush(ends, final=True)
                except RunAborted as exc:  # the last hand-over found the disk full
                    if failure is None:
                        failure = exc
                finally:
                    if background is not None:
                        _close_background(background, rec)
                if gc_was_on:
                    gc.enable()
        late = None  # a signal held during the teardown is raised as it ends: here
    except KeyboardInterrupt as exc:
        late = exc
    if isinstance(failure, BackendUnavailable) and (not opened or not rec.written):
        raise failure  # nothing ran (a board that refused to start): no run file
    if isinstance(failure, KeyboardInterrupt):
        status = INTERRUPTED
        reason = (
            failure.reason
            if isinstance(failure, Interrupted)
            else "interrupted by the user (Ctrl-C)"
        )
        if not opened:
            reason += ", before the run started"
    elif isinstance(failure, RunAborted):
        status, reason = ABORTED, failure.reason
    elif isinstance(failure, Exception):
        status = ABORTED
        reason = f"error during the run: {type(failure).__name__}: {failure}"
        error = "".join(traceback.format_exception(failure))
    elif failure is not None:
        raise failure  # SystemExit and the like: not a run's outcome
    if rec.failure is not None and status == COMPLETE:
        status, reason = ABORTED, rec.failure
    rigs = []
    for i in range(n):
        if status != COMPLETE:
            rigs.append(RigOutcome(status, reasons[i] or reason, ends[i]))
        elif reasons[i] is not None:
            rigs.append(RigOutcome(ABORTED, reasons[i], ends[i]))
        else:
            rigs.append(RigOutcome(COMPLETE, None, ends[i]))
    if status == COMPLETE and any(r.status == ABORTED for r in rigs):
        status = ABORTED
        first = next(r for r in rigs if r.status == ABORTED)
        reason = (
            first.reason
            if n == 1
            else f"{sum(r.status == ABORTED for r in rigs)} of "
            f"{n} runs stopped by the supervisor (first: {first.reason})"
        )
    stop_time = rec.now if rec.written else None
    return RunOutcome(status, reason, rigs, error, stop_time, late)


def _references(reference: Callable[[float], Any], times: NDArray, n: int) -> NDArray:
    """``reference`` at ``times``, ``(m, n)``: in one call for a signal of
    :mod:`labcli.signals` (vectorised), one call per time otherwise."""
    from labcli.signals import _Described

    if isinstance(getattr(reference, "__self__", None), _Described):
        return np.ascontiguousarray(
            np.broadcast_to(np.asarray(reference(times), dtype=float)[:, None], (len(times), n))
        )
    out = np.empty((len(times), n))
    for j, t in enumerate(times):
        out[j] = np.asarray(reference(float(t)), dtype=float)
    return out


def _run_blocks(
    backend: Any,
    compiled: Any,
    supervisor: Supervisor,
    reference: Callable[[float], Any],
    rec: _Recorder,
    total: int,
    dt: float,
    ends: list[int],
    reasons: list[str | None],
    active: NDArray,
) -> None:
    """The run of a simulator that takes whole blocks of ticks (``run_block``): each
    recorder block is one compiled call, the same tick as the Python loop's."""
    law, n = compiled.law, compiled.n
    names = ("x", "theta", "u", "u_cmd", "ref", "counts", "xdot_est", "thetadot_est")
    k = 0
    while k < total:
        m = min(rec.block - rec.fill, total - k)
        times = (k + np.arange(m)) * dt
        ref = _references(reference, times, n)
        f = rec.fill
        block = {name: rec.buffers[name][f : f + m] for name in names}
        block["used"] = (
            rec.buffers[law.records][f : f + m]
            if law.records
            else np.zeros((m, n, compiled.used.shape[1]))
        )
        block["verdicts"] = np.zeros((m, n), dtype=np.int64)
        block["active"] = active
        start = time.perf_counter()
        done = backend.run_block(m, ref, compiled, block)
        rec.buffers["compute_time"][f : f + done] = (time.perf_counter() - start) / done
        rec.buffers["acted"][f : f + done] = 1.0  # the simulator acts on every sample
        rec.t[f : f + done] = times[:done]
        rec.now = float(times[done - 1])
        rec.fill += done
        for j, i in zip(*np.nonzero(block["verdicts"][:done]), strict=True):
            ends[i] = k + j + 1
            reasons[i] = supervisor.reason(
                int(block["verdicts"][j, i]),
                block["x"][j, i],
                block["theta"][j, i],
                block["u_cmd"][j, i],
                block["xdot_est"][j, i],
                block["u_cmd"][j, i],
            )
        k += done
        if rec.fill == rec.block:
            rec.flush(ends)
        if not active.any():
            return


def _law(controller: Controller, n: int, dt: float) -> Any:
    """The controller as a :class:`labcli.tick.LinearLaw` of ``n`` rigs (after its reset),
    or None for a controller that runs in Python."""
    law_of = getattr(controller, "linear_law", None)
    if law_of is None:
        return None
    # a subclass that changes what a tick does (its own step or applied) is not the law
    owner = next(c for c in type(controller).__mro__ if "linear_law" in vars(c))
    for name in ("step", "applied"):
        if getattr(type(controller), name, None) is not getattr(owner, name, None):
            return None
    return law_of(n, dt)


def _compiled_tick(
    law: Any, n: int, velocity: DerivativeFilter, rig: Rig, spec: RunSpec, vmax: float
) -> Any:
    """The tick of ``law`` (:class:`labcli.tick.CompiledTick`, compiled or interpreted as
    :func:`labcli.jit.compiled` says), or None for a controller that runs in Python."""
    if law is None:
        return None
    from labcli.tick import CompiledTick, kernels, limits

    consts = limits(
        velocity._a,
        velocity._b,
        vmax,
        rig.track_limit,
        rig.pendulum_fallen_angle,
        spec.balancing,
        rig.braking_time,
        rig.stall_volts,
        stall_ticks(rig, spec.rate),
        STALL_BAND,
        rig.coast_limit,
        rig.braking_friction,
    )
    return CompiledTick(law, n, consts, kernels(jit.compiled()))


def tick_statistics(compute_time: NDArray, rate: float) -> dict[str, float | int | None]:
    """p50, p99 and max of the per-tick compute time [s], and the ticks over one period
    of ``rate`` [Hz]."""
    if len(compute_time) == 0:
        return {"compute_p50": None, "compute_p99": None, "compute_max": None, "over_period": 0}
    return {
        "compute_p50": float(np.percentile(compute_time, 50)),
        "compute_p99": float(np.percentile(compute_time, 99)),
        "compute_max": float(np.max(compute_time)),
        "over_period": int(np.sum(compute_time > 1.0 / rate)),
    }


#: a run that acted on fewer of its ticks than this is not a clean run at its rate
ACTED_SHARE_OK = 0.95


def acting(
    acted: Sequence[NDArray], rate: float, worst: float | None, allowed: float | None
) -> dict[str, Any]:
    """How much of a paced run's ticks acted on a fresh sample (the ``acted`` signal of
    each run), its stretches not acted on, and whether its timing is clean:
    ``timing_ok`` is False when it acted on fewer than :data:`ACTED_SHARE_OK` of its
    ticks or a sample it acted on was older than ``allowed`` [s] once its write returned
    (``worst`` [s]); ``timing_note`` then says so in one line."""
    flags = np.concatenate([np.asarray(a, float) for a in acted]) if acted else np.zeros(0)
    if flags.size == 0:
        return {}
    share = float(np.mean(flags > 0))
    stretches, longest = 0, 0
    for a in acted:
        idle = np.asarray(a, float) == 0
        if idle.any():
            edges = np.diff(np.concatenate([[0], idle.astype(np.int8), [0]]))
            starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
            stretches += len(starts)
            longest = max(longest, int(np.max(ends - starts)))
    late = worst is not None and allowed is not None and worst > allowed
    ok = share >= ACTED_SHARE_OK and not late
    out: dict[str, Any] = {
        "acted_share": share,
        "stale_stretches": stretches,
        "longest_stale": longest / rate,
        "timing_ok": bool(ok),
    }
    if not ok:
        why = []
        if share < ACTED_SHARE_OK:
            why.append(
                f"it acted on {share:.0%} of its ticks (under {ACTED_SHARE_OK:.0%}; the "
                f"longest stretch not acted on {longest / rate * 1000:.0f} ms)"
            )
        if late:
            why.append(
                f"a sample {worst * 1000:.1f} ms old was acted on (beyond --max-lag "
                f"{allowed * 1000:g} ms, measured after its write)"
            )
        out["timing_note"] = (
            "timing not clean: " + "; ".join(why) + ": the PC did not keep the lab's rate, "
            "so its metrics are not the design's"
        )
    return out
