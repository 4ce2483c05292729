"""The virtual IP02's integrator: RK4 substeps with cart friction, end stops, per rig.

One function, :func:`advance`, is the only integrator of the simulator. It calls the
physics of :mod:`labcli.model` (``cart_terms``, ``pendulum_terms``) and is compiled
together with them by numba (``cache=True``, so only the first run on a machine pays for
compiling) or the same Python is interpreted, as :mod:`labcli.jit` decides. Each rig is
integrated on its own, so a batch of rigs and the same rigs one by one agree exactly.

Friction (Karnopp): a cart at rest stays at rest while the force on it is within the
static friction; otherwise Coulomb friction opposes its motion (or, at rest, the force),
held over the substep, plus viscous friction; a moving cart whose velocity would change
sign stops first.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from labcli import jit
from labcli.model import cart_terms, pendulum_terms


def _derivs(x, v, th, w, V, M, m, Lp, g, rotor, b, c, Bp, coulomb, Bv, hold, pendulum):
    """(xdot, xddot, thetadot, thetaddot) of one rig for a held voltage and friction."""
    dr, ms = cart_terms(v, th, w, V, M, m, Lp, g, rotor, b, c, Bp, 0.0, pendulum)
    xdd = 0.0 if hold else (dr + coulomb - Bv * v) / ms
    if pendulum:
        return v, xdd, w, pendulum_terms(th, w, xdd, m, Lp, g, Bp, 0.0)
    return v, xdd, 0.0, 0.0


def _advance(state, volts, h, substeps, P, pendulum, end_stops, half_track):
    """Integrate ``substeps`` steps of ``h`` seconds for every rig, in place.

    ``P`` is ``(n, 11)``: M, m, Lp, g, rotor, b, c, Bp, Fc, Fs, Bv per rig.
    """
    n = state.shape[0]
    for i in range(n):
        M, m, Lp, g, rotor = P[i, 0], P[i, 1], P[i, 2], P[i, 3], P[i, 4]
        b, c, Bp, Fc, Fs, Bv = P[i, 5], P[i, 6], P[i, 7], P[i, 8], P[i, 9], P[i, 10]
        V = volts[i]
        friction = Fc > 0.0 or Fs > 0.0
        x, v, th, w = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
        for _ in range(substeps):
            stuck = friction and v == 0.0
            drive, _mass = cart_terms(v, th, w, V, M, m, Lp, g, rotor, b, c, Bp, 0.0, pendulum)
            hold = stuck and abs(drive) <= Fs
            direction = np.sign(drive) if stuck else np.sign(v)
            cf = -Fc * direction
            a1, a2, a3, a4 = _derivs(
                x, v, th, w, V, M, m, Lp, g, rotor, b, c, Bp, cf, Bv, hold, pendulum
            )
            b1, b2, b3, b4 = _derivs(
                x + 0.5 * h * a1,
                v + 0.5 * h * a2,
                th + 0.5 * h * a3,
                w + 0.5 * h * a4,
                V,
                M,
                m,
                Lp,
                g,
                rotor,
                b,
                c,
                Bp,
                cf,
                Bv,
                hold,
                pendulum,
            )
            c1, c2, c3, c4 = _derivs(
                x + 0.5 * h * b1,
                v + 0.5 * h * b2,
                th + 0.5 * h * b3,
                w + 0.5 * h * b4,
                V,
                M,
                m,
                Lp,
                g,
                rotor,
                b,
                c,
                Bp,
                cf,
                Bv,
                hold,
                pendulum,
            )
            d1, d2, d3, d4 = _derivs(
                x + h * c1,
                v + h * c2,
                th + h * c3,
                w + h * c4,
                V,
                M,
                m,
                Lp,
                g,
                rotor,
                b,
                c,
                Bp,
                cf,
                Bv,
                hold,
                pendulum,
            )
            x_new = x + (h / 6.0) * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            v_new = v + (h / 6.0) * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
            th = th + (h / 6.0) * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
            w = w + (h / 6.0) * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
            if hold or (friction and not stuck and v_new * v < 0.0):
                v_new = 0.0
            if end_stops and abs(x_new) >= half_track:
                x_new = half_track if x_new > 0 else -half_track
                if v_new * x_new > 0:
                    v_new = 0.0
            x, v = x_new, v_new
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = x, v, th, w


_kernels: dict[bool, Callable] = {}


def kernel(compiled: bool | None = None) -> Callable:
    """The integrator :func:`_advance`, compiled (numba, cached on disk; loaded once and
    warmed on a dummy rig of each model, so that no run's first tick compiles) or
    interpreted; by default as :func:`labcli.jit.compiled` says."""
    compiled = jit.tier(compiled)
    if compiled not in _kernels:
        if compiled:
            cart, pend = jit.njit(cart_terms), jit.njit(pendulum_terms)
            derivs = jit.njit(_derivs, cart_terms=cart, pendulum_terms=pend)
            k = jit.njit(_advance, cart_terms=cart, _derivs=derivs)
            P = np.ones((1, 11))
            for pendulum in (False, True):
                k(np.zeros((1, 4)), np.zeros(1), 1e-3, 1, P, pendulum, False, 1.0)
        else:
            k = _advance
        _kernels[compiled] = k
    return _kernels[compiled]


def advance(
    state: np.ndarray,
    volts: np.ndarray,
    h: float,
    substeps: int,
    P: np.ndarray,
    pendulum: bool,
    end_stops: bool,
    half_track: float,
) -> None:
    """Integrate every rig ``substeps`` steps of ``h`` seconds with the voltage held."""
    kernel()(
        state,
        np.ascontiguousarray(volts, dtype=np.float64),
        float(h),
        int(substeps),
        P,
        bool(pendulum),
        bool(end_stops),
        float(half_track),
    )


#: columns of the actuator table (:func:`actuator`): volts to DAC (with the wiring sign),
#: the DAC's range, DAC to motor volts, the amplifier's limit
ACTUATOR_COLUMNS = ("to_dac", "dac_range", "to_motor", "amp_limit")


def actuator(rig: object, sim: object, n: int, wiring: object = 1.0) -> np.ndarray:
    """The actuator path of ``n`` rigs, ``(n, 4)`` of :data:`ACTUATOR_COLUMNS`: the one
    place it is built, for the simulator's write, its compiled block loop and identify's
    replay. A voltage ``u`` reaches the motor as ``clip(clip(u * to_dac, dac_range) *
    to_motor, amp_limit)``.

    Parameters
    ----------
    rig, sim
        The rig's amplifier gain [V/V] and DAC range [V]; the realism's actuator gain
        [V/V], amplifier limit [V] and output saturation (possibly per-rig arrays).
    wiring
        The sign of the motor's wiring (+1 or -1, per rig or one for all).
    """
    import math

    act = np.empty((n, 4))
    act[:, 0] = np.broadcast_to(np.asarray(wiring, float), (n,)) / rig.amplifier_gain
    act[:, 1] = rig.dac_range if sim.output_saturation else math.inf
    act[:, 2] = rig.amplifier_gain * np.broadcast_to(np.asarray(sim.actuator_gain, float), (n,))
    act[:, 3] = np.broadcast_to(np.asarray(sim.amplifier_limit, float), (n,))
    return act


def pack(plant: object, sim: object, n: int) -> np.ndarray:
    """The kernel's parameter table ``(n, 11)`` from (possibly per-rig) parameters."""
    cols = [
        plant.M,
        plant.m,
        plant.Lp,
        plant.g,
        plant.rotor_mass,
        plant.back_emf_damping,
        plant.force_per_volt,
        sim.pivot_damping,
        sim.cart_coulomb_friction,
        np.maximum(sim.cart_static_friction, sim.cart_coulomb_friction),
        sim.cart_viscous_damping,
    ]
    return np.ascontiguousarray(
        np.column_stack([np.broadcast_to(np.asarray(c, float), (n,)) for c in cols])
    )
