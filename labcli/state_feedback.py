"""State-feedback design on the linearised pendulum (Labs 6a to 6d): pure functions.

The convention is the course's: u = K (r - x) with state (x, xdot, theta, thetadot), so
the closed loop is A - B K. The linear model comes from :func:`labcli.model.linearise`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from labcli.errors import UsageError


def ctrb(A: NDArray, B: NDArray) -> NDArray:
    """Controllability matrix [B, AB, A^2 B, ...]."""
    cols = [B]
    for _ in range(A.shape[0] - 1):
        cols.append(A @ cols[-1])
    return np.hstack(cols)


def obsv(A: NDArray, C: NDArray) -> NDArray:
    """Observability matrix [C; CA; CA^2; ...]."""
    rows = [C]
    for _ in range(A.shape[0] - 1):
        rows.append(rows[-1] @ A)
    return np.vstack(rows)


def parse_poles(text: str, option: str = "--poles") -> list[complex]:
    """``"-1.9+10j,-1.9-10j"`` -> complex poles (``i`` is accepted for ``j``).

    Examples
    --------
    >>> parse_poles("-1.9+10j,-1.9-10i,-3")
    [(-1.9+10j), (-1.9-10j), (-3+0j)]
    """
    out = []
    for item in (s.strip() for s in str(text).split(",")):
        if not item:
            continue
        try:
            value = complex(item.replace(" ", "").replace("i", "j"))
        except ValueError:
            raise UsageError(
                f"{option}: {item!r} is not a complex number; write e.g. -1.9+10j or -3"
            ) from None
        if not (math.isfinite(value.real) and math.isfinite(value.imag)) or abs(value) > 1e4:
            raise UsageError(
                f"{option}: {item!r} is not a usable pole; give finite poles within "
                "1e4 rad/s of the origin, e.g. -1.9+10j"
            )
        out.append(value)
    if not out:
        raise UsageError(f"{option}: give the poles, e.g. -1.9+10j,-1.9-10j,-1.6+1.3j,-1.6-1.3j")
    return out


def check_poles(
    poles: list[complex], order: int, option: str = "--poles", allow_unstable: bool = False
) -> NDArray:
    """Validate a pole set: ``order`` poles, complex ones in conjugate pairs, stable."""
    if len(poles) != order:
        raise UsageError(
            f"{option}: {len(poles)} poles given, the model has {order} states; give {order}"
        )
    remaining = list(poles)
    while remaining:
        p = remaining.pop(0)
        if abs(p.imag) <= 1e-12:
            continue
        match = next(
            (q for q in remaining if abs(q - p.conjugate()) <= 1e-9 * max(1, abs(p))), None
        )
        if match is None:
            raise UsageError(
                f"{option}: {_fmt(p)} has no conjugate {_fmt(p.conjugate())}; "
                "complex poles come in conjugate pairs"
            )
        remaining.remove(match)
    unstable = [p for p in poles if p.real >= 0]
    if unstable and not allow_unstable:
        raise UsageError(
            f"{option}: {_fmt(unstable[0])} is not in the left half-plane, so the "
            "loop would be unstable; pass --allow-unstable to design it anyway"
        )
    return np.array(poles, dtype=complex)


def _fmt(z: complex) -> str:
    return f"{z.real:g}{z.imag:+g}j" if z.imag else f"{z.real:g}"


def ackermann(A: NDArray, B: NDArray, poles: ArrayLike) -> NDArray:
    """K (1 x n) placing eig(A - B K) at ``poles`` for a single input (Ackermann).

    Repeated poles are allowed. Raises UsageError if (A, B) is not controllable.
    """
    n = A.shape[0]
    W = ctrb(A, B)
    if np.linalg.matrix_rank(W) < n:
        raise UsageError(
            "the model is not controllable from the motor voltage: no K places these poles"
        )
    coeffs = np.real(np.poly(np.asarray(poles)))
    phi = np.zeros_like(A)
    for c in coeffs:  # Horner: phi(A) = A^n + c1 A^(n-1) + ... + cn I
        phi = phi @ A + c * np.eye(n)
    e_n = np.zeros((1, n))
    e_n[0, -1] = 1.0
    return e_n @ np.linalg.solve(W, phi)


def observer_gain(A: NDArray, C: NDArray, poles: ArrayLike) -> tuple[NDArray, str]:
    """L (n x p) placing eig(A - L C) at ``poles``, and the method used.

    With several outputs L is not unique: scipy's ``place_poles`` on the dual system
    (A', C') with the Yang-Tits method picks the L that makes the eigenvectors as
    well-conditioned as it can (robust pole placement).
    """
    from scipy.signal import place_poles

    if np.linalg.matrix_rank(obsv(A, C)) < A.shape[0]:
        raise UsageError("the model is not observable from the measured outputs")
    try:
        res = place_poles(A.T, C.T, np.asarray(poles), method="YT")
    except ValueError as exc:
        raise UsageError(f"--poles: cannot place the observer poles: {exc}") from None
    return res.gain_matrix.T, "scipy.signal.place_poles on (A', C'), Yang-Tits (robust)"


def lqr(A: NDArray, B: NDArray, Q: NDArray, R: NDArray) -> NDArray:
    """Continuous-time LQR gain K = R^-1 B' P (u = -K x, i.e. u = K (r - x))."""
    from scipy.linalg import solve_continuous_are

    P = solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


