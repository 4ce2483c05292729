"""Metrics on recorded or predicted signals.

Step metrics follow MATLAB's ``stepinfo`` as the course used it (LABBOOK section 2):
rise time 10-90 %, settling time into a 2 % band, overshoot in percent of the step, peak
and peak time, with two deliberate differences suited to recorded data: the final value
is the mean of the last 10 % of the run (not its last noisy sample), and crossing times
are interpolated linearly between samples, so results do not jump with the sample grid.
A metric that cannot be computed (the response never reaches 90 %, never settles) is
``None``, never an exception.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

STEP_METRICS = (
    "rise_time",
    "settling_time",
    "overshoot",
    "peak",
    "peak_time",
    "final_value",
    "steady_state_error",
)


@dataclass(frozen=True)
class StepMetrics:
    """Step-response metrics in SI units (overshoot in percent)."""

    rise_time: float | None
    settling_time: float | None
    overshoot: float | None
    peak: float | None
    peak_time: float | None
    final_value: float | None
    steady_state_error: float | None

    def to_dict(self) -> dict[str, float | None]:
        """Metrics under their JSON names."""
        return asdict(self)

    def meets(self, tr_max: float | None = None, os_max: float | None = None) -> bool:
        """True if rise time <= tr_max [s] and overshoot <= os_max [%] (inclusive)."""
        if tr_max is not None and (self.rise_time is None or self.rise_time > tr_max):
            return False
        if os_max is not None and (self.overshoot is None or self.overshoot > os_max):
            return False
        return True


def _first_crossing(t: NDArray, s: NDArray, level: float, start: int = 0) -> float | None:
    """Interpolated time when ``s`` first reaches ``level`` at or after index ``start``."""
    above = np.flatnonzero(s[start:] >= level)
    if len(above) == 0:
        return None
    i = start + int(above[0])
    if i == 0 or s[i] == level:
        return float(t[i])
    frac = (level - s[i - 1]) / (s[i] - s[i - 1])
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def step_metrics(
    t: ArrayLike,
    y: ArrayLike,
    reference: float | None = None,
    settling_band: float = 0.02,
    tail: float = 0.10,
    y0: float | None = None,
) -> StepMetrics:
    """Step metrics of a response that starts at ``y0`` and settles near its final value.

    Parameters
    ----------
    t
        Sample times [s]; the step is applied at ``t[0]``.
    y
        Response samples (e.g. cart position [m]).
    reference
        The step's target; the steady-state error is ``reference - final_value``.
    settling_band
        Settling band as a fraction of the step size (default 2 %).
    tail
        Fraction of the run (by time) whose mean is the final value.
    y0
        Initial value (default ``y[0]``).

    Returns
    -------
    StepMetrics
        Times relative to ``t[0]``; ``None`` where a metric is not reached.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(t) < 2 or len(t) != len(y):
        return StepMetrics(None, None, None, None, None, None, None)
    t_rel = t - t[0]
    start = float(y[0]) if y0 is None else float(y0)
    in_tail = t_rel >= (1.0 - tail) * t_rel[-1]
    final = float(np.mean(y[in_tail]))
    sse = None if reference is None else float(reference - final)
    amplitude = final - start
    if not math.isfinite(amplitude) or abs(amplitude) <= 1e-12:
        return StepMetrics(None, None, None, None, None, final, sse)
    sign = 1.0 if amplitude > 0 else -1.0
    s = (y - start) * sign  # rising, from 0 toward |amplitude|
    size = abs(amplitude)
    t10 = _first_crossing(t_rel, s, 0.1 * size)
    rise = None
    if t10 is not None:
        i10 = int(np.searchsorted(t_rel, t10))
        t90 = _first_crossing(t_rel, s, 0.9 * size, max(i10, 0))
        rise = None if t90 is None else t90 - t10
    ipeak = int(np.argmax(s))
    peak = float(y[ipeak])
    peak_time = float(t_rel[ipeak])
    overshoot = max(0.0, (float(s[ipeak]) - size) / size * 100.0)
    err = np.abs(y - final)
    band = settling_band * size
    outside = np.flatnonzero(err > band)
    if len(outside) == 0:
        settling = 0.0
    elif outside[-1] == len(y) - 1:
        settling = None
    else:
        j = int(outside[-1])
        e0, e1 = err[j], err[j + 1]
        frac = (e0 - band) / (e0 - e1) if e0 != e1 else 1.0
        settling = float(t_rel[j] + frac * (t_rel[j + 1] - t_rel[j]))
    return StepMetrics(rise, settling, overshoot, peak, peak_time, final, sse)
