"""The robust search's figure: P(meet) of each candidate against its gain, with its 95 %
interval as a band, one line per zero of a PD search (``design.robust``)."""

from __future__ import annotations

from typing import Any

#: the setting a candidate's P is drawn against, with its axis label
AXES = (("K", "K [V/m]"), ("Kd", "Kd [V s/m]"))


def odds_figure(robust: dict[str, Any], title: str = "") -> Any:
    """P of meeting every limit against the design's gain (``robust["candidates"]``),
    each point with the interval of the rigs it ran on (a candidate the race left early
    has a wide one), the chosen design marked."""
    import numpy as np

    from labcli.plotting.common import new_figure

    candidates = robust["candidates"]
    key, label = next(((k, lab) for k, lab in AXES if candidates and k in candidates[0]), AXES[0])
    fig, ax = new_figure(1, 4.0)
    groups: dict[Any, list[dict[str, Any]]] = {}
    for c in candidates:
        groups.setdefault(c.get("zero"), []).append(c)
    for zero, members in groups.items():
        members = sorted(members, key=lambda c: c[key])
        x = np.array([c[key] for c in members])
        p = np.array([c["p_meet"] for c in members])
        low = np.array([c["p_low"] for c in members])
        high = np.array([c["p_high"] for c in members])
        name = "P(meet)" if zero is None else f"zero {zero:g} 1/s"
        (line,) = ax.plot(x, p, marker="o", markersize=3, label=name)
        ax.fill_between(x, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    best = robust.get("best")
    if best is not None:
        ax.plot([best[key]], [best["p_meet"]], "k*", markersize=12, label="chosen")
    spec = robust.get("specs") or {}
    limits = ", ".join(
        text
        for text, value in (
            (f"tr <= {spec.get('tr_max'):g} s" if spec.get("tr_max") is not None else "", 1),
            (f"Mp <= {spec.get('os_max'):g} %" if spec.get("os_max") is not None else "", 1),
        )
        if text
    )
    ax.set_xlabel(label)
    ax.set_ylabel("P(meet), 95 % interval")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(
        title or f"P of meeting {limits or 'the limits'} on {robust['rigs']} rigs drawn",
        fontsize=10,
    )
    return fig
