"""Linear-system utilities: exact discretisation and responses on a fixed grid.

These replace one ``control.step_response`` call per design: the zero-order-hold
discretisation is exact for piecewise-constant inputs (a step is one), and systems of the
same size are stacked along a leading axis so that many designs are simulated at once.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def discretise(A: NDArray, B: NDArray, dt: float) -> tuple[NDArray, NDArray]:
    """Exact zero-order-hold discretisation ``(Phi, Gamma)`` of ``x' = A x + B u``.

    ``A`` is ``(..., n, n)`` and ``B`` is ``(..., n, m)``; leading axes are a batch.
    """
    from scipy.linalg import expm

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = A.shape[-1], B.shape[-1]
    batch = A.shape[:-2]
    M = np.zeros((*batch, n + m, n + m))
    M[..., :n, :n] = A * dt
    M[..., :n, n:] = B * dt
    flat = M.reshape(-1, n + m, n + m)
    E = np.stack([expm(block) for block in flat]).reshape(M.shape)
    return E[..., :n, :n], E[..., :n, n:]


def simulate(A: NDArray, B: NDArray, u: NDArray, dt: float, x0: NDArray | None = None) -> NDArray:
    """States on the grid ``k dt`` for an input held constant over each sample.

    Parameters
    ----------
    A, B
        ``(..., n, n)`` and ``(..., n, m)``.
    u
        Inputs ``(steps, m)`` (the same for the whole batch) or ``(..., steps, m)``.
    dt
        Sample period [s].
    x0
        Initial state ``(..., n)`` (default zero).

    Returns
    -------
    NDArray
        States ``(..., steps, n)``; sample 0 is ``x0``.
    """
    Phi, Gamma = discretise(A, B, dt)
    n = Phi.shape[-1]
    batch = Phi.shape[:-2]
    u = np.asarray(u, dtype=float)
    steps = u.shape[-2]
    x = np.zeros((*batch, n)) if x0 is None else np.broadcast_to(x0, (*batch, n)).astype(float)
    out = np.empty((*batch, steps, n))
    drive = np.einsum("...ij,...kj->...ki", Gamma, u)  # Gamma u_k for every k
    drive = np.broadcast_to(drive, (*batch, steps, n))
    PhiT = np.swapaxes(Phi, -1, -2)
    for k in range(steps):
        out[..., k, :] = x
        x = np.einsum("...j,...jk->...k", x, PhiT) + drive[..., k, :]
    return out


def settle_horizon(poles: NDArray, minimum: float = 2.0, maximum: float = 60.0) -> float:
    """A horizon [s] long enough for a stable system with these poles to settle.

    Twenty time constants of the slowest pole, within ``[minimum, maximum]``.
    """
    real = -np.real(np.asarray(poles))
    real = real[real > 1e-9]
    if len(real) == 0:
        return maximum
    return float(np.clip(20.0 / real.min(), minimum, maximum))
