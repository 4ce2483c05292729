"""Linear-system utilities: exact discretisation and responses on a fixed grid.

These replace one ``control.step_response`` call per design: the zero-order-hold
discretisation is exact for piecewise-constant inputs (a step is one), systems of the same
size are stacked along a leading axis and discretised together, and each discrete system
is run as a recursive filter (a direct-form II transposed IIR filter, compiled by numba
like the simulator's kernel; scipy.signal, whose import alone takes 0.6 s, is not
needed), so that many designs cost little more than one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Higham's degree-13 Pade coefficients and the norm up to which they need no scaling
#: (N. J. Higham, "The scaling and squaring method for the matrix exponential revisited",
#: SIAM J. Matrix Anal. Appl. 26(4), 2005, table 2.3 and algorithm 2.3)
_PADE13 = (
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
)
_THETA13 = 5.371920351148152


def expm(A: NDArray) -> NDArray:
    """The matrix exponential of ``A`` ``(..., n, n)`` (leading axes a batch), by scaling
    and squaring with the degree-13 Pade approximant: scipy.linalg.expm's method, in
    numpy, so that a design need not import scipy (0.15 s).

    Examples
    --------
    >>> import numpy as np
    >>> E = expm(np.array([[0.0, 1.0], [-1.0, 0.0]]))  # a rotation by 1 rad
    >>> bool(np.allclose(E, [[np.cos(1), np.sin(1)], [-np.sin(1), np.cos(1)]]))
    True
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[-1]
    norm = np.abs(A).sum(axis=-2).max(axis=-1)  # the 1-norm of each matrix
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / _THETA13))).astype(int)
    squarings = int(s.max()) if s.size else 0
    A = A / np.exp2(s)[..., None, None]
    b = _PADE13
    eye = np.broadcast_to(np.eye(n), A.shape)
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (
        A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye
    )
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    E = np.linalg.solve(V - U, V + U)
    # each matrix squared as often as it was scaled
    for k in range(squarings):
        more = (s > k)[..., None, None]
        E = np.where(more, E @ E, E)
    return E


