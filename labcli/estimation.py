"""Velocity estimation from encoder positions, shared by every backend.

The filtered derivative ``s / (tau s + 1)`` is discretised with the bilinear (Tustin)
transform at the loop's sample period T:

    (2 tau + T) v[k] + (T - 2 tau) v[k-1] = 2 (p[k] - p[k-1])

It starts at rest (v = 0 at the first sample), like the course's Simulink blocks.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


class DerivativeFilter:
    """Filtered numerical derivative of ``n`` signals at once.

    Parameters
    ----------
    tau
        Filter time constant [s] (the derivative is rolled off above 1/tau rad/s).
    dt
        Sample period [s].
    """

    def __init__(self, tau: float, dt: float) -> None:
        if tau <= 0 or dt <= 0:
            raise ValueError("tau and dt must be positive")
        self.tau = tau
        self.dt = dt
        self._a = (dt - 2.0 * tau) / (dt + 2.0 * tau)
        self._b = 2.0 / (dt + 2.0 * tau)
        self._prev: NDArray | None = None
        self._out: NDArray | None = None

    def reset(self) -> None:
        """Forget the past: the next sample starts at rest."""
        self._prev = None

    def update(self, position: NDArray) -> NDArray:
        """Feed one sample of positions; return the velocity estimates."""
        if self._prev is None:
            self._prev = np.array(position, dtype=float)
            self._out = np.zeros_like(self._prev)
            return self._out.copy()
        out = self._b * (position - self._prev) - self._a * self._out
        self._prev = np.array(position, dtype=float)
        self._out = out
        return out

    def update_pair(self, a: NDArray, b: NDArray) -> tuple[NDArray, NDArray]:
        """Two signals of ``n`` rigs at once (cart and pendulum), without stacking them:
        the same filter as :meth:`update` on two independent states."""
        if self._prev is None:
            self._prev = [np.array(a, dtype=float), np.array(b, dtype=float)]
            self._out = [np.zeros_like(self._prev[0]), np.zeros_like(self._prev[1])]
            return self._out[0].copy(), self._out[1].copy()
        pa, pb = self._prev
        oa = self._b * (a - pa) - self._a * self._out[0]
        ob = self._b * (b - pb) - self._a * self._out[1]
        self._prev = [a, b]
        self._out = [oa, ob]
        return oa, ob

    def describe(self) -> dict[str, float | str]:
        """What the filter is, for the run file."""
        return {
            "type": "filtered derivative s/(tau s + 1)",
            "tau": self.tau,
            "discretisation": "Tustin",
        }


def tau_for_phase_lag(lag_deg: float, omega: float) -> float:
    """Time constant giving a phase lag of ``lag_deg`` degrees at ``omega`` rad/s.

    ``c = tan(lag) / omega`` (LABBOOK section 3, swingup).
    """
    return math.tan(math.radians(lag_deg)) / omega
