"""Gain design on the model: pure functions of parameters and options.

Nothing here prints or touches files; the labs call these and the CLI formats them.
The model is the design model of LABBOOK section 1 (no friction or other realism terms).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labcli.analysis import StepMetrics, step_metrics
from labcli.linear import settle_horizon, simulate
from labcli.model import linearise
from labcli.params import Plant

PREDICTION_DT = 1e-3


def complex_pairs(values: NDArray) -> list[list[float]]:
    """Complex numbers as ``[re, im]`` pairs (JSON), sorted by real part then imaginary."""
    vals = sorted(np.asarray(values, dtype=complex), key=lambda z: (round(z.real, 9), z.imag))
    return [[float(z.real), float(z.imag)] for z in vals]


@dataclass(frozen=True)
class ProportionalDesign:
    """The closed loop ``u = K (x_ref - x)`` around the cart alone."""

    K: float
    A: NDArray  # cart-alone model, state (x, xdot)
    B: NDArray

    @property
    def closed_loop(self) -> tuple[NDArray, NDArray]:
        """``(A_cl, B_cl)`` with the reference as input."""
        C = np.array([[1.0, 0.0]])
        return self.A - self.K * self.B @ C, self.K * self.B

    @property
    def poles(self) -> NDArray:
        """Closed-loop poles [1/s]."""
        return np.linalg.eigvals(self.closed_loop[0])

    @property
    def natural_frequency(self) -> float:
        """omega_n = sqrt(K b0) of the second-order loop [rad/s]."""
        return float(np.sqrt(self.K * self.B[1, 0]))

    @property
    def damping_ratio(self) -> float:
        """zeta = a1 / (2 omega_n)."""
        return float(-self.A[1, 1] / (2.0 * self.natural_frequency))

    def to_dict(self) -> dict[str, Any]:
        """JSON form: gain, closed-loop transfer function, poles, zeta, omega_n."""
        b0 = float(self.B[1, 0])
        return {
            "K": self.K,
            "law": "u = K (x_ref - x)",
            "plant_tf": {"num": [b0], "den": [1.0, float(-self.A[1, 1]), 0.0]},
            "closed_loop_tf": {
                "num": [self.K * b0],
                "den": [1.0, float(-self.A[1, 1]), self.K * b0],
            },
            "closed_loop_poles": complex_pairs(self.poles),
            "zeta": self.damping_ratio,
            "omega_n": self.natural_frequency,
        }


def design_proportional(plant: Plant, K: float) -> ProportionalDesign:
    """The proportional position loop on the cart-alone design model."""
    A, B = linearise(plant, pendulum=False)
    return ProportionalDesign(float(K), A, B)


@dataclass(frozen=True)
class StepPrediction:
    """A model step response and its metrics."""

    t: NDArray
    x: NDArray
    u: NDArray
    ref: NDArray
    metrics: StepMetrics


def predict_step(
    design: ProportionalDesign,
    amplitude: float,
    rate: float | None = None,
    duration: float | None = None,
) -> tuple[StepMetrics, StepPrediction]:
    """Predicted step response of the loop.

    The metrics come from a 1 ms grid over a horizon long enough to settle; the returned
    signals lie on the run's own grid (``rate`` [Hz] over ``duration`` [s]) so that they
    can be stored beside the measured ones.
    """
    A_cl, B_cl = design.closed_loop
    horizon = settle_horizon(design.poles)
    steps = int(round(horizon / PREDICTION_DT)) + 1
    states = simulate(A_cl, B_cl, np.full((steps, 1), amplitude), PREDICTION_DT)
    t = np.arange(steps) * PREDICTION_DT
    metrics = step_metrics(t, states[:, 0], reference=amplitude)
    rate = rate or 1.0 / PREDICTION_DT
    duration = duration or horizon
    n = int(round(duration * rate))
    grid = simulate(A_cl, B_cl, np.full((n, 1), amplitude), 1.0 / rate)
    tg = np.arange(n) / rate
    ref = np.full(n, amplitude)
    x = grid[:, 0]
    return metrics, StepPrediction(tg, x, design.K * (ref - x), ref, metrics)
