"""What every figure shares: matplotlib (imported only when a figure is asked for), the
colours of overlaid runs, labels and titles of a run's design, the limit lines, saving.

Plotting is a thin layer over a :class:`~labcli.storage.Run` or a
:class:`~labcli.responses.FrequencyResponse`: it reads signals, metrics and responses and
draws; it computes nothing the analysis does not already hold.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from labcli.storage import Run


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (no window)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: more stored runs than this are drawn as a family in a colour map, with a colour bar
FAMILY = 8


def family(runs: list[Run]) -> tuple[list[Any], str | None, list[float]]:
    """Colours for overlaid runs: one per run; for a family (a sweep, a Monte Carlo) a
    colour map over the setting that varies. Returns the colours, the setting's name
    (None: the run's index) and its values."""
    import matplotlib

    settings = [r.attrs.get("settings") or {} for r in runs]
    key = next(
        (
            k
            for k, v in settings[0].items()
            if isinstance(v, int | float) and not isinstance(v, bool)
        ),
        None,
    )
    values = [float(s.get(key, i)) if key else float(i) for i, s in enumerate(settings)]
    if len(runs) <= FAMILY:
        return [f"C{i % 10}" for i in range(len(runs))], key, values
    lo, hi = min(values), max(values)
    cmap = matplotlib.colormaps["viridis"]
    return [cmap((v - lo) / (hi - lo) if hi > lo else 0.5) for v in values], key, values


#: the units of the settings a family of runs varies (a count, such as a seed, has none)
SETTING_UNITS = {"K": "V/m", "Kp": "V/m", "Kd": "V*s/m", "omega": "rad/s", "amp": "m"}


def colour_bar(fig: Any, ax: Any, key: str | None, values: list[float]) -> None:
    """The colour bar of a family drawn with :func:`family`, labelled with the setting
    it varies and its unit (``K [V/m]``)."""
    import matplotlib

    norm = matplotlib.colors.Normalize(min(values), max(values))
    mappable = matplotlib.cm.ScalarMappable(norm=norm, cmap="viridis")
    fig.set_layout_engine("constrained")  # room for the bar beside every axis
    unit = SETTING_UNITS.get(key or "")
    label = f"{key} [{unit}]" if key and unit else (key or "run")
    fig.colorbar(mappable, ax=ax, label=label)


def design_label(run: Run) -> str:
    """``K = 16.2``: what a run's design is, for a legend (the setting a sweep varies, or
    the lab's title of its design)."""
    settings = run.attrs.get("settings") or {}
    numbers = {k: v for k, v in settings.items() if isinstance(v, int | float)}
    if numbers:
        return ", ".join(f"{k} = {v:g}" for k, v in numbers.items())
    title = design_title(run)
    return title or str(run.attrs.get("label") or stem(run))


def design_title(run: Run) -> str:
    """The design of a run in a few words with units (``K = 16.2 V/m``), as its lab
    titles it; empty when the lab is unknown."""
    from labcli.labs.registry import find_lab

    lab = find_lab(run.lab)
    return lab.title_of(run.attrs.get("design") or {}) if lab is not None else ""


def vmax_of(run: Run) -> float | None:
    """The voltage limit the run was made with [V] (None: not recorded)."""
    vmax = ((run.attrs.get("params") or {}).get("rig") or {}).get("vmax")
    return float(vmax) if isinstance(vmax, int | float) else None


def track_limit_of(run: Run) -> float | None:
    """The software track limit the run was made with [m] (None: not recorded)."""
    limit = ((run.attrs.get("params") or {}).get("rig") or {}).get("track_limit")
    return float(limit) if isinstance(limit, int | float) else None


def voltage_limit(ax: Any, run: Run) -> None:
    """The ±vmax lines on a voltage axis, labelled."""
    vmax = vmax_of(run)
    if vmax is None:
        return
    edge_lines(ax, (vmax, -vmax), f" ±{vmax:g} V", "tab:red")


def edge_lines(ax: Any, levels: Any, label: str, colour: str, lw: float = 0.8) -> None:
    """Dotted horizontal lines at ``levels``, labelled once at the axis' right edge
    (outside the plot, where the layout keeps room for it)."""
    for v in levels:
        ax.axhline(v, color=colour, lw=lw, ls=":")
    ax.text(
        1.0,
        levels[0],
        label,
        transform=ax.get_yaxis_transform(),
        color=colour,
        fontsize=7,
        va="center",
        ha="left",
        clip_on=False,
    )


def fit_voltage_axis(ax: Any, run: Run) -> None:
    """Keep the voltage axis to about ±1.6 vmax when the linear model asks for far more
    (a PD's first instant), and say how much it asks for."""
    import numpy as np

    vmax = vmax_of(run)
    u = run.predicted.get("u")
    if vmax is None or u is None or not len(u):
        return
    peak = float(np.nanmax(np.abs(u)))
    if peak > 1.6 * vmax:
        ax.set_ylim(-1.6 * vmax, 1.6 * vmax)
        ax.text(
            0.01,
            0.95,
            f"the model asks for up to {peak:.3g} V",
            transform=ax.transAxes,
            fontsize=7,
            va="top",
            color="tab:orange",
        )


def lay_out(fig: Any) -> None:
    """Fit the axes and their labels into ``fig`` (tight layout) unless it has a layout
    of its own; no layout engine is left on it, so that saving draws it once, not twice
    (matplotlib draws a figure with an engine once more before saving it)."""
    if fig.get_layout_engine() is None:
        fig.tight_layout()
        fig.set_layout_engine(None)


def new_figure(
    rows: int, height: float, ratios: list[int] | None = None, width: float = 8.0
) -> tuple[Any, Any]:
    """A figure of ``rows`` axes stacked on one time axis, ``width`` by ``height``
    inches (reused in the report: :mod:`labcli.plotting.reuse`)."""
    from labcli.plotting.reuse import figure

    return figure(rows, height, ratios, width)


def subs_of(runs: list[Run]) -> list[Run]:
    """The stored runs of ``runs`` (a multi-run file gives each of its runs)."""
    return [sub for run in runs for sub in (run.runs or [run])]


def is_preview(run: Run) -> bool:
    """True for the prediction of a run that was not made (``--no-run``)."""
    return run.path is None and not run.signals and not run.runs


def stem(run: Run) -> str:
    """The run file's name without its suffix (``not saved`` for a run in memory)."""
    return Path(run.path).stem if run.path else "not saved"


def save(fig: Any, path: str | Path, dpi: int = 110, option: str = "--plot") -> Path:
    """Save ``fig`` to ``path`` whole (written beside it, then renamed over it) and close
    it; ``option`` names the file in a message."""
    from labcli.outputs import write_replacing
    from labcli.plotting.reuse import done_with

    lay_out(fig)
    try:
        write_replacing(Path(path), lambda p: fig.savefig(p, dpi=dpi), option)
    finally:
        done_with(fig)
    return Path(path)
