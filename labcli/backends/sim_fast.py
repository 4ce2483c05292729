"""The virtual IP02 and the compiled tick in one compiled loop: a block of ticks at a time.

When the simulator runs at full speed (not paced to the wall clock), without taps or a
hand on the rig, and the controller is a :class:`~labcli.tick.LinearLaw`, the run loop
hands it whole blocks of ticks (a recorder block, 0.25 s of run time): each tick reads
the encoders (noise and quantisation as :meth:`SimBackend.read_counts`), calls the same
compiled tick the Python loop calls (:mod:`labcli.tick`), writes the voltage (DAC range,
amplifier gain and limit, actuation delay as :meth:`SimBackend.write_volts`), records,
and integrates the period (:func:`labcli.backends.sim_kernel.advance`). Python is back
between blocks: the run file, the display, a stop signal. For short work the same loop is
interpreted (:mod:`labcli.jit`).
"""

from __future__ import annotations

import math

import numpy as np


def _sim_block(
    m,
    state,
    P,
    h,
    substeps,
    pendulum,
    end_stops,
    half_track,
    geometry,
    noise,
    noisy,
    quantise,
    cart_noise,
    pend_noise,
    actuator,
    queue,
    qpos,
    volts,
    ref,
    active,
    prev,
    vel,
    z,
    first,
    stall,
    D,
    Cz,
    Az,
    Bz,
    Hz,
    Gz,
    S,
    consts,
    bx,
    btheta,
    bu,
    bucmd,
    bref,
    bcounts,
    bxd,
    btd,
    bused,
    verdicts,
):
    """Run up to ``m`` ticks of ``n`` rigs in place; returns the ticks run, negative when
    every rig had stopped by the last of them (which is then not integrated)."""
    n = state.shape[0]
    x_zero, zero_angle, kx, kt = geometry[0], geometry[1], geometry[2], geometry[3]
    cpm, cpr, hanging = geometry[4], geometry[5], geometry[6] > 0.5
    to_dac, dac_range = actuator[0, 0], actuator[0, 1]
    counts = np.empty((n, 2))
    si = np.empty((n, 3))
    out = np.empty((n, 4))
    used = np.empty(z.shape)
    verdict = np.empty(n, dtype=np.int64)
    acted = np.full(n, np.nan)  # the simulator acts on every sample: nothing held
    depth = queue.shape[0]
    for j in range(m):
        for i in range(n):
            c0 = (state[i, 0] - x_zero) * kx
            c1 = (state[i, 2] - zero_angle) * kt if pendulum else 0.0
            if noisy:
                c0 += noise[i, j, 0] * cart_noise[i]
                if pendulum:
                    c1 += noise[i, j, 1] * pend_noise[i]
            if quantise:
                c0 = np.rint(c0)
                c1 = np.rint(c1)
            counts[i, 0] = c0
            counts[i, 1] = c1
            bcounts[j, i, 0] = c0
            bcounts[j, i, 1] = c1
        _C2SI(counts, cpm, cpr, hanging, si)
        _TICK(
            si[:, 0],
            si[:, 1],
            si[:, 2],
            ref[j],
            active,
            acted,
            prev,
            vel,
            z,
            first,
            stall,
            D,
            Cz,
            Az,
            Bz,
            Hz,
            Gz,
            S,
            consts,
            out,
            used,
            verdict,
        )
        pos = qpos[0]
        for i in range(n):
            dac = out[i, 3] * to_dac
            if dac_range < math.inf:
                dac = min(max(dac, -dac_range), dac_range)
            motor = dac * actuator[i, 2]
            queue[pos, i] = min(max(motor, -actuator[i, 3]), actuator[i, 3])
        pos = (pos + 1) % depth
        qpos[0] = pos
        any_active = False
        for i in range(n):
            volts[i] = queue[pos, i]
            bx[j, i] = si[i, 0]
            btheta[j, i] = si[i, 1]
            bxd[j, i] = out[i, 0]
            btd[j, i] = out[i, 1]
            bucmd[j, i] = out[i, 2]
            bu[j, i] = out[i, 3]
            bref[j, i] = ref[j, i]
            verdicts[j, i] = verdict[i]
            for r in range(used.shape[1]):
                bused[j, i, r] = used[i, r]
            any_active = any_active or active[i]
        if not any_active:
            return -(j + 1)
        _ADVANCE(state, volts, h, substeps, P, pendulum, end_stops, half_track)
    return m


_blocks: dict[bool, object] = {}


def block_loop(compiled: bool | None = None):
    """The block loop, compiled (numba, cached on disk, built once) with the compiled
    tick and integrator, or interpreted with the interpreted ones; by default as
    :func:`labcli.jit.compiled` says."""
    from labcli import jit
    from labcli.backends import sim_kernel
    from labcli.tick import kernels

    compiled = jit.tier(compiled)
    if compiled not in _blocks:
        k = kernels(compiled)
        calls = {
            "_TICK": k["tick"],
            "_C2SI": k["counts_to_si"],
            "_ADVANCE": sim_kernel.kernel(compiled),
        }
        _blocks[compiled] = (jit.njit if compiled else jit.bind)(_sim_block, **calls)
    return _blocks[compiled]


# the functions the block loop calls, bound by block_loop
_TICK = _C2SI = _ADVANCE = None
