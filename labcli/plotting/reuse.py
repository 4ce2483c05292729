"""Figures kept and reused across runs: the report draws hundreds of figures of a few
shapes, and a new figure costs its axes, its ticks and the measuring of every label
again (a reused one keeps its renderer, whose text measures matplotlib caches).

Outside :func:`reusing_figures` every figure is new and pyplot's, as before. Inside, a
figure is taken from the pool (emptied back to a new figure's state: no artists, the
default scales, limits, margins and subplot parameters) and given back by
:func:`done_with`. A figure that gained axes (a colour bar) or figure-level artists is
not given back: it is dropped.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

#: free figures by shape (rows, width, height, height ratios, dpi)
_free: dict[tuple[Any, ...], list[Any]] = {}
#: the resolution of the pool's figures [dots per inch] (None: no pool, new figures)
_dpi: float | None = None


@contextmanager
def reusing_figures(dpi: float = 110.0) -> Iterator[None]:
    """Within this, :func:`figure` lends figures from a pool kept for the process, made
    at ``dpi`` [dots per inch]: laid out and drawn at the resolution they are saved at,
    they keep one renderer (and its text measures) from run to run."""
    global _dpi
    before, _dpi = _dpi, float(dpi)
    try:
        yield
    finally:
        _dpi = before


def figure(
    rows: int, height: float, ratios: list[int] | None = None, width: float = 8.0
) -> tuple[Any, Any]:
    """A figure of ``rows`` axes stacked on one shared time axis, ``width`` by ``height``
    inches (the axes as :func:`matplotlib.pyplot.subplots` gives them: one Axes, or an
    array of them): new, or from the pool inside :func:`reusing_figures`."""
    kw = {"gridspec_kw": {"height_ratios": ratios}} if ratios else {}
    if _dpi is None:
        from labcli.plotting.common import pyplot

        return pyplot().subplots(rows, 1, sharex=True, figsize=(width, height), **kw)
    shape = (rows, float(width), float(height), tuple(ratios or ()), _dpi)
    free = _free.setdefault(shape, [])
    if free:
        fig, axes = free.pop()
        _empty(fig)
    else:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(width, height), dpi=_dpi)
        FigureCanvasAgg(fig)
        axes = fig.subplots(rows, 1, sharex=True, **kw)
    # what it was lent as: more axes when given back is a colour bar
    fig._labcli_lent = (shape, axes, list(fig.axes))
    return fig, axes


def done_with(fig: Any) -> None:
    """Give ``fig`` back to the pool (a pooled figure that kept its shape) or close it."""
    lent = getattr(fig, "_labcli_lent", None)
    if lent is None:
        from labcli.plotting.common import pyplot

        pyplot().close(fig)
        return
    del fig._labcli_lent
    shape, axes, had = lent
    if fig.axes == had and not (fig.texts or fig.legends or fig._suptitle):
        _free[shape].append((fig, axes))


def _empty(fig: Any) -> None:
    """Bring a figure drawn before back to the state of a new one (same axes)."""
    import matplotlib as mpl

    rc = mpl.rcParams
    fig.subplots_adjust(
        **{k: rc[f"figure.subplot.{k}"] for k in ("left", "right", "bottom", "top", "hspace")}
    )
    fig.set_layout_engine(None)
    for ax in fig.axes:
        for artist in [
            *ax.lines,
            *ax.texts,
            *ax.collections,
            *ax.patches,
            *ax.images,
            *ax.tables,
            *ax.artists,
        ]:
            artist.remove()
        ax.containers.clear()
        if ax.legend_ is not None:
            ax.legend_.remove()
        for loc in ("left", "center", "right"):
            ax.set_title("", loc=loc)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.set_xscale("linear")  # also the scale's own tick locators and formatters
        ax.set_yscale("linear")
        ax.grid(False, which="both")
        ax.set_xmargin(rc["axes.xmargin"])
        ax.set_ymargin(rc["axes.ymargin"])
        ax.set_prop_cycle(None)
        ax.relim()
        ax.set_xlim(0.0, 1.0)
        ax.set_ylim(0.0, 1.0)
    for ax in fig.axes:  # after every limit is set: a shared axis' limits turn its
        ax.set_autoscale_on(True)  # siblings' autoscaling off
