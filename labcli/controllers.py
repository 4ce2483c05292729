"""Runtime controllers: discrete-time, with state, stepping ``n`` rigs at once.

A controller sees the :class:`Measurement` of a tick (positions from the encoders,
velocities from the shared estimator) and the reference, and returns the commanded
voltage. After clipping, the runner tells it the voltage actually applied, which an
observer needs. Gains may be arrays of shape ``(n,)`` (one per rig, for sweeps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from labcli.params import coast_distance
from labcli.storage import SignalSpec

if TYPE_CHECKING:
    from labcli.tick import LinearLaw


@dataclass
class Measurement:
    """What the runner knows about ``n`` rigs at one tick (SI units)."""

    t: float
    x: NDArray
    xdot: NDArray
    theta: NDArray
    thetadot: NDArray


class Controller(Protocol):
    """The interface the runner drives."""

    #: extra signals the controller records each tick (e.g. observer estimates)
    signals: tuple[SignalSpec, ...]

    def reset(self, n: int, dt: float) -> None:
        """Prepare for a run of ``n`` rigs at sample period ``dt`` [s]."""

    def step(self, meas: Measurement, ref: NDArray) -> NDArray:
        """Commanded voltage [V], shape ``(n,)``, for reference ``ref`` [m]."""

    def applied(self, volts: NDArray) -> None:
        """The voltage actually applied this tick [V] (after clipping)."""

    def record(self) -> dict[str, NDArray]:
        """Values of :attr:`signals` for this tick, each ``(n, ...)``."""

    def describe(self) -> dict[str, Any]:
        """What the controller is, for the run file."""

    def linear_law(self, n: int, dt: float) -> LinearLaw | None:
        """The controller as a :class:`~labcli.tick.LinearLaw` for the compiled tick
        (after :meth:`reset`), or None: it runs in Python."""


class ZeroController:
    """Commands 0 V: the motor stays unpowered (encoder calibration, hardware checks)."""

    signals: tuple[SignalSpec, ...] = ()

    def reset(self, n: int, dt: float) -> None:
        """Nothing to prepare."""

    def step(self, meas: Measurement, ref: NDArray) -> NDArray:
        """Always 0 V."""
        return np.zeros_like(meas.x)

    def applied(self, volts: NDArray) -> None:
        """Nothing to update."""

    def record(self) -> dict[str, NDArray]:
        """No extra signals."""
        return {}

    def describe(self) -> dict[str, Any]:
        """The motor is off."""
        return {"type": "none", "law": "u = 0 (motor unpowered)"}

    def linear_law(self, n: int, dt: float) -> LinearLaw:
        """u = 0."""
        from labcli.tick import linear_law as make_law

        return make_law(n, np.zeros(5))


class ProportionalController:
    """``u = K (x_ref - x)`` on the cart position (Labs 3 and 4).

    Parameters
    ----------
    K
        Gain [V/m], a scalar or one per rig.
    """

    signals: tuple[SignalSpec, ...] = ()

    def __init__(self, K: ArrayLike) -> None:
        self.K = np.asarray(K, dtype=float)

    def reset(self, n: int, dt: float) -> None:
        """Nothing to remember between ticks."""

    def step(self, meas: Measurement, ref: NDArray) -> NDArray:
        """Proportional law on the position error."""
        return self.K * (ref - meas.x)

    def applied(self, volts: NDArray) -> None:
        """A P controller has no state to update."""

    def record(self) -> dict[str, NDArray]:
        """No extra signals."""
        return {}

    def describe(self) -> dict[str, Any]:
        """The law and its gain."""
        return {"type": "proportional", "law": "u = K (x_ref - x)", "K": self.K.tolist()}

    def linear_law(self, n: int, dt: float) -> LinearLaw:
        """u = -K x + K ref."""
        from labcli.tick import linear_law as make_law
        from labcli.tick import per_rig_gain

        K = per_rig_gain(self.K, n)
        D = np.zeros((n, 5))
        D[:, 0], D[:, 4] = -K, K
        return make_law(n, D)


class LeadController:
    """``C(s) = Kd (s + a) / (s/p + 1)`` on the error ``e = x_ref - x`` (Lab 4's PD).

    Discretised with the bilinear (Tustin) transform at the loop's sample period T:

        (2/T + p) u[k] + (p - 2/T) u[k-1] = Kd p ((2/T + a) e[k] + (a - 2/T) e[k-1])

    The filtering pole p keeps the derivative from amplifying encoder noise.
    Gains may be arrays (one per rig).
    """

    signals: tuple[SignalSpec, ...] = ()

    def __init__(self, Kd: ArrayLike, zero: ArrayLike, pole: ArrayLike) -> None:
        self.Kd = np.asarray(Kd, dtype=float)
        self.zero = np.asarray(zero, dtype=float)
        self.pole = np.asarray(pole, dtype=float)

    def reset(self, n: int, dt: float) -> None:
        """Compute the difference-equation coefficients and clear the state."""
        w = 2.0 / dt
        kp = self.Kd * self.pole
        a0 = w + self.pole
        self._b0 = kp * (w + self.zero) / a0
        self._b1 = kp * (self.zero - w) / a0
        self._a1 = (self.pole - w) / a0
        self._e = np.zeros(n)
        self._u = np.zeros(n)

    def step(self, meas: Measurement, ref: NDArray) -> NDArray:
        """One step of the difference equation."""
        e = ref - meas.x
        u = self._b0 * e + self._b1 * self._e - self._a1 * self._u
        self._e, self._u = e, u
        return u

    def applied(self, volts: NDArray) -> None:
        """The filter runs on its own output; clipping does not feed back."""

    def record(self) -> dict[str, NDArray]:
        """No extra signals."""
        return {}

    def linear_law(self, n: int, dt: float) -> LinearLaw:
        """z = (e[k-1], u[k-1]): u = b0 e + b1 z0 - a1 z1 with e = ref - x; z <- (e, u)."""
        from labcli.tick import linear_law as make_law
        from labcli.tick import per_rig_gain

        b0, b1, a1 = (per_rig_gain(c, n) for c in (self._b0, self._b1, self._a1))
        D = np.zeros((n, 5))
        D[:, 0], D[:, 4] = -b0, b0
        Cz = np.column_stack([b1, -a1])
        Bz = np.zeros((2, 5))
        Bz[0, 0], Bz[0, 4] = -1.0, 1.0
        return make_law(n, D, 2, Cz=Cz, Bz=Bz, Hz=np.array([0.0, 1.0]))

    def describe(self) -> dict[str, Any]:
        """The law, its parameters and the discretisation."""
        return {
            "type": "lead (PD with filtering pole)",
            "law": "C(s) = Kd (s + a)/(s/p + 1)",
            "Kd": self.Kd.tolist(),
            "zero": self.zero.tolist(),
            "pole": self.pole.tolist(),
            "discretisation": "Tustin (bilinear)",
        }


STATE_NAMES = ("x", "xdot", "theta", "thetadot")


class LuenbergerObserver:
    """x_hat' = A x_hat + B u + L (y - C x_hat), discretised exactly at the loop period
    with u and y held over each sample (zero-order hold): x_hat[k+1] = Phi x_hat[k] +
    Gamma [u[k]; y[k]]. The estimate used at tick k is therefore built from the samples
    up to k-1, one period behind, which at 1 kHz costs far less than it adds in noise.
    """

    def __init__(self, A: NDArray, B: NDArray, C: NDArray, L: NDArray) -> None:
        self.A, self.B, self.C, self.L = A, B, C, L

    def reset(self, n: int, dt: float) -> None:
        """Discretise for period ``dt`` and clear the estimates."""
        from labcli.linear import discretise

        inputs = np.hstack([self.B, self.L])
        self._Phi, self._Gamma = discretise(self.A - self.L @ self.C, inputs, dt)
        self._PhiT = np.ascontiguousarray(self._Phi.T)
        self.x_hat = np.zeros((n, self.A.shape[0]))
        self.started = False

    def start_at(self, x_hat: NDArray) -> None:
        """Continue from the given estimates ``(n, 4)`` (e.g. a mode switch)."""
        self.x_hat = np.array(x_hat, dtype=float)
        self.started = True

    def update(self, u: NDArray, y: NDArray) -> None:
        """Advance one period with the applied input ``(n,)`` and measurement ``(n, 2)``."""
        g = self._Gamma
        self.x_hat = (
            self.x_hat @ self._PhiT
            + u[:, None] * g[:, 0]
            + y[:, 0:1] * g[:, 1]
            + y[:, 1:2] * g[:, 2]
        )


class StateFeedbackController:
    """``u = K (r - x_s)`` with r = (x_ref, 0, 0, 0) (Labs 6a to 6c).

    The state x_s is either the measured positions with the runner's filtered-derivative
    velocities (``observer=None``) or a Luenberger observer's estimate. The observer
    starts from the first measurement (positions, zero velocities).
    """

    def __init__(self, K: ArrayLike, observer: LuenbergerObserver | None = None) -> None:
        self.K = np.atleast_2d(np.asarray(K, dtype=float))
        self.observer = observer
        self.signals = (
            (
                SignalSpec(
                    "x_hat",
                    "SI",
                    "observer estimate of (x [m], xdot [m/s], theta [rad], thetadot [rad/s])",
                    (4,),
                ),
            )
            if observer is not None
            else ()
        )

    def reset(self, n: int, dt: float) -> None:
        """Prepare the observer, if any."""
        if self.observer is not None:
            self.observer.reset(n, dt)
        self._used = np.zeros((n, 4))

    def state(self, meas: Measurement) -> NDArray:
        """The state the law acts on, ``(n, 4)``."""
        if self.observer is None:
            return np.column_stack([meas.x, meas.xdot, meas.theta, meas.thetadot])
        if not self.observer.started:
            n = len(meas.x)
            first = np.zeros((n, 4))
            first[:, 0], first[:, 2] = meas.x, meas.theta
            self.observer.start_at(first)
        return self.observer.x_hat

    def step(self, meas: Measurement, ref: NDArray) -> NDArray:
        """The law on the chosen state."""
        xs = self.state(meas)
        self._used = xs
        self._y = np.empty((len(meas.x), 2))
        self._y[:, 0], self._y[:, 1] = meas.x, meas.theta
        return (
            self.K[:, 0] * ref - xs @ self.K[0]
            if self.K.shape[0] == 1
            else np.sum(self.K * np.column_stack([ref - xs[:, 0], -xs[:, 1:]]), axis=1)
        )

    def applied(self, volts: NDArray) -> None:
        """Feed the applied voltage and this tick's measurement to the observer."""
        if self.observer is not None:
            self.observer.update(volts, self._y)

    def record(self) -> dict[str, NDArray]:
        """The estimate the law used this tick."""
        return {"x_hat": self._used} if self.observer is not None else {}

    def linear_law(self, n: int, dt: float) -> LinearLaw:
        """On the measured state: u = -K (x, xdot, theta, thetadot) + K0 ref. On the
        observer (z = x_hat, started at (x, 0, theta, 0)): u = -K z + K0 ref, and
        z <- Phi z + Gamma_u u + Gamma_y (x, theta)."""
        from labcli.tick import linear_law as make_law

        K = np.ascontiguousarray(
            np.broadcast_to(self.K, (n, 4)) if self.K.shape[0] == 1 else self.K
        )
        D = np.zeros((n, 5))
        D[:, 4] = K[:, 0]
        if self.observer is None:
            D[:, :4] = -K
            return make_law(n, D)
        obs = self.observer
        g = obs._Gamma
        Bz = np.zeros((4, 5))
        Bz[:, 0], Bz[:, 2] = g[:, 1], g[:, 2]
        S = np.zeros((4, 5))
        S[0, 0], S[2, 2] = 1.0, 1.0
        return make_law(n, D, 4, Cz=-K, Az=obs._Phi, Bz=Bz, Gz=g[:, 0], S=S, records="x_hat")

    def describe(self) -> dict[str, Any]:
        """The law, K and the state source."""
        out: dict[str, Any] = {
            "type": "state feedback",
            "law": "u = K (r - x)",
            "K": self.K.tolist(),
            "state": "observer" if self.observer else "derivative",
        }
        if self.observer is not None:
            out["L"] = self.observer.L.tolist()
            out["observer"] = "Luenberger, ZOH-discretised, started at the first measurement"
        return out


PUMP, BALANCE = 0, 1


#: a catch the plan put off is planned again this much later [s] (each plan costs a
#: simulated catch, 200 steps: 2 ms interpreted)
PLAN_EVERY = 0.01


class SwingUpController:
    """Swing the pendulum up from hanging, catch it and balance it (Lab 6d).

    A mode supervisor per rig: pump energy while the wrapped angle is outside the catch
    threshold; inside it (with the energy to reach upright), switch to the LQR on a
    Luenberger observer started from the current state (positions, filtered-derivative
    velocities); fall back to pumping if the angle leaves the release angle (hysteresis
    between the two). The catch holds the cart where it was caught and brings it back to the
    reference along a ramp of ``return_time`` seconds, rather than dragging it back at once,
    which could carry it into the end of the track.

    Energy E = 1/2 J thetadot^2 + m g Lp (cos theta - 1) is 0 upright at rest and
    dE/dt = -m Lp xddot thetadot cos theta, so pushing the cart with the sign of
    -thetadot cos theta adds energy. Two pumping laws:

    - ``course``: V = +Vmax if thetadot cos theta <= 0 (0 counts as negative, the kick
      that starts a pendulum at rest), -Vmax if > 0, 0 once E >= 0 (the lab book's law).
    - ``track``: command a cart *acceleration* instead of a voltage,
      a = sat(k_E (E_ref - E), a_max) * (-sign(thetadot cos theta)) - k_x x - k_v xdot,
      turned into volts through the cart's motor model V = (M_eff a + b xdot) / c. The
      pump is bounded (a_max) and fades as E nears E_ref (a little above upright's 0, for
      the losses); it also fades when it would push the cart outward near the ends
      (to zero at |x| = x_soft), and as the pump fades the cart is braked (its damping
      rises by k_brake), so that the catch does not begin with the cart running toward
      an end. The centring term is a slow spring-damper (about 1 rad/s, well below
      the pendulum's 5.5 rad/s swing), which pulls the cart's mean position back to the
      centre without cancelling the pumping. With ``x_limit``, a cart heading for an
      end brakes once the deceleration it needs to stop short of the limit grows
      (:meth:`_wall`).

    The acceleration becomes volts through the model and an inner velocity loop
    (``k_velocity`` [V per m/s]) on the velocity the accelerations add up to (leaking
    toward the measured one over ``velocity_leak`` [s]): a rig whose motor is weaker, or
    whose cart is heavier or more damped, than the model's still gets the acceleration.

    With ``x_limit`` a catch is also planned first, under the voltage limit
    (:class:`~labcli.catch_plan.CatchPlan`): it is taken only if the LQR, saturating,
    keeps the cart within ``x_limit`` and its rest point at 0 V within the rig's
    ``coast`` limit (``coast``: coast limit [m], braking time [s], friction [m/s^2]),
    both less ``catch_margin``; otherwise it is put off to a later moment or swing. A
    catch the rig cannot hold after all (its cart within ``let_go_margin`` of either
    limit) lets the pendulum go and pumps again, braking the cart.
    """

    def __init__(
        self,
        plant: Any,
        K: NDArray,
        observer: LuenbergerObserver,
        law: str,
        vmax: float,
        threshold: float,
        release: float,
        pump: dict[str, float],
        x_limit: float | None = None,
        coast: tuple[float, float, float] | None = None,
    ) -> None:
        if law not in ("track", "course"):
            raise ValueError("law must be track or course")
        self.plant, self.K, self.observer, self.law = plant, np.atleast_2d(K), observer, law
        self.vmax, self.threshold, self.release = vmax, threshold, release
        self.pump = dict(pump)
        self.x_limit = x_limit
        self._plan = None
        if x_limit is not None:
            from labcli.catch_plan import CatchPlan

            margin = self.pump["catch_margin"]
            # the rig's coast rule (coast limit, braking time, friction): none, no rule
            limit, braking, friction = coast if coast is not None else (math.inf, 0.0, 0.0)
            self._coast = (limit, braking, friction)  # for _running_off
            self._plan = CatchPlan.design(
                observer.A,
                observer.B,
                self.K,
                vmax * self.pump["catch_headroom"],
                x_limit - margin,
                limit - margin,
                braking,
                friction,
            )
        self.signals = (
            SignalSpec("mode", "", "controller mode: 0 pumping energy, 1 balancing (LQR)"),
            SignalSpec("energy", "J", "pendulum energy, 0 upright at rest"),
            SignalSpec(
                "x_hat",
                "SI",
                "observer estimate (x, xdot, theta, thetadot); valid while balancing",
                (4,),
            ),
        )

    def reset(self, n: int, dt: float) -> None:
        """All rigs start pumping."""
        self.observer.reset(n, dt)
        self.mode = np.full(n, PUMP)
        self.switches = np.zeros(n, dtype=int)
        self._energy = np.zeros(n)
        self._y = np.zeros((n, 2))
        self._x_catch = np.zeros(n)
        self._t_catch = np.zeros(n)
        self._next_plan = np.full(n, -np.inf)
        self._v_ref = np.zeros(n)
        self._dt = dt
        plant = self.plant
        # the plant's constants, looked up once (a tick on the rig has a deadline)
        self._consts = (plant.a, plant.back_emf_damping, plant.force_per_volt)
        self._half_inertia = 0.5 * plant.pendulum_inertia
        self._mg, self._Lp = plant.m * plant.g, plant.Lp

    def _pump(self, meas: Measurement, energy: NDArray) -> NDArray:
        s = meas.thetadot * np.cos(meas.theta)
        push = np.where(s <= 0.0, 1.0, -1.0)  # the sign that adds energy; 0 kicks forward
        if self.law == "course":
            return np.where(energy >= 0.0, 0.0, push * self.vmax)
        p = self.pump
        # np.minimum/np.maximum, not np.clip: the same numbers, a fraction of the time
        a_max = p["a_max"]
        drive = np.minimum(np.maximum(p["k_energy"] * (p["energy_ref"] - energy), -a_max), a_max)
        a = drive * push
        # near the ends, stop pushing outward: the pump fades to 0 at |x| = x_soft
        outward = np.maximum(meas.x * np.sign(a), 0.0)
        a = a * np.minimum(np.maximum(1.0 - outward / p["x_soft"], 0.0), 1.0)
        # as the pump fades near the target energy, brake the cart so that the catch
        # does not start with the cart running toward an end
        k_v = p["k_v"] + p["k_brake"] * (1.0 - np.abs(drive) / p["a_max"])
        a = a - p["k_x"] * meas.x - k_v * meas.xdot
        if self.x_limit is not None:
            a = self._wall(meas, a)
        inv_mass, damping, per_volt = self._consts
        # the model's volts for that acceleration, and an inner velocity loop: the cart
        # should move at the velocity the commanded accelerations add up to, which a
        # rig with a weaker motor or more damping than the model's does not without it
        # (it stalled such rigs' pump short of upright); the loop's reference leaks
        # toward the measured velocity, so that it never winds up
        v_ref, dt = self._v_ref, self._dt
        volts = (a / inv_mass + damping * meas.xdot) / per_volt
        volts = volts + p["k_velocity"] * (v_ref - meas.xdot)
        self._v_ref = v_ref + a * dt + (meas.xdot - v_ref) * (dt / p["velocity_leak"])
        return volts

    def _wall(self, meas: Measurement, a: NDArray) -> NDArray:
        """Plan for the cart's stop while pumping: a cart heading for an end brakes, from
        the moment the deceleration it needs to stop short of ``x_limit`` less the margin
        exceeds ``wall_start``, blending fully into that braking (times ``wall_gain``) by
        ``wall_full`` [m/s^2]; a cart already past that line and heading out brakes
        fully, however slowly it moves."""
        p, v = self.pump, meas.xdot
        heading = np.sign(v)
        room = self.x_limit - p["catch_margin"] - meas.x * heading
        need = v * v / (2.0 * np.maximum(room, 1e-3))
        # past the margin and still heading out, however slowly: brake fully (a cart
        # creeping outward needs little to stop, but is already where it should not be)
        need = np.where(room <= 0.0, np.maximum(need, p["wall_full"]), need)
        w = np.minimum(
            np.maximum((need - p["wall_start"]) / (p["wall_full"] - p["wall_start"]), 0.0), 1.0
        )
        return (1.0 - w) * a - w * heading * p["wall_gain"] * need

    def step(self, meas: Measurement, ref: NDArray) -> NDArray:
        """Supervise the mode, then pump or balance."""
        # labcli.model.pendulum_energy, with its constants looked up once
        energy = self._half_inertia * meas.thetadot**2 + self._mg * (
            self._Lp * (np.cos(meas.theta) - 1.0)
        )
        # Catch inside the threshold once the pendulum has the energy to reach upright
        # (E >= catch_energy; both terms of E scale with m, so a wrong mass does not move
        # this boundary), or once it is close to upright anyway: a pendulum arriving too
        # slowly would stall short of the top and the LQR would chase it with the cart,
        # off the end of the track.
        near = np.abs(meas.theta) <= self.threshold
        able = (energy >= self.pump["catch_energy"]) | (np.abs(meas.theta) <= self.threshold / 3)
        catch = (self.mode == PUMP) & near & able
        if self._plan is not None and catch.any():
            catch &= self._stops_in_time(meas, ref, catch)
        balancing = self.mode == BALANCE
        drop = balancing & (np.abs(meas.theta) > self.release)
        if self._plan is not None and balancing.any():  # no let-go check while pumping
            drop |= balancing & self._running_off(meas)
        if catch.any():
            start = np.column_stack([meas.x, meas.xdot, meas.theta, meas.thetadot])
            self.observer.x_hat[catch] = start[catch]
            self._x_catch = np.where(catch, meas.x, self._x_catch)
            self._t_catch = np.where(catch, meas.t, self._t_catch)
        self.mode = np.where(catch, BALANCE, np.where(drop, PUMP, self.mode))
        self._v_ref = np.where(self.mode == PUMP, self._v_ref, meas.xdot)
        self.switches += catch | drop
        x_hat = self.observer.x_hat
        # hold the cart where it was caught, then bring it back to the reference
        fade = np.minimum(
            np.maximum(1.0 - (meas.t - self._t_catch) / self.pump["return_time"], 0.0), 1.0
        )
        err = -x_hat
        err[:, 0] += ref + self._x_catch * fade
        u_balance = np.sum(self.K * err, axis=1)
        u = np.where(self.mode == BALANCE, u_balance, self._pump(meas, energy))
        self._energy = energy
        self._used = x_hat.copy()
        y = self._y
        y[:, 0] = meas.x
        y[:, 1] = meas.theta
        return u

    def _running_off(self, meas: Measurement) -> NDArray:
        """True for a cart that comes within ``let_go_margin`` of the track limit, or
        whose rest point at 0 V comes within it of the coast limit: a catch the plan
        took on the model that a weaker rig cannot hold. Such a rig lets the pendulum
        go and pumps again, its cart braked by :meth:`_wall`, before the run would have
        to stop it at the end."""
        limit, braking, friction = self._coast
        margin = self.pump["let_go_margin"]
        # the rest point is no farther out than |x| + braking time * |xdot|: on most
        # ticks that bound settles it (a tick on the rig has a deadline)
        x = np.abs(meas.x)
        if not (x + braking * np.abs(meas.xdot) > min(limit, self.x_limit) - margin).any():
            return np.zeros(len(x), dtype=bool)
        rest = meas.x + coast_distance(meas.xdot, braking, friction)
        return (np.abs(rest) > limit - margin) | (x > self.x_limit - margin)

    def _stops_in_time(self, meas: Measurement, ref: NDArray, asked: NDArray) -> NDArray:
        """True for the rigs in ``asked`` whose catch, planned under the voltage limit
        (:class:`~labcli.catch_plan.CatchPlan`), keeps the cart on the track: the LQR
        holds the cart where it was caught, so a cart caught moving fast toward an end,
        or a pendulum caught too fast for the voltage there is, runs the cart on. A
        catch that would overrun is put off (planned again :data:`PLAN_EVERY` later, a
        plan costs a simulated catch) to a later moment of the swing or a later swing."""
        t = np.broadcast_to(meas.t, meas.x.shape)
        due = asked & (t >= self._next_plan)
        ok = np.zeros(len(asked), dtype=bool)
        if not due.any():
            return ok
        ref = np.broadcast_to(ref, meas.x.shape)[due]
        # the LQR's target is where the cart was caught (plus the reference)
        start = np.column_stack([-ref, meas.xdot[due], meas.theta[due], meas.thetadot[due]])
        ok[due] = self._plan.keeps_on_track(ref + meas.x[due], start)
        self._next_plan = np.where(due & ~ok, t + PLAN_EVERY, self._next_plan)
        return ok

    def applied(self, volts: NDArray) -> None:
        """Keep the observer running on what was applied."""
        self.observer.update(volts, self._y)

    def record(self) -> dict[str, NDArray]:
        """Mode, energy and the estimate used."""
        return {"mode": self.mode.astype(float), "energy": self._energy, "x_hat": self._used}

    def linear_law(self, n: int, dt: float) -> None:
        """Not linear (a mode supervisor): it runs in Python."""
        return None

    def describe(self) -> dict[str, Any]:
        """Laws, thresholds, gains."""
        return {
            "type": "swing-up",
            "law": self.law,
            "vmax": self.vmax,
            "threshold": self.threshold,
            "release": self.release,
            "K": self.K.tolist(),
            "L": self.observer.L.tolist(),
            "pump": self.pump,
            "modes": {"0": "pump", "1": "balance (LQR on the observer)"},
        }
