"""The virtual IP02: the model of :mod:`labcli.model` integrated between control ticks.

Each tick the written voltage is held (zero-order hold, like the board's DAC) while the
nonlinear equations are integrated with classical fourth-order Runge-Kutta in substeps of
at most 1 ms (:mod:`labcli.backends.sim_kernel`, compiled). The realism of ``params.sim``
is applied around that integration:

- friction on the cart: viscous, Coulomb and static (a cart at rest stays put until the
  force on it exceeds the breakaway force; a moving cart that reverses stops first),
- pivot damping of the pendulum,
- the DAC's output range, the amplifier's true gain and output limit, an actuation
  delay of whole ticks,
- encoder noise and quantisation to whole counts, exactly as the board reports them,
- hard end stops at the ends of the track (an inelastic stop).

The simulator steps ``n`` rigs at once; rig ``i`` draws its noise from its own generator
seeded ``seeds[i]``, so a batch and the same runs made one by one agree sample for sample.
Parameters may be per-rig arrays (Monte Carlo): every physics function broadcasts.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from labcli.backends.base import POSES, BackendRequest, CountingBackend, Push
from labcli.backends.sim_kernel import actuator, advance, kernel, pack
from labcli.params import Params


@dataclass(frozen=True)
class Start:
    """Where the virtual rig starts.

    Attributes
    ----------
    x
        Cart position on the track [m] (the encoder zero is taken there).
    pendulum
        ``absent`` (cart labs), ``hanging`` or ``upright``: the pose where the pendulum
        encoder is zeroed.
    theta
        Angle away from that pose at the start [rad] (a perturbation).
    thetadot
        Initial angular velocity [rad/s].
    """

    x: float = 0.0
    pendulum: str = "absent"
    theta: float = 0.0
    thetadot: float = 0.0

    def __post_init__(self) -> None:
        if self.pendulum not in POSES:
            raise ValueError(f"pendulum must be one of {POSES}")

    @property
    def zero_angle(self) -> float:
        """The true angle at which the pendulum encoder reads 0 [rad]."""
        return math.pi if self.pendulum == "hanging" else 0.0


_NOISE_BLOCK = 1024


class SimBackend(CountingBackend):
    """``n`` virtual IP02 rigs stepped together (see the module docstring).

    Parameters
    ----------
    params
        Plant, rig and realism parameters (scalars, or arrays of shape ``(n,)``).
    n
        Number of rigs.
    start
        Initial state (shared by every rig).
    seeds
        One noise seed per rig (default ``0, 1, ..., n-1``).
    realtime
        Pace ticks to the wall clock instead of running as fast as possible.
    pushes
        Taps on the pendulum during the run.
    hand
        Optional ``hand(t)``: a person moves the cart (``hand_channel="cart"``, position
        [m]) or turns the pendulum from its zero pose (``"pendulum"``, angle [rad]) along
        that path, the motor unpowered (encoder calibration).
    """

    name = "sim"
    batch = True
    rig_difference = "the simulator with other [plant] or [sim] values"

    @classmethod
    def rig_identity(cls, params: dict[str, Any]) -> tuple[str, ...] | None:
        """The simulated rig is its physics: the run's ``[plant]`` and ``[sim]`` tables."""
        import json

        physics = {k: params.get(k) for k in ("plant", "sim")}
        return (cls.name, json.dumps(physics, sort_keys=True, default=str))

    attended = False

    @classmethod
    def from_request(cls, request: BackendRequest) -> SimBackend:
        """The rigs a lab asks for (see :class:`~labcli.backends.base.BackendRequest`)."""
        n = request.n
        return cls(
            request.params,
            n=n,
            start=Start(pendulum=request.pose, theta=request.theta, thetadot=request.thetadot),
            seeds=request.seeds if request.seeds is not None else list(range(n)),
            realtime=request.realtime,
            pushes=request.pushes,
            hand=request.hand,
            hand_channel=request.hand_channel,
        )

    def __init__(
        self,
        params: Params,
        n: int = 1,
        start: Start = Start(),
        seeds: Sequence[int] | None = None,
        realtime: bool = False,
        pushes: Sequence[Push] = (),
        hand: Callable[[float], np.ndarray] | None = None,
        hand_channel: str = "cart",
    ) -> None:
        self.params = params
        self.n = n
        self.start = start
        self.seeds = list(seeds) if seeds is not None else list(range(n))
        if len(self.seeds) != n:
            raise ValueError("one seed per rig")
        self.realtime = realtime
        self.paced = realtime
        self.zero_pose = start.pendulum
        self.rig = params.rig
        self.pushes = sorted(pushes, key=lambda p: p.time)
        self.hand = hand
        self.hand_channel = hand_channel
        sim = params.sim
        self.pendulum = start.pendulum != "absent"
        self.counts_dtype = "i8" if sim.encoder_quantisation else "f8"
        # The encoder's true resolution is the physical one; the rig's sign is the wiring.
        plant, rig = params.plant, params.rig
        self._kx = np.sign(rig.cart_counts_per_m) * plant.nominal_counts_per_m
        self._kt = np.sign(rig.pendulum_counts_per_rad) * plant.nominal_counts_per_rad
        self._P = pack(plant, sim, n)
        self._noisy = bool(
            np.any(np.asarray(sim.cart_noise_counts) > 0)
            or np.any(np.asarray(sim.pendulum_noise_counts) > 0)
        )
        self._quantise = bool(sim.encoder_quantisation)
        self._actuator = actuator(rig, sim, n)
        self.opened = False

    # -- Backend interface -------------------------------------------------------------

    def open(self, rate: float) -> None:
        """Place the rigs at their start, zero the encoders, apply 0 V."""
        if rate <= 0:
            raise ValueError("rate must be positive")
        kernel()  # load the integrator (compiled or not) now, not inside the first tick
        self.dt = 1.0 / rate
        self.substeps = max(1, math.ceil(self.dt / 1e-3 - 1e-9))
        self.k = 0
        s = np.zeros((self.n, 4))
        s[:, 0] = self.start.x
        if self.pendulum:
            s[:, 2] = self.start.zero_angle + self.start.theta
            s[:, 3] = self.start.thetadot
        self.state = s
        self._x_zero = self.start.x
        delay = int(round(float(self.params.sim.actuation_delay) / self.dt))
        self._queue = np.zeros((delay + 1, self.n))
        self._qpos = 0
        self._volts = np.zeros(self.n)
        self._rngs = [np.random.default_rng(seed) for seed in self.seeds]
        self._noise = np.zeros((self.n, _NOISE_BLOCK, 2))
        self._noise_at = _NOISE_BLOCK
        self._next_push = 0
        self._wall0 = time.perf_counter()
        self.opened = True

    def read_counts(self) -> np.ndarray:
        """Encoder counts of the current state, with noise and quantisation."""
        sim = self.params.sim
        counts = np.empty((self.n, 2))
        counts[:, 0] = (self.state[:, 0] - self._x_zero) * self._kx
        counts[:, 1] = (self.state[:, 2] - self.start.zero_angle) * self._kt if self.pendulum else 0
        if self._noisy:
            noise = self._next_noise()
            counts[:, 0] += noise[:, 0] * sim.cart_noise_counts
            if self.pendulum:
                counts[:, 1] += noise[:, 1] * sim.pendulum_noise_counts
        if self._quantise:
            return np.rint(counts, out=counts).astype(np.int64)
        return counts

    def write_volts(self, volts: np.ndarray) -> None:
        """Hold ``volts`` [V] at the motor from this tick on (after the delay)."""
        to_dac, dac_range, to_motor, amp_limit = self._actuator.T
        dac = np.asarray(volts, float) * to_dac
        dac = np.minimum(np.maximum(dac, -dac_range), dac_range)
        motor = dac * to_motor
        self._queue[self._qpos] = np.minimum(np.maximum(motor, -amp_limit), amp_limit)
        self._qpos = (self._qpos + 1) % len(self._queue)
        self._volts = self._queue[self._qpos]

    def advance(self) -> None:
        """Integrate one sample period with the voltage held."""
        t = self.k * self.dt
        while self._next_push < len(self.pushes) and self.pushes[self._next_push].time <= t:
            self.state[:, 3] += self.pushes[self._next_push].delta
            self._next_push += 1
        if self.hand is not None:
            self.k += 1
            target = np.broadcast_to(self.hand(self.k * self.dt), (self.n,))
            pos, vel = (0, 1) if self.hand_channel == "cart" else (2, 3)
            if pos == 2:
                target = target + self.start.zero_angle
            self.state[:, vel] = (target - self.state[:, pos]) / self.dt
            self.state[:, pos] = target
        else:
            advance(
                self.state,
                self._volts,
                self.dt / self.substeps,
                self.substeps,
                self._P,
                self.pendulum,
                bool(self.params.sim.end_stops),
                float(self.params.plant.half_track),
            )
            self.k += 1
        if self.realtime:
            delay = self._wall0 + self.k * self.dt - time.perf_counter()
            if delay > 0:
                time.sleep(delay)

    def safe_stop(self) -> None:
        """Remove the voltage at once (no delay: the amplifier is cut)."""
        if self.opened:
            self._queue[:] = 0.0
            self._volts = np.zeros(self.n)

    def close(self) -> None:
        """Apply 0 V; the virtual rig has nothing else to release."""
        self.safe_stop()

    # -- physics ---------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulated time of the current tick [s]."""
        return self.k * self.dt

    # -- the compiled block loop (labcli.backends.sim_fast) -----------------------------

    @property
    def runs_blocks(self) -> bool:
        """True if the run loop may hand this simulator whole blocks of ticks with a
        compiled tick: at full speed, with no taps and no hand on the rig."""
        return not self.realtime and not self.pushes and self.hand is None

    def run_block(self, m: int, ref: np.ndarray, tick: object, block: dict) -> int:
        """Run up to ``m`` ticks with the compiled tick ``tick``
        (:class:`labcli.tick.CompiledTick`) on references ``ref`` ``(m, n)``, recording
        into ``block`` (views of the recorder's buffers, ``(m, n, ...)``) and the
        supervisor's verdicts into ``block["verdicts"]``; returns the ticks run."""
        from labcli.backends.sim_fast import block_loop

        loop = block_loop()
        sim, plant, rig = self.params.sim, self.params.plant, self.rig
        n = self.n
        noise = self._noise_rows(m) if self._noisy else np.zeros((n, 1, 2))
        geometry = np.array(
            [
                self._x_zero,
                self.start.zero_angle,
                self._kx,
                self._kt,
                rig.cart_counts_per_m,
                rig.pendulum_counts_per_rad,
                1.0 if self.zero_pose == "hanging" else 0.0,
            ]
        )
        path = self._actuator
        qpos = np.array([self._qpos], dtype=np.int64)
        volts = np.array(self._volts, dtype=float)
        counts = np.empty((m, n, 2))
        law, state = tick.law, tick.state
        ran = loop(
            m,
            self.state,
            self._P,
            self.dt / self.substeps,
            self.substeps,
            self.pendulum,
            bool(sim.end_stops),
            float(plant.half_track),
            geometry,
            noise,
            self._noisy,
            self._quantise,
            np.ascontiguousarray(np.broadcast_to(np.asarray(sim.cart_noise_counts, float), (n,))),
            np.ascontiguousarray(
                np.broadcast_to(np.asarray(sim.pendulum_noise_counts, float), (n,))
            ),
            path,
            self._queue,
            qpos,
            volts,
            ref,
            block["active"],
            *state.arrays(),
            *law.arrays(),
            tick.consts,
            block["x"],
            block["theta"],
            block["u"],
            block["u_cmd"],
            block["ref"],
            counts,
            block["xdot_est"],
            block["thetadot_est"],
            block["used"],
            block["verdicts"],
        )
        done = abs(ran)
        block["counts"][:done] = counts[:done]
        self._qpos = int(qpos[0])
        self._volts = volts
        # the kernel integrates after every tick but the last of a run that stopped
        self.k += done if ran > 0 else done - 1
        return done

    def _noise_rows(self, m: int) -> np.ndarray:
        """The next ``m`` rows of encoder noise ``(n, m, 2)``, as :meth:`_next_noise`
        hands them out one tick at a time."""
        rows = np.empty((self.n, m, 2))
        at = 0
        while at < m:
            if self._noise_at == _NOISE_BLOCK:
                for i, rng in enumerate(self._rngs):
                    self._noise[i] = rng.standard_normal((_NOISE_BLOCK, 2))
                self._noise_at = 0
            take = min(m - at, _NOISE_BLOCK - self._noise_at)
            rows[:, at : at + take] = self._noise[:, self._noise_at : self._noise_at + take]
            self._noise_at += take
            at += take
        return rows

    def _next_noise(self) -> np.ndarray:
        if self._noise_at == _NOISE_BLOCK:
            for i, rng in enumerate(self._rngs):
                self._noise[i] = rng.standard_normal((_NOISE_BLOCK, 2))
            self._noise_at = 0
        out = self._noise[:, self._noise_at]
        self._noise_at += 1
        return out
