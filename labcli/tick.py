"""The arithmetic of one control tick, compiled once for every backend.

A tick takes the positions read from the encoders (SI) and the reference, and does what
:func:`labcli.runner.run_loop` does between reading and writing: the filtered-derivative
velocities, the controller, the safety supervisor, the clip to the voltage limit, and the
controller's update with the voltage applied. Written once, compiled by numba, it is
called per tick by the Python loop (the rig, a simulator paced in real time) and from
the simulator's compiled loop (:mod:`labcli.backends.sim_fast`), which runs a whole block
of ticks without returning to Python.

Every linear controller of the labs is one :class:`LinearLaw`: with the measurement
``w = (x, xdot, theta, thetadot, ref)`` and the controller's state ``z``,

    u_cmd = D w + Cz z
    z <- Az z + Bz w + Hz u_cmd + Gz u        (u: the voltage applied, after the clip)

and ``z = S w`` at the first tick (an observer started at the first measurement). A
controller that is not linear (the swing-up's mode supervisor) has no law and runs in
Python (:meth:`labcli.controllers.Controller.step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labcli import jit

#: the supervisor's verdicts, per rig: ``WOULD_PASS_TRACK`` a cart too fast to stop at 0 V
#: before the track limit, ``STALLED`` a motor driven hard with the cart not moving
OK, NON_FINITE, PAST_TRACK, FALLEN, WOULD_PASS_TRACK, STALLED = 0, 1, 2, 3, 4, 5


@dataclass(frozen=True)
class LinearLaw:
    """A linear controller of ``n`` rigs (see the module docstring); arrays per rig.

    Attributes
    ----------
    D, Cz, Az, Bz, Hz, Gz, S
        ``(n, 5)``, ``(n, nz)``, ``(n, nz, nz)``, ``(n, nz, 5)``, ``(n, nz)``,
        ``(n, nz)``, ``(n, nz, 5)``.
    records
        The name of the signal the state used each tick is recorded as (``x_hat``),
        or None.
    """

    D: NDArray
    Cz: NDArray
    Az: NDArray
    Bz: NDArray
    Hz: NDArray
    Gz: NDArray
    S: NDArray
    records: str | None = None

    @property
    def nz(self) -> int:
        """The size of the controller's state."""
        return int(self.Cz.shape[1])

    def arrays(self) -> tuple[NDArray, ...]:
        """D, Cz, Az, Bz, Hz, Gz, S: the law as the compiled tick takes it."""
        return (self.D, self.Cz, self.Az, self.Bz, self.Hz, self.Gz, self.S)


def linear_law(
    n: int,
    D: NDArray,
    nz: int = 0,
    Cz: NDArray | None = None,
    Az: NDArray | None = None,
    Bz: NDArray | None = None,
    Hz: NDArray | None = None,
    Gz: NDArray | None = None,
    S: NDArray | None = None,
    records: str | None = None,
) -> LinearLaw:
    """A :class:`LinearLaw` for ``n`` rigs: each matrix given for one rig or per rig
    (a leading axis of ``n``), the missing ones zero. ``nz = 0`` has a dummy state of
    one zero (numba wants no empty arrays)."""
    size = max(nz, 1)

    def per_rig(value: NDArray | None, shape: tuple[int, ...]) -> NDArray:
        if value is None:
            return np.zeros((n, *shape))
        # a writable copy: numba types a read-only array (a broadcast view) apart, and a
        # new type would be compiled at the run's first tick
        return np.array(np.broadcast_to(np.asarray(value, dtype=float), (n, *shape)), order="C")

    return LinearLaw(
        per_rig(D, (5,)),
        per_rig(Cz, (size,)),
        per_rig(Az, (size, size)),
        per_rig(Bz, (size, 5)),
        per_rig(Hz, (size,)),
        per_rig(Gz, (size,)),
        per_rig(S, (size, 5)),
        records,
    )


def per_rig_gain(value: NDArray, n: int) -> NDArray:
    """A gain given as a scalar or one per rig, as ``(n,)``."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (n,)))


@dataclass
class TickState:
    """What a tick remembers between ticks, for ``n`` rigs: the derivative filter's
    last positions and velocities, and the controller's state."""

    prev: NDArray
    vel: NDArray
    z: NDArray
    first: NDArray  # (1,) bool: the next tick is the first
    stall: NDArray  # (n, 2): where each cart was when its motor began to push hard [m],
    # and the ticks since, without it moving

    def arrays(self) -> tuple[NDArray, ...]:
        """prev, vel, z, first, stall: the state as the compiled tick takes it."""
        return (self.prev, self.vel, self.z, self.first, self.stall)

    @classmethod
    def new(cls, n: int, nz: int) -> TickState:
        """The state before the first tick."""
        return cls(
            np.zeros((n, 2)),
            np.zeros((n, 2)),
            np.zeros((n, max(nz, 1))),
            np.ones(1, bool),
            np.zeros((n, 2)),
        )


