"""Numbers for people: four significant digits and a unit, "not reached" for None."""

from __future__ import annotations

import math
from typing import Any


def fmt(value: Any, unit: str = "", scale: float = 1.0) -> str:
    """A metric for a table: ``0.4195 s``; None is ``not reached``; large values keep
    their units digits (``43958.8``).

    Examples
    --------
    >>> fmt(0.41946, "s"), fmt(None), fmt(43958.84, "counts/m"), fmt(True)
    ('0.4195 s', 'not reached', '43958.8 counts/m', 'yes')
    """
    if value is None:
        return "not reached"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        if isinstance(value, float) and not math.isfinite(value):
            return "-"
        v = value * scale
        if abs(v) < 1e-9:
            v = 0.0
        if abs(v) >= 1e4:
            text = f"{v:.1f}"
        elif abs(v) >= 1e-3 or v == 0:
            text = f"{v:.4g}"
        else:
            text = f"{v:.3e}"
        return f"{text} {unit}".rstrip()
    return str(value)


def pairs(poles: list[list[float]]) -> str:
    """Poles stored as ``[re, im]`` pairs, as text.

    Examples
    --------
    >>> pairs([[-1.9, 10.0], [-1.9, -10.0], [-4.0, 0.0]])
    '-1.9+10j, -1.9-10j, -4'
    """
    return ", ".join(f"{re:.4g}{im:+.4g}j" if im else f"{re:.4g}" for re, im in poles)


def vector(values: list[float]) -> str:
    """A gain vector, as text: ``[-26.6667, -37.1181]``."""
    return "[" + ", ".join(f"{v:.4f}" for v in values) + "]"


def frequency_rows(
    predicted: list[dict[str, Any]], measured: list[dict[str, Any]]
) -> tuple[list[str], list[list[str]]]:
    """The frequency table's columns and rows, as the terminal and the report print them:
    the model's gain and phase at each frequency beside the run's at the same frequency,
    the fit's residual (sine runs) or the coherence (a chirp), and whether the point is
    compared with the model.

    Examples
    --------
    >>> cols, rows = frequency_rows(
    ...     [{"omega": 2.0, "gain": 0.81, "phase_deg": -92.1}],
    ...     [{"omega": 2.0, "gain": 0.92, "phase_deg": -95.5, "residual": 0.02}],
    ... )
    >>> cols[3], rows[0]
    ('gain run', ['2 rad/s', '0.81', '-92.1 deg', '0.92', '-95.5 deg', '0.02', 'yes'])
    """
    by_omega = {round(float(m["omega"]), 9): m for m in measured if m.get("omega") is not None}
    quality = "coherence" if any("coherence" in m for m in measured) else "residual"
    columns = ["omega", "gain model", "phase model"]
    if measured:
        label = "coherence" if quality == "coherence" else "fit residual"
        columns += ["gain run", "phase run", label, "compared"]
    rows = []
    for p in predicted:
        row = [fmt(p["omega"], "rad/s"), fmt(p["gain"]), fmt(p["phase_deg"], "deg")]
        if measured:
            m = by_omega.get(round(float(p["omega"]), 9))
            if m is None:
                row += ["-", "-", "-", "no point"]
            else:
                row += [fmt(m.get("gain")), fmt(m.get("phase_deg"), "deg"), fmt(m.get(quality))]
                row.append("no" if m.get("excluded") or m.get("gain") is None else "yes")
        rows.append(row)
    return columns, rows