@dataclass(frozen=True)
class LqrWeights:
    """Normalised weights: Q = diag(q_i / scale_i^2), R = r / us^2 (LABBOOK 6c)."""

    q1: float = 1.0
    q2: float = 0.0
    q3: float = 1.0
    q4: float = 0.0
    r: float = 1.0
    xs: float = 0.3  # m
    vs: float = 1.0  # m/s
    ts: float = 0.05  # rad
    ws: float = 1.0  # rad/s
    us: float = 8.0  # V

    @classmethod
    def from_values(cls, *layers: dict[str, float | None] | None) -> LqrWeights:
        """Weights from dicts of values, later ones overriding earlier ones (None: not
        given), the rest at their defaults; checked."""
        fields = {}
        for layer in layers:
            fields.update(
                {k: v for k, v in (layer or {}).items() if v is not None and k in _WEIGHT_KEYS}
            )
        w = cls(**fields)
        w.check()
        return w

    def check(self) -> None:
        """Weights are non-negative, r and the scales positive."""
        for name in ("q1", "q2", "q3", "q4"):
            if not getattr(self, name) >= 0:
                raise UsageError(
                    f"--{name}: a state weight must be zero or positive, got "
                    f"{getattr(self, name):g}"
                )
        if not self.r > 0:
            raise UsageError(f"--r: the input weight must be positive, got {self.r:g}")
        for name in ("xs", "vs", "ts", "ws", "us"):
            if not getattr(self, name) > 0:
                raise UsageError(f"--{name}: a scale must be positive, got {getattr(self, name):g}")

    @property
    def Q(self) -> NDArray:
        """State weight (4 x 4)."""
        return np.diag(
            [self.q1 / self.xs**2, self.q2 / self.vs**2, self.q3 / self.ts**2, self.q4 / self.ws**2]
        )

    @property
    def R(self) -> NDArray:
        """Input weight (1 x 1)."""
        return np.array([[self.r / self.us**2]])


def initial_response(
    A_cl: NDArray, K: NDArray, x0: ArrayLike, horizon: float, dt: float = 1e-3
) -> tuple[NDArray, NDArray, NDArray]:
    """Free response of x' = A_cl x from ``x0``: times, states (steps, n), u = -K x."""
    from labcli.linear import expm

    steps = int(round(horizon / dt)) + 1
    Phi = expm(A_cl * dt)
    x = np.empty((steps, A_cl.shape[0]))
    x[0] = x0
    for k in range(1, steps):
        x[k] = Phi @ x[k - 1]
    return np.arange(steps) * dt, x, -(x @ K.T)[:, 0]


def convergence_time(t: NDArray, errors: NDArray, fraction: float = 0.02) -> float | None:
    """Time after which every column of ``errors`` stays within ``fraction`` of its
    largest magnitude [s] (None if some error never settles within the record)."""
    worst = 0.0
    for e in np.abs(errors).T:
        peak = e.max()
        if peak == 0:
            continue
        outside = np.flatnonzero(e > fraction * peak)
        if len(outside) and outside[-1] == len(e) - 1:
            return None
        if len(outside):
            worst = max(worst, float(t[outside[-1] + 1]))
    return worst


_WEIGHT_KEYS = tuple(f.name for f in fields(LqrWeights))


def design_place(plant: Any, poles: NDArray) -> tuple[NDArray, dict[str, Any]]:
    """K by Ackermann so that eig(A - B K) = ``poles``, and the design report (JSON-ready)."""
    from labcli.design import complex_pairs
    from labcli.model import linearise, output_matrix

    A, B = linearise(plant)
    K = ackermann(A, B, poles)
    return K, {
        "law": "u = K (r - x)",
        "method": "Ackermann",
        "K": K[0].tolist(),
        "requested_poles": complex_pairs(poles),
        "open_loop_poles": complex_pairs(np.linalg.eigvals(A)),
        "closed_loop_poles": complex_pairs(np.linalg.eigvals(A - B @ K)),
        "ctrb_rank": int(np.linalg.matrix_rank(ctrb(A, B))),
        "obsv_rank": int(np.linalg.matrix_rank(obsv(A, output_matrix()))),
        "A": A.tolist(),
        "B": B[:, 0].tolist(),
    }


def design_lqr(plant: Any, w: LqrWeights) -> tuple[NDArray, dict[str, Any]]:
    """K from the Riccati equation for weights ``w``, and the design report."""
    from dataclasses import asdict

    from labcli.design import complex_pairs
    from labcli.model import linearise

    A, B = linearise(plant)
    K = lqr(A, B, w.Q, w.R)
    poles = np.linalg.eigvals(A - B @ K)
    worst = poles[np.argmax(poles.real)]
    if worst.real > -1e-6:
        raise UsageError(
            f"the weights leave a closed-loop pole at {worst.real:.3g}{worst.imag:+.3g}j, not "
            "asymptotically stable (q1 = 0 weighs no cart position): give q1 and q3 above 0"
        )
    return K, {
        "law": "u = K (r - x), K = R^-1 B' P",
        "weights": asdict(w),
        "Q": w.Q.tolist(),
        "R": w.R.tolist(),
        "K": K[0].tolist(),
        "closed_loop_poles": complex_pairs(np.linalg.eigvals(A - B @ K)),
    }