def limits(
    filter_a: float,
    filter_b: float,
    vmax: float,
    track_limit: float,
    fallen_angle: float,
    balancing: bool,
    braking_time: float = 0.0,
    stall_volts: float = math.inf,
    stall_ticks: int = 0,
    stall_band: float = 0.0,
    coast_limit: float = math.inf,
    braking_friction: float = 0.0,
) -> NDArray:
    """The constants of a tick as one array.

    Parameters
    ----------
    filter_a, filter_b
        The derivative filter's coefficients.
    vmax
        The voltage limit [V].
    track_limit
        The software track limit [m]: the cart may not pass it.
    fallen_angle
        The fallen angle [rad], checked when ``balancing``.
    braking_time
        The cart's braking time constant at 0 V [s] (0: the position alone is judged).
    coast_limit
        Where the cart would come to rest at 0 V may not pass this [m]: ``x`` and
        :func:`labcli.params.coast_distance` at ``xdot``.
    braking_friction
        The Coulomb friction's deceleration of the coasting cart [m/s^2].
    stall_volts, stall_ticks, stall_band
        A rig stalls when its motor is driven with at least ``stall_volts`` [V] for
        ``stall_ticks`` ticks while its cart stays within ``stall_band`` [m] (0 ticks:
        never).
    """
    return np.array(
        [
            filter_a,
            filter_b,
            vmax,
            track_limit,
            fallen_angle,
            1.0 if balancing else 0.0,
            braking_time,
            stall_volts,
            float(stall_ticks),
            stall_band,
            coast_limit,
            braking_friction,
        ]
    )


def _tick(
    x: NDArray,
    theta: NDArray,
    theta_continuous: NDArray,
    ref: NDArray,
    active: NDArray,
    held: NDArray,
    prev: NDArray,
    vel: NDArray,
    z: NDArray,
    first: NDArray,
    stall: NDArray,
    D: NDArray,
    Cz: NDArray,
    Az: NDArray,
    Bz: NDArray,
    Hz: NDArray,
    Gz: NDArray,
    S: NDArray,
    consts: NDArray,
    out: NDArray,
    used: NDArray,
    verdict: NDArray,
) -> None:
    """One tick of ``n`` rigs, in place (see the module docstring).

    ``out`` ``(n, 4)`` gets xdot, thetadot, u_cmd and u; ``used`` ``(n, nz)`` the state
    the law used; ``verdict`` ``(n,)`` why the supervisor stops a rig that was running
    (:data:`OK` for the others); ``active`` turns False for a rig it stops. ``held``
    ``(n,)`` is NaN for a rig whose voltage this tick sets, else the voltage its motor
    keeps (a sample the loop does not act on): the controller's state then advances with
    the voltage really applied, which is what ``u`` records (0 V for a rig stopped).
    """
    a, b, vmax = consts[0], consts[1], consts[2]
    track, fallen, balancing = consts[3], consts[4], consts[5] > 0.5
    braking, stall_volts, stall_ticks, stall_band = consts[6], consts[7], consts[8], consts[9]
    coast, friction = consts[10], consts[11]
    n = x.shape[0]
    nz = z.shape[1]
    w = np.empty(5)
    znew = np.empty(nz)
    start = first[0]
    for i in range(n):
        if start:
            xd = 0.0
            td = 0.0
        else:
            xd = b * (x[i] - prev[i, 0]) - a * vel[i, 0]
            td = b * (theta_continuous[i] - prev[i, 1]) - a * vel[i, 1]
        prev[i, 0] = x[i]
        prev[i, 1] = theta_continuous[i]
        vel[i, 0] = xd
        vel[i, 1] = td
        w[0] = x[i]
        w[1] = xd
        w[2] = theta[i]
        w[3] = td
        w[4] = ref[i]
        # a zero coefficient is no term (0 * NaN would be NaN): a controller that does
        # not look at theta is not upset by a theta it does not use, as in Python
        if start:
            for r in range(nz):
                acc = 0.0
                for c in range(5):
                    if S[i, r, c] != 0.0:
                        acc += S[i, r, c] * w[c]
                z[i, r] = acc
        u_cmd = 0.0
        for c in range(5):
            if D[i, c] != 0.0:
                u_cmd += D[i, c] * w[c]
        for r in range(nz):
            if Cz[i, r] != 0.0:
                u_cmd += Cz[i, r] * z[i, r]
            used[i, r] = z[i, r]
        code = OK
        # the voltage the motor gets this tick (unless a verdict stops it)
        v = min(max(u_cmd, -vmax), vmax) if math.isnan(held[i]) else held[i]
        if stall_ticks > 0.0 and abs(v) >= stall_volts and abs(x[i] - stall[i, 0]) < stall_band:
            stall[i, 1] += 1.0
        else:
            stall[i, 0] = x[i]
            stall[i, 1] = 0.0
        if not (math.isfinite(x[i]) and math.isfinite(theta[i]) and math.isfinite(u_cmd)):
            code = NON_FINITE
        elif abs(x[i]) > track:
            code = PAST_TRACK
        elif abs(x[i] + math.copysign(coast_length(abs(xd), braking, friction), xd)) > coast:
            code = WOULD_PASS_TRACK
        elif balancing and abs(theta[i]) > fallen:
            code = FALLEN
        elif stall_ticks > 0.0 and stall[i, 1] >= stall_ticks:
            code = STALLED
        # a verdict is news only for a rig still running
        verdict[i] = code if active[i] else OK
        if code != OK:
            active[i] = False
        u = v if active[i] else 0.0
        for r in range(nz):
            acc = 0.0
            if Hz[i, r] != 0.0:
                acc += Hz[i, r] * u_cmd
            if Gz[i, r] != 0.0:
                acc += Gz[i, r] * u
            for c in range(nz):
                if Az[i, r, c] != 0.0:
                    acc += Az[i, r, c] * z[i, c]
            for c in range(5):
                if Bz[i, r, c] != 0.0:
                    acc += Bz[i, r, c] * w[c]
            znew[r] = acc
        for r in range(nz):
            z[i, r] = znew[r]
        out[i, 0] = xd
        out[i, 1] = td
        out[i, 2] = u_cmd
        out[i, 3] = u
    first[0] = False


