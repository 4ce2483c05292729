"""Gain design on the model: pure functions of parameters and options.

Nothing here prints or touches files; the labs call these and the CLI formats them.
The model is the design model of LABBOOK section 1 (no friction or other realism terms).
Closed loops are :class:`Loop` objects whose matrices may carry a leading batch axis (one
design per row), so that a sweep or a search is one call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from labcli.analysis import STEP_METRICS, StepMetrics, step_metrics_batch
from labcli.linear import responses, settle_horizon
from labcli.model import linearise
from labcli.params import Plant

if TYPE_CHECKING:
    from labcli.responses import FrequencyResponse

PREDICTION_DT = 1e-3


def complex_pairs(values: ArrayLike) -> list[list[float]]:
    """Complex numbers as ``[re, im]`` pairs (JSON), sorted by real part then imaginary."""
    vals = sorted(np.asarray(values, dtype=complex), key=lambda z: (round(z.real, 9), z.imag))
    return [[float(z.real), float(z.imag)] for z in vals]


@dataclass(frozen=True)
class Loop:
    """A closed loop driven by the cart reference r: ``z' = A z + B r``, outputs
    ``[x, u] = C z + D r``. Arrays carry a leading batch axis (designs)."""

    A: NDArray  # (batch, n, n)
    B: NDArray  # (batch, n, 1)
    C: NDArray  # (batch, 2, n): rows x and u
    D: NDArray  # (batch, 2)

    @property
    def poles(self) -> NDArray:
        """Closed-loop poles ``(batch, n)`` [1/s]."""
        return np.linalg.eigvals(self.A)

    @property
    def stable(self) -> NDArray:
        """True for designs whose poles all lie in the open left half-plane."""
        return np.all(self.poles.real < -1e-9, axis=-1)

    def dc_gain(self) -> NDArray:
        """Steady-state x per unit reference ``(batch,)`` (NaN if unstable)."""
        out = np.full(self.A.shape[0], np.nan)
        ok = self.stable
        if ok.any():
            sol = np.linalg.solve(self.A[ok], self.B[ok])
            out[ok] = -np.einsum("bj,bj->b", self.C[ok, 0], sol[..., 0]) + self.D[ok, 0]
        return out

    def outputs(self, reference: NDArray, dt: float, lengths: NDArray | None = None) -> NDArray:
        """``(batch, outputs, steps)``: x (and u) for a reference sampled on the grid."""
        return responses(self.A, self.B, self.C, self.D, reference, dt, lengths)

    def frequency_response(
        self, omega: ArrayLike, label: str = "model", design: int = 0
    ) -> FrequencyResponse:
        """The model's response of x to the reference at ``omega`` [rad/s], for the
        design at index ``design`` of the batch: ``C (j w I - A)^-1 B + D``.

        Examples
        --------
        >>> from labcli.params import load_params
        >>> fr = proportional_loop(load_params().plant, 16.2).frequency_response([0.01, 5.0])
        >>> fr.gain.round(4).tolist(), fr.phase_deg.round(2).tolist()
        ([1.0, 0.7239], [-0.16, -88.42])
        """
        from labcli.responses import FrequencyResponse

        w = np.atleast_1d(np.asarray(omega, dtype=float))
        A, b = self.A[design], self.B[design][:, 0]
        c, d = self.C[design, 0], self.D[design, 0]
        eye = np.eye(len(A))
        resolvent = (1j * w[:, None, None]) * eye - A
        h = np.linalg.solve(resolvent, np.broadcast_to(b, (len(w), len(b)))[..., None])[..., 0]
        h = h @ c + d
        return FrequencyResponse(w, np.abs(h), np.degrees(np.angle(h)), label=label)


def _cart_model(plant: Plant) -> tuple[float, float]:
    """``(a1, b0)`` of the cart-alone model X/V = b0 / (s^2 + a1 s)."""
    A, B = linearise(plant, pendulum=False)
    return float(-A[1, 1]), float(B[1, 0])


def proportional_loop(plant: Plant, K: ArrayLike) -> Loop:
    """``u = K (r - x)`` around the cart alone; ``K`` [V/m] scalar or array."""
    a1, b0 = _cart_model(plant)
    K = np.atleast_1d(np.asarray(K, dtype=float))
    n = len(K)
    A = np.zeros((n, 2, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = -b0 * K
    A[:, 1, 1] = -a1
    B = np.zeros((n, 2, 1))
    B[:, 1, 0] = b0 * K
    C = np.zeros((n, 2, 2))
    C[:, 0, 0] = 1.0
    C[:, 1, 0] = -K
    D = np.zeros((n, 2))
    D[:, 1] = K
    return Loop(A, B, C, D)


def pd_loop(plant: Plant, Kd: ArrayLike, zero: ArrayLike, pole: ArrayLike) -> Loop:
    """``C(s) = Kd (s + a) / (s/p + 1)`` on the error r - x, around the cart alone.

    Realised as ``w' = -p w + e``, ``u = Kd p e + Kd p (a - p) w`` with e = r - x.
    ``Kd`` [V*s/m], ``zero`` a [1/s] and ``pole`` p [1/s] broadcast to one batch.
    """
    a1, b0 = _cart_model(plant)
    Kd, a, p = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in (Kd, zero, pole)))
    n = len(Kd)
    g_e, g_w = Kd * p, Kd * p * (a - p)
    A = np.zeros((n, 3, 3))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = -b0 * g_e
    A[:, 1, 1] = -a1
    A[:, 1, 2] = b0 * g_w
    A[:, 2, 0] = -1.0
    A[:, 2, 2] = -p
    B = np.zeros((n, 3, 1))
    B[:, 1, 0] = b0 * g_e
    B[:, 2, 0] = 1.0
    C = np.zeros((n, 2, 3))
    C[:, 0, 0] = 1.0
    C[:, 1, 0] = -g_e
    C[:, 1, 2] = g_w
    D = np.zeros((n, 2))
    D[:, 1] = g_e
    return Loop(A, B, C, D)


def state_feedback_loop(A: NDArray, B: NDArray, K: NDArray) -> Loop:
    """``u = K (r - z)`` with ``r = (r1, 0, 0, 0)`` around the linear plant ``z' = A z +
    B u`` (the pendulum on the cart): the closed loop from the cart reference r1."""
    K = np.atleast_2d(np.asarray(K, dtype=float))
    n = len(A)
    A_cl = (A - B @ K)[None]
    B_cl = (B[:, :1] * K[0, 0]).reshape(1, n, 1)
    C = np.zeros((1, 2, n))
    C[0, 0, 0] = 1.0
    C[0, 1] = -K[0]
    D = np.array([[0.0, K[0, 0]]])
    return Loop(A_cl, B_cl, C, D)


def step_sweep(loop: Loop, amplitude: float, dt: float = PREDICTION_DT) -> dict[str, NDArray]:
    """Step metrics of every design of ``loop`` (arrays ``(batch,)``; NaN: not reached).

    Each design is simulated on a 1 ms grid until it has settled (twelve time constants
    of its slowest pole, residual below 1e-5 of the step) and then holds the model's exact
    steady state, so all designs share one grid without all paying for the slowest.
    """
    poles = loop.poles
    stable = loop.stable
    out = {name: np.full(len(stable), np.nan) for name in STEP_METRICS}
    if not stable.any():
        return out
    idx = np.flatnonzero(stable)
    horizons = np.array([settle_horizon(poles[i], time_constants=12.0) for i in idx])
    lengths = np.round(horizons / dt).astype(int) + 1
    steps = int(lengths.max())
    t = np.arange(steps) * dt
    sub = Loop(loop.A[idx], loop.B[idx], loop.C[idx, :1], loop.D[idx, :1])
    final = sub.dc_gain() * amplitude
    x = sub.outputs(np.full(steps, amplitude), dt, lengths)[:, 0]
    x = np.where(np.isnan(x), final[:, None], x)
    metrics = step_metrics_batch(t, x, reference=amplitude, final=final, smooth=False)
    del x
    _late_peaks(sub, poles[idx], horizons, amplitude, final, metrics)
    for name in STEP_METRICS:
        out[name][idx] = metrics[name]
    return out


#: how far a late first peak is looked for: this many time constants of the slowest pole
LATE_PEAK_TIME_CONSTANTS = 200.0
LATE_PEAK_POINTS = 4096
_BLOCK = 64


def _late_peaks(
    loop: Loop,
    poles: NDArray,
    horizons: NDArray,
    amplitude: float,
    final: NDArray,
    metrics: dict[str, NDArray],
) -> None:
    """Find first peaks after the simulated horizon, in place.

    A design with a lightly damped slow pair (just under critical damping) peaks once,
    very slightly, long after it has settled to within 1e-5: at about pi / omega_d.
    Its deviation from the final value is propagated exactly (``e(t + h) = e^(A h) e(t)``,
    so the tiny deviation keeps its relative precision) over one and a half periods of
    the slowest oscillation, at most :data:`LATE_PEAK_TIME_CONSTANTS` time constants,
    and a peak larger than the one found on the fine grid replaces it.
    """
    from labcli.linear import expm

    sigma = np.array([-np.max(p.real) for p in poles])
    omega_d = np.array(
        [np.min(np.abs(p.imag[np.abs(p.imag) > 1e-9]), initial=np.inf) for p in poles]
    )
    reach = np.minimum(1.5 * 2 * np.pi / omega_d, LATE_PEAK_TIME_CONSTANTS / sigma)
    late = np.flatnonzero(np.isfinite(reach) & (reach > horizons))
    if len(late) == 0:
        return
    h = reach[late] / LATE_PEAK_POINTS
    A, B, Cx = loop.A[late], loop.B[late], loop.C[late, 0]
    Phi = expm(A * h[:, None, None])
    e = np.linalg.solve(A, B * amplitude)[..., 0]  # z(0) - z_final, as z(0) = 0
    size = np.abs(final[late])
    direction = np.sign(final[late])
    # x - x_final at steps k = 1 .. LATE_PEAK_POINTS, a block of BLOCK steps at a time:
    # rows[:, j] = Cx Phi^(j+1), then e advances by Phi^BLOCK
    rows = np.empty((len(late), _BLOCK, A.shape[-1]))
    row, power = Cx, np.broadcast_to(np.eye(A.shape[-1]), A.shape).copy()
    for j in range(_BLOCK):
        row = np.einsum("bi,bij->bj", row, Phi)
        rows[:, j] = row
        power = power @ Phi
    deviation = np.empty((len(late), LATE_PEAK_POINTS))
    for start in range(0, LATE_PEAK_POINTS, _BLOCK):
        deviation[:, start : start + _BLOCK] = np.einsum("bjn,bn->bj", rows, e)
        e = np.einsum("bij,bj->bi", power, e)
    beyond = direction[:, None] * deviation / size[:, None]
    best_k = np.argmax(beyond, axis=1) + 1
    best = beyond[np.arange(len(late)), best_k - 1]
    for j, i in enumerate(late):
        if best[j] > 0 and best[j] * 100.0 > metrics["overshoot"][i]:
            metrics["overshoot"][i] = best[j] * 100.0
            extreme = final[i] + direction[j] * best[j] * size[j]
            metrics["peak"][i] = max(metrics["peak"][i], abs(extreme))  # MATLAB's |y| peak
            if metrics["peak"][i] == abs(extreme):
                metrics["peak_time"][i] = best_k[j] * h[j]
            if direction[j] > 0:
                metrics["settling_max"][i] = max(metrics["settling_max"][i], extreme)
            else:
                metrics["settling_min"][i] = min(metrics["settling_min"][i], extreme)


def metrics_row(sweep: dict[str, NDArray], i: int) -> StepMetrics:
    """Design ``i`` of a sweep as :class:`StepMetrics` (None where not reached)."""
    vals: dict = {k: (None if not np.isfinite(v[i]) else float(v[i])) for k, v in sweep.items()}
    if vals.get("settled") is not None:
        vals["settled"] = bool(vals["settled"])
    return StepMetrics(**vals)


@dataclass(frozen=True)
class Prediction:
    """The model's response on the run's own grid: what ``/predicted`` stores."""

    t: NDArray
    x: NDArray
    u: NDArray
    ref: NDArray

    def signals(self) -> dict[str, NDArray]:
        """The ``/predicted`` datasets."""
        return {"t": self.t, "x": self.x, "u": self.u, "ref": self.ref}


def predict(loop: Loop, reference: Any, rate: float, duration: float) -> Prediction:
    """Response of design 0 of ``loop`` to ``reference`` on the grid ``k / rate``; of a
    long run (:func:`labcli.records.is_long`), computed in chunks and kept at a bounded
    resolution (every k-th sample, at most :data:`labcli.records.VIEW_SAMPLES`)."""
    from labcli.records import is_long, stride

    n = int(round(duration * rate))
    if is_long(n):
        from labcli.linear import thinned_response

        def values(k: NDArray) -> NDArray:
            return reference.values(k / rate)

        kept, y = thinned_response(
            loop.A[0], loop.B[0], loop.C[0], loop.D[0], values, n, 1.0 / rate, stride(n)
        )
        t = kept / rate
        return Prediction(t, y[0], y[1], np.asarray(values(kept), dtype=float) * np.ones(len(t)))
    t = np.arange(n) / rate
    ref = np.asarray(reference.values(t), dtype=float) * np.ones(n)
    first = Loop(loop.A[:1], loop.B[:1], loop.C[:1], loop.D[:1])
    y = first.outputs(ref, 1.0 / rate)[0]
    return Prediction(t, y[0], y[1], ref)


@dataclass(frozen=True)
class SearchResult:
    """The best grid gain meeting both limits, and the gains meeting each alone."""

    best: float | None
    feasible: bool
    bounds: dict[str, list[float] | None]
    both: list[float] | None = None  # the interval of grid values meeting both limits
    #: the grid values whose record did not settle (its own reason, not a failed limit)
    unsettled: list[float] | None = None


def _interval(grid: NDArray, ok: NDArray) -> list[float] | None:
    return [float(grid[ok].min()), float(grid[ok].max())] if ok.any() else None


def search_grid(
    grid: NDArray, sweep: dict[str, NDArray], tr_max: float | None, os_max: float | None
) -> SearchResult:
    """Largest grid value meeting rise time <= tr_max [s] and overshoot <= os_max [%].

    Limits are inclusive; a metric that is not reached fails its limit. Each bound
    counts its own limit only; the values whose record did not settle (``settled`` 0 in
    ``sweep``) are listed apart (``unsettled``).
    """
    grid = np.asarray(grid, dtype=float)
    tr, os_ = sweep["rise_time"], sweep["overshoot"]
    ok_tr = np.isfinite(tr) & (tr <= tr_max) if tr_max is not None else np.isfinite(tr)
    ok_os = np.isfinite(os_) & (os_ <= os_max) if os_max is not None else np.isfinite(os_)
    both = ok_tr & ok_os
    best = float(grid[both].max()) if both.any() else None
    settled = sweep.get("settled")
    unsettled = _interval(grid, settled == 0) if settled is not None else None
    return SearchResult(
        best,
        bool(both.any()),
        {"rise_time": _interval(grid, ok_tr), "overshoot": _interval(grid, ok_os)},
        _interval(grid, both),
        unsettled,
    )


def second_order_bounds(os_max: float | None, tr_max: float | None) -> dict[str, float | None]:
    """zeta and omega_n implied by the limits (LABBOOK section 2).

    Overshoot Mp = exp(-pi zeta / sqrt(1 - zeta^2)) gives zeta_min; the rise-time
    approximation omega_n tr = 1.76 zeta^3 - 0.417 zeta^2 + 1.039 zeta + 1 at zeta_min
    gives omega_n_min [rad/s]. ``os_max`` in percent, ``tr_max`` in s.
    """
    zeta = None
    if os_max is not None and 0 < os_max < 100:
        lm = math.log(os_max / 100.0)
        zeta = -lm / math.sqrt(math.pi**2 + lm**2)
    elif os_max is not None and os_max <= 0:
        zeta = 1.0
    wn = None
    if tr_max is not None and tr_max > 0:
        z = zeta if zeta is not None else 0.5
        wn = (1.76 * z**3 - 0.417 * z**2 + 1.039 * z + 1.0) / tr_max
    return {"zeta_min": zeta, "omega_n_min": wn}


def proportional_design(plant: Plant, K: float) -> dict[str, Any]:
    """JSON description of the proportional loop: gain, transfer functions, poles."""
    a1, b0 = _cart_model(plant)
    wn = math.sqrt(K * b0)
    return {
        "K": K,
        "law": "u = K (x_ref - x)",
        "plant_tf": {"num": [b0], "den": [1.0, a1, 0.0]},
        "closed_loop_tf": {"num": [K * b0], "den": [1.0, a1, K * b0]},
        "closed_loop_poles": complex_pairs(proportional_loop(plant, K).poles[0]),
        "zeta": a1 / (2.0 * wn),
        "omega_n": wn,
    }


def pd_design(plant: Plant, Kd: float, zero: float, pole: float) -> dict[str, Any]:
    """JSON description of the PD loop: gains, controller, closed-loop poles."""
    loop = pd_loop(plant, Kd, zero, pole)
    return {
        "Kd": Kd,
        "zero": zero,
        "pole": pole,
        "Kp": Kd * zero,
        "law": "C(s) = Kd (s + a) / (s/p + 1)",
        "closed_loop_poles": complex_pairs(loop.poles[0]),
    }