def discretise(A: NDArray, B: NDArray, dt: float) -> tuple[NDArray, NDArray]:
    """Exact zero-order-hold discretisation ``(Phi, Gamma)`` of ``x' = A x + B u``.

    ``A`` is ``(..., n, n)`` and ``B`` is ``(..., n, m)``; leading axes are a batch.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = A.shape[-1], B.shape[-1]
    batch = A.shape[:-2]
    M = np.zeros((*batch, n + m, n + m))
    M[..., :n, :n] = A * dt
    M[..., :n, n:] = B * dt
    E = expm(M)
    return E[..., :n, :n], E[..., :n, n:]


def responses(
    A: NDArray,
    B: NDArray,
    C: NDArray,
    D: NDArray,
    u: NDArray,
    dt: float,
    lengths: NDArray | None = None,
) -> NDArray:
    """Outputs of a batch of single-input systems from rest, input held per sample.

    Parameters
    ----------
    A, B, C, D
        ``(batch, n, n)``, ``(batch, n, 1)``, ``(batch, p, n)``, ``(batch, p)``.
    u
        The input on the grid, ``(steps,)``, shared by the batch.
    dt
        Sample period [s].
    lengths
        Samples to compute per system (default all); later samples are left as NaN for
        the caller to fill (e.g. with a settled value).

    Returns
    -------
    NDArray
        ``(batch, p, steps)``: output ``j`` of system ``i`` at ``k dt``.
    """
    Phi, Gamma = discretise(A, B, dt)
    batch = Phi.shape[0]
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    p = C.shape[1]
    u = np.asarray(u, dtype=float)
    lfilter = recursive_filter(batch * p * len(u))
    out = np.full((batch, p, len(u)), np.nan)
    # Each discrete system as a transfer function over det(zI - Phi), then a recursive
    # filter: exact for an input held over each sample.
    for i in range(batch):
        m = len(u) if lengths is None else int(min(lengths[i], len(u)))
        den = np.real(np.poly(Phi[i]))
        for j in range(p):
            num = _numerator(Phi[i], Gamma[i, :, 0], C[i, j], D[i, j], den)
            out[i, j, :m] = lfilter(num, den, u[:m], at_rest(num))
    return out


def _iir(b: NDArray, a: NDArray, x: NDArray, z: NDArray) -> NDArray:
    """``y`` with ``sum_j a[j] y[k-j] = sum_j b[j] x[k-j]`` (``a[0] = 1``,
    ``len(a) == len(b)``): the direct-form II transposed filter, as ``lfilter``, from the
    filter's state ``z`` (``max(len(b) - 1, 1)`` zeros: from rest), which it updates, so
    that a record filtered in pieces is filtered as a whole."""
    n = len(b)
    y = np.empty(len(x))
    for k in range(len(x)):
        xk = x[k]
        yk = b[0] * xk + (z[0] if n > 1 else 0.0)
        for j in range(n - 2):
            z[j] = b[j + 1] * xk + z[j + 1] - a[j + 1] * yk
        if n > 1:
            z[n - 2] = b[n - 1] * xk - a[n - 1] * yk
        y[k] = yk
    return y


def at_rest(b: NDArray) -> NDArray:
    """The state of a filter of numerator ``b`` at rest (for :func:`_iir`)."""
    return np.zeros(max(len(b) - 1, 1))


def thinned_response(
    A: NDArray,
    B: NDArray,
    C: NDArray,
    D: NDArray,
    u_of: Any,
    steps: int,
    dt: float,
    every: int,
    chunk: int = 2**16,
) -> tuple[NDArray, NDArray]:
    """The outputs of one single-input system from rest, input held per sample, computed
    ``chunk`` samples at a time and kept every ``every``-th sample (and the last): a long
    run's prediction in bounded memory, each kept sample the one :func:`responses` gives.

    Parameters
    ----------
    A, B, C, D
        ``(n, n)``, ``(n, 1)``, ``(p, n)``, ``(p,)``.
    u_of
        ``u_of(k)``: the input at the sample indices ``k``.
    steps, dt
        Samples and sample period [s] of the whole record.
    every
        Keep every this many samples.

    Returns
    -------
    tuple
        ``(k, y)``: the kept samples' indices and the outputs there ``(p, kept)``.
    """
    Phi, Gamma = discretise(A, B, dt)
    den = np.real(np.poly(Phi))
    nums = [_numerator(Phi, Gamma[:, 0], C[j], D[j], den) for j in range(C.shape[0])]
    states = [at_rest(num) for num in nums]
    lfilter = recursive_filter(steps * len(nums))
    kept = np.unique(np.append(np.arange(0, steps, every), steps - 1))
    out = np.empty((len(nums), len(kept)))
    for a in range(0, steps, chunk):
        b = min(a + chunk, steps)
        u = np.asarray(u_of(np.arange(a, b)), dtype=float) * np.ones(b - a)
        lo, hi = np.searchsorted(kept, [a, b])
        for j, (num, z) in enumerate(zip(nums, states, strict=True)):
            out[j, lo:hi] = lfilter(num, den, u, z)[kept[lo:hi] - a]
    return kept, out


def recursive_filter(samples: int | None = None):
    """:func:`_iir` compiled (numba, cached on disk); for ``samples`` samples of filtering,
    compiled only when that is worth it or compiling is on already
    (:func:`labcli.jit.use_for`), else interpreted."""
    from labcli import jit

    if jit.start() if samples is None else jit.use_for(samples * jit.FILTER_SAMPLE):
        global _filter
        if _filter is None:
            _filter = jit.njit(_iir)
        return _filter
    return _iir


_filter = None


def _numerator(Phi: NDArray, g: NDArray, c: NDArray, d: float, den: NDArray) -> NDArray:
    """Numerator of c (zI - Phi)^-1 g + d over the denominator ``den`` (Leverrier)."""
    n = len(g)
    num = np.zeros(n + 1)
    num[0] = d
    # (zI - Phi)^-1 = sum_k z^(n-1-k) N_k / det, with N_0 = I, N_k = Phi N_(k-1) + den_k I
    N = np.eye(n)
    for k in range(n):
        num[k + 1] = c @ N @ g + d * den[k + 1]
        N = Phi @ N + den[k + 1] * np.eye(n)
    return num


def settle_horizon(
    poles: NDArray, minimum: float = 2.0, maximum: float = 60.0, time_constants: float = 20.0
) -> float:
    """A horizon [s] long enough for a stable system with these poles to settle.

    ``time_constants`` of the slowest pole (default 20), within ``[minimum, maximum]``.
    """
    real = -np.real(np.asarray(poles))
    real = real[real > 1e-9]
    if len(real) == 0:
        return maximum
    return float(np.clip(time_constants / real.min(), minimum, maximum))