def coast_length(speed: float, braking: float, friction: float) -> float:
    """:func:`labcli.params.coast_distance` of a speed >= 0 [m/s], in floats: for the
    compiled tick and the supervisor's one-rig check (braking time [s], friction
    [m/s^2]; returns [m])."""
    if friction <= 0.0:
        return braking * speed
    scale = friction * braking
    return braking * speed - scale * braking * math.log1p(speed / scale)


def _counts_to_si(
    counts: NDArray, cart_per_m: float, pendulum_per_rad: float, hanging: bool, si: NDArray
) -> None:
    """:func:`labcli.backends.base.counts_to_si`, compiled: ``si`` ``(n, 3)`` gets x,
    theta (wrapped to (-pi, pi] when zeroed hanging) and theta before wrapping."""
    two_pi = 2.0 * math.pi
    for i in range(counts.shape[0]):
        si[i, 0] = counts[i, 0] / cart_per_m
        cont = counts[i, 1] / pendulum_per_rad
        if hanging:
            cont = cont + math.pi
            wrapped = ((cont + math.pi) % two_pi) - math.pi
            si[i, 1] = math.pi if wrapped == -math.pi else wrapped
        else:
            si[i, 1] = cont
        si[i, 2] = cont


_kernels: dict[bool, dict[str, object]] = {}


def kernels(compiled: bool = True) -> dict[str, object]:
    """The tick and counts conversion, compiled (numba, cached on disk, loaded once and
    warmed) or interpreted (the same functions run by Python); see :mod:`labcli.jit`."""
    compiled = jit.tier(compiled)
    if compiled not in _kernels:
        if compiled:
            k = {
                "tick": jit.njit(_tick, coast_length=jit.njit(coast_length)),
                "counts_to_si": jit.njit(_counts_to_si),
            }
            _warm(k)
        else:
            k = {"tick": _tick, "counts_to_si": _counts_to_si}
        _kernels[compiled] = k
    return _kernels[compiled]


def _warm(k: dict[str, object]) -> None:
    """Compile (or load from numba's cache) on dummy arrays now: numba compiles on the
    first call, which must not be a run's first tick (the board's watchdog runs)."""
    law = linear_law(1, np.zeros(5))
    CompiledTick(law, 1, limits(0.0, 1.0, 6.0, 1.0, 1.0, False), k)(
        np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), np.ones(1, bool), np.zeros(1)
    )
    k["counts_to_si"](np.zeros((1, 2)), 1.0, 1.0, True, np.zeros((1, 3)))


class CompiledTick:
    """The tick of a run: the law, its state, the constants and the output arrays, called
    once per tick from Python (:func:`labcli.runner.run_loop`): compiled, or the
    kernels ``compiled`` gives (:func:`kernels`)."""

    def __init__(
        self, law: LinearLaw, n: int, consts: NDArray, compiled: dict | None = None
    ) -> None:
        self.law = law
        self.n = n
        self.consts = consts
        self.state = TickState.new(n, law.nz)
        self.out = np.zeros((n, 4))
        self.used = np.zeros((n, max(law.nz, 1)))
        self.verdict = np.zeros(n, dtype=np.int64)
        self.acting = np.full(n, np.nan)  # ``held`` of a tick the loop acts on
        self._tick = (compiled or kernels())["tick"]

    def __call__(
        self,
        x: NDArray,
        theta: NDArray,
        cont: NDArray,
        ref: NDArray,
        active: NDArray,
        held: NDArray | None = None,
    ):
        """One tick; returns ``out`` (xdot, thetadot, u_cmd, u per rig) and the verdicts.
        The arrays are float ``(n,)`` (as the backends read them); ``held`` the voltage
        each motor keeps on a tick the loop does not act on (None: it acts)."""
        self._tick(
            x,
            theta,
            cont,
            ref,
            active,
            self.acting if held is None else held,
            *self.state.arrays(),
            *self.law.arrays(),
            self.consts,
            self.out,
            self.used,
            self.verdict,
        )
        return self.out, self.verdict
