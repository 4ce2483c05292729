"""The swing-up's catch planned under the voltage limit: does the LQR, saturating at
vmax, keep the cart on the track?

A pendulum caught fast asks the LQR for more than vmax (tens of volts on the linear
model), and a saturated catch runs the cart much farther than the linear model says: on
rigs scattered by 20 %, catches the linear plan put 0.33 m from the centre ran to 0.37-
0.41 m (the nominal model under saturation says 0.37-0.41 m too). So the plan simulates
the catch as it will go: the design model's linear dynamics (exact over each step, the
voltage held) with the LQR's voltage clipped to ±vmax, every :data:`PLAN_STEP` over
:data:`PLAN_HORIZON`, and accepts a catch only if the cart stays within the track limit
and never heads for an end faster than it can coast to a stop short of it at 0 V (the
rule the rig stops a run by, :func:`labcli.params.coast_distance`). The linear dynamics
under saturation are within about 12 mm of the nonlinear model's over the catch (the
pendulum within 15 deg of upright).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labcli import jit
from labcli.tick import coast_length

#: the plan's step [s] and horizon [s]: the saturated part of a catch is over in 0.5 s,
#: the cart's excursion in about 1.5 s
PLAN_STEP, PLAN_HORIZON = 0.01, 2.0


def _plan(
    phi: NDArray,
    gamma: NDArray,
    k: NDArray,
    vmax: float,
    steps: int,
    target: NDArray,
    start: NDArray,
    track: float,
    coast: float,
    braking: float,
    friction: float,
    ok: NDArray,
) -> None:
    """``ok[i]``: whether the catch from ``start[i]`` (the state less the target, whose
    cart position is ``target[i]``) keeps the cart within ``track`` and its rest point
    at 0 V within ``coast`` [m] over ``steps`` steps of ``x' = phi x + gamma u``,
    ``u = clip(-k x, -vmax, vmax)``."""
    for i in range(start.shape[0]):
        z0, z1, z2, z3 = start[i, 0], start[i, 1], start[i, 2], start[i, 3]
        good = True
        for _ in range(steps):
            u = -(k[0] * z0 + k[1] * z1 + k[2] * z2 + k[3] * z3)
            u = min(max(u, -vmax), vmax)
            n0 = phi[0, 0] * z0 + phi[0, 1] * z1 + phi[0, 2] * z2 + phi[0, 3] * z3 + gamma[0] * u
            n1 = phi[1, 0] * z0 + phi[1, 1] * z1 + phi[1, 2] * z2 + phi[1, 3] * z3 + gamma[1] * u
            n2 = phi[2, 0] * z0 + phi[2, 1] * z1 + phi[2, 2] * z2 + phi[2, 3] * z3 + gamma[2] * u
            n3 = phi[3, 0] * z0 + phi[3, 1] * z1 + phi[3, 2] * z2 + phi[3, 3] * z3 + gamma[3] * u
            z0, z1, z2, z3 = n0, n1, n2, n3
            x = target[i] + z0
            rest = x + math.copysign(coast_length(abs(z1), braking, friction), z1)
            if abs(x) > track or abs(rest) > coast:
                good = False
                break
        ok[i] = good


_kernels: dict[bool, object] = {}


def _kernel(compiled: bool) -> object:
    if compiled not in _kernels:
        _kernels[compiled] = (
            jit.njit(_plan, coast_length=jit.njit(coast_length)) if compiled else _plan
        )
    return _kernels[compiled]


@dataclass
class CatchPlan:
    """The catch of :class:`~labcli.controllers.SwingUpController`, planned under the
    voltage limit (see the module docstring).

    Parameters
    ----------
    phi, gamma
        The design model over one :data:`PLAN_STEP` with the voltage held (zero-order
        hold), ``(4, 4)`` and ``(4,)``.
    K
        The LQR's gain ``(4,)`` [V per SI unit]: ``u = K (target - x)``.
    vmax
        The voltage limit [V].
    track
        How far from the centre the cart may go [m] (the track limit less a margin).
    coast
        How far its rest point at 0 V may be [m] (the rig's coast limit less a margin).
    braking, friction
        How the cart coasts at 0 V: braking time [s] and friction deceleration [m/s^2].
    """

    phi: NDArray
    gamma: NDArray
    K: NDArray
    vmax: float
    track: float
    coast: float
    braking: float
    friction: float
    steps: int = int(round(PLAN_HORIZON / PLAN_STEP))

    @classmethod
    def design(
        cls,
        A: NDArray,
        B: NDArray,
        K: NDArray,
        vmax: float,
        track: float,
        coast: float,
        braking: float,
        friction: float,
    ) -> CatchPlan:
        """The plan of the LQR ``K`` on the design model ``A``, ``B`` (see the class)."""
        from labcli.linear import expm

        M = np.zeros((5, 5))
        M[:4, :4] = np.asarray(A, dtype=float)
        M[:4, 4] = np.asarray(B, dtype=float).reshape(4)
        step = expm(M * PLAN_STEP)
        return cls(
            np.ascontiguousarray(step[:4, :4]),
            np.ascontiguousarray(step[:4, 4]),
            np.asarray(K, dtype=float).reshape(4).copy(),
            float(vmax),
            float(track),
            float(coast),
            float(braking),
            float(friction),
        )

    def keeps_on_track(self, target: NDArray, start: NDArray) -> NDArray:
        """Whether each catch keeps the cart on the track.

        Parameters
        ----------
        target
            ``(n,)`` where the LQR holds the cart [m].
        start
            ``(n, 4)`` the state at the catch less the target (x - target, xdot, theta,
            thetadot) [SI].

        Returns
        -------
        NDArray
            ``(n,)`` bool.

        Examples
        --------
        A pendulum caught at rest 5 deg from upright, the cart at the centre, and one
        caught rising fast (3 rad/s from 14 deg) with the cart 0.2 m out:

        >>> from labcli.params import load_params
        >>> from labcli.model import linearise
        >>> from labcli.state_feedback import LqrWeights, design_lqr
        >>> plant = load_params().plant
        >>> A, B = linearise(plant)
        >>> K, _ = design_lqr(plant, LqrWeights(q1=3.0, q3=3.0))
        >>> plan = CatchPlan.design(A, B, K, 6.0, 0.34, 0.38, 0.1, 0.0)
        >>> start = np.array([[0.0, 0.0, 0.087, 0.0], [0.0, -0.3, -0.25, 3.0]])
        >>> plan.keeps_on_track(np.array([0.0, 0.2]), start).tolist()
        [True, False]
        """
        target = np.ascontiguousarray(target, dtype=float)
        start = np.ascontiguousarray(start, dtype=float)
        ok = np.zeros(len(target), dtype=bool)
        _kernel(jit.compiled())(
            self.phi,
            self.gamma,
            self.K,
            self.vmax,
            self.steps,
            target,
            start,
            self.track,
            self.coast,
            self.braking,
            self.friction,
            ok,
        )
        return ok
