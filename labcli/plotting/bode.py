"""The Bode figure: a model's frequency response as lines, any number of measured ones as
points (hollow where a point is left out of the comparison), the bandwidth and the peak."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from labcli.plotting.common import lay_out, new_figure

if TYPE_CHECKING:
    from labcli.responses import FrequencyResponse

#: the marker of each measured response, in turn
MARKERS = ("o", "s", "^", "D", "v")


def bode_figure(
    model: FrequencyResponse | None,
    measured: Sequence[FrequencyResponse] = (),
    title: str = "",
    others: Sequence[FrequencyResponse] = (),
    output: str = "X/R",
) -> Any:
    """Gain [dB] and phase [deg] over frequency [rad/s] on a log axis.

    Parameters
    ----------
    model
        The model's response, drawn as a line with its -3 dB bandwidth marked (None:
        measured points alone).
    measured
        Measured responses, each drawn as points in a colour of its own, filled where a
        point counts and hollow where it is left out (the legend says why).
    others
        Further model responses (another design, the fitted rig), drawn dashed.
    output
        What the gain is of, for the axis label (``X/R``, ``X/R1``).
    """
    import numpy as np

    fig, (ax_g, ax_p) = new_figure(2, 6)
    lines = [r for r in (model, *others) if r is not None]
    for i, r in enumerate(lines):
        style = {"color": "tab:orange" if i == 0 else f"C{i + 2}", "lw": 1.4 if i == 0 else 1.1}
        style["ls"] = "-" if i == 0 else "--"
        ax_g.semilogx(r.omega, r.gain_db, label=r.label or "model", **style)
        ax_p.semilogx(r.omega, np.degrees(np.unwrap(np.radians(r.phase_deg))), **style)
    if model is not None:
        bandwidth = model.bandwidth()
        if bandwidth is not None:
            ax_g.axvline(bandwidth, color="tab:orange", lw=0.8, ls=":")
            ax_g.annotate(
                f"bandwidth {bandwidth:.3g} rad/s",
                (bandwidth, float(model.gain_db[0]) - 3.0),
                xytext=(4, 6),
                textcoords="offset points",
                fontsize=8,
                color="tab:orange",
            )
        ax_g.axhline(float(model.gain_db[0]) - 3.0, color="0.6", lw=0.6, ls=":")
    for k, r in enumerate(measured):
        colour = "tab:blue" if k == 0 else f"C{(k + 3) % 10}"
        marker = MARKERS[k % len(MARKERS)]
        found = np.isfinite(r.gain) & np.isfinite(r.phase_deg) & (r.gain > 0)
        phase = r.phase_deg.copy()
        if model is not None and found.any():
            # a measured phase is known modulo 360 deg: put it next to the model's
            ref = np.interp(
                np.log10(r.omega),
                np.log10(model.omega),
                np.degrees(np.unwrap(np.radians(model.phase_deg))),
            )
            phase = phase + 360.0 * np.round((ref - phase) / 360.0)
        for counts in (True, False):
            chosen = found & (r.included if counts else ~r.included)
            if not chosen.any():
                continue
            reasons = sorted({r.excluded[i] for i in np.flatnonzero(chosen) if r.excluded[i]})
            label = (
                r.label or "measured"
                if counts
                else f"{r.label or 'measured'}, left out: " + _short(reasons)
            )
            style = {"mfc": "none"} if not counts else {}
            ax_g.semilogx(
                r.omega[chosen],
                r.gain_db[chosen],
                marker,
                color=colour,
                ls="none",
                label=label,
                **style,
            )
            ax_p.semilogx(r.omega[chosen], phase[chosen], marker, color=colour, ls="none", **style)
    ax_g.set_ylabel(f"gain |{output}| [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("omega [rad/s]")
    if ax_g.get_legend_handles_labels()[0]:
        ax_g.legend(fontsize=8, loc="lower left")
    spans = [r.omega for r in (*lines, *measured) if len(r)]
    if spans:
        low = min(float(w.min()) for w in spans)
        high = max(float(w.max()) for w in spans)
        ax_p.set_xlim(low / 1.2, high * 1.2)
    for ax in (ax_g, ax_p):
        ax.grid(alpha=0.3, which="both")
    if title:
        ax_g.set_title(title, fontsize=10)
    lay_out(fig)
    return fig


def _short(reasons: list[str]) -> str:
    """The reasons points were left out, in a few words for a legend."""
    words = []
    for reason in reasons:
        if "limit" in reason:
            words.append("saturated")
        elif "coherence" in reason:
            words.append("low coherence")
        elif "fit" in reason or "sinusoid" in reason:
            words.append("poor fit")
        else:
            words.append(reason)
    return ", ".join(dict.fromkeys(words)) or "see the analysis"
