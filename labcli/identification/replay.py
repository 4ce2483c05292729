"""Replay a recorded voltage on many candidate rigs at once: the simulator's own physics.

A recorded run is the voltage the loop wrote each tick and the positions it read. To ask
how a candidate rig would have moved, the same voltage goes through the candidate's
actuator path exactly as the virtual rig applies the voltage it is written
(wiring sign, DAC clip, amplifier gain and limit, whole-tick delay) and the state is
integrated between ticks by the simulator's one integrator
(:func:`labcli.backends.sim_kernel.advance`, RK4 with the cart's friction). Each candidate
is one rig of the batch, so a population of an optimiser is one call.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from labcli import jit
from labcli.backends.sim_kernel import ACTUATOR_COLUMNS as _ACTUATOR_COLUMNS
from labcli.backends.sim_kernel import _advance

#: columns of the actuator table (built by :func:`labcli.backends.sim_kernel.actuator`)
ACTUATOR_COLUMNS = _ACTUATOR_COLUMNS


def _replay(u, P, act, delay, h, substeps, pendulum, half_track, start, out_x, out_th):
    """Positions ``out_x`` and angles ``out_th`` ``(n, T)`` of ``n`` rigs driven by the
    voltages ``u`` ``(T,)``; ``start`` ``(n, 4)`` is each rig's x, xdot, theta, thetadot."""
    n = P.shape[0]
    T = u.shape[0]
    state = np.zeros((n, 4))
    for i in range(n):
        for j in range(4):
            state[i, j] = start[i, j]
    volts = np.zeros(n)
    for k in range(T):
        for i in range(n):
            out_x[i, k] = state[i, 0]
            out_th[i, k] = state[i, 2]
            j = k - delay[i]
            if j < 0:
                volts[i] = 0.0
            else:
                dac = u[j] * act[i, 0]
                dac = min(max(dac, -act[i, 1]), act[i, 1])
                motor = dac * act[i, 2]
                volts[i] = min(max(motor, -act[i, 3]), act[i, 3])
        _advance(state, volts, h, substeps, P, pendulum, False, half_track)


_kernels: dict[bool, Callable] = {}


def kernel(compiled: bool | None = None) -> Callable:
    """:func:`_replay`, compiled (numba, without Python's lock, so that threads replay
    slices of a population side by side) or interpreted, as :func:`labcli.jit.tier` says."""
    compiled = jit.tier(compiled)
    if compiled not in _kernels:
        if compiled:
            from labcli.backends.sim_kernel import cart_terms, pendulum_terms

            cart, pend = jit.njit(cart_terms), jit.njit(pendulum_terms)
            from labcli.backends import sim_kernel

            derivs = jit.njit(sim_kernel._derivs, cart_terms=cart, pendulum_terms=pend)
            advance = jit.njit(_advance, cart_terms=cart, _derivs=derivs)
            _kernels[compiled] = jit.njit(_replay, nogil=True, _advance=advance)
        else:
            _kernels[compiled] = _replay
    return _kernels[compiled]


def replay(
    u: np.ndarray,
    P: np.ndarray,
    act: np.ndarray,
    delay: np.ndarray,
    rate: float,
    pendulum: bool,
    half_track: float,
    start: np.ndarray,
    compiled: bool | None = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Replay the voltages ``u`` [V] recorded at ``rate`` [Hz] on ``n`` rigs.

    Parameters
    ----------
    u
        The voltage written each tick, ``(T,)`` [V].
    P
        The integrator's parameter table ``(n, 11)``
        (:func:`labcli.backends.sim_kernel.pack`).
    act
        The actuator table ``(n, 4)``, :data:`ACTUATOR_COLUMNS`.
    delay
        Whole ticks between writing a voltage and the motor seeing it, ``(n,)``.
    pendulum
        Integrate the pendulum too (a run with it mounted).
    start
        x [m], xdot [m/s], theta [rad, true angle], thetadot [rad/s] at the first tick,
        ``(4,)`` for every rig or ``(n, 4)`` one each.

    Returns
    -------
    x, theta
        ``(n, T)``: each rig's position [m] and true angle [rad] as each tick read them.
    """
    n, T = P.shape[0], len(u)
    dt = 1.0 / rate
    substeps = max(1, int(np.ceil(dt / 1e-3 - 1e-9)))
    out_x = np.empty((n, T))
    out_th = np.empty((n, T))
    kernel(compiled)(
        np.ascontiguousarray(u, dtype=np.float64),
        np.ascontiguousarray(P),
        np.ascontiguousarray(act, dtype=np.float64),
        np.ascontiguousarray(delay, dtype=np.int64),
        dt / substeps,
        substeps,
        bool(pendulum),
        float(half_track),
        np.ascontiguousarray(np.broadcast_to(np.asarray(start, float), (n, 4))),
        out_x,
        out_th,
    )
    return out_x, out_th
