"""Figures reused across runs (labcli.plotting.reuse): a figure drawn on a reused one is
the figure a new one gives, pixel for pixel; one that changed shape is not reused."""

from __future__ import annotations

import io

import pytest

from labcli.plotting import reuse
from labcli.records import read_view
from labcli.report import _pngs, page_png


@pytest.fixture
def empty_pool(monkeypatch):
    """A pool of its own for the test (the process' pool is left as it was)."""
    monkeypatch.setattr(reuse, "_free", {})
    return reuse._free


def _lent(monkeypatch) -> list:
    """Every figure the pool lends from now on, in order."""
    lent = []
    figure = reuse.figure

    def spy(*args, **kwargs):
        fig, axes = figure(*args, **kwargs)
        lent.append(fig)
        return fig, axes

    monkeypatch.setattr(reuse, "figure", spy)
    return lent


def test_every_labs_figure_on_a_reused_figure_is_the_new_figures_pixel_for_pixel(
    lab_runs, empty_pool, monkeypatch
):
    runs = [read_view(p) for p in lab_runs]
    new = []
    for run in runs:  # each on a new figure: the pool emptied before each
        empty_pool.clear()
        new.append(_pngs(run))
    lent = _lent(monkeypatch)
    empty_pool.clear()
    for run in runs:  # every figure drawn first, so that the second pass reuses them
        _pngs(run)
    first = list(lent)
    again = [_pngs(run) for run in reversed(runs)][::-1]
    reused = lent[len(first) :]
    assert any(fig in first for fig in reused)  # the second pass did reuse figures
    for path, a, b in zip(lab_runs, new, again, strict=True):
        assert a == b, f"{path.name}: the reused figure differs from a new one"


def test_a_figure_that_gained_axes_is_not_given_back(empty_pool):
    import numpy as np

    with reuse.reusing_figures():
        fig, ax = reuse.figure(1, 4)
        image = ax.imshow(np.eye(3))
        fig.colorbar(image, ax=ax)
        reuse.done_with(fig)
        assert all(not free for free in empty_pool.values())
        fig, axes = reuse.figure(2, 6, [3, 1])
        reuse.done_with(fig)
        again, _ = reuse.figure(2, 6, [3, 1])
        assert again is fig  # the same shape, given back: lent again


def test_outside_the_pool_a_figure_is_pyplots_and_closed_when_done(empty_pool):
    import matplotlib.pyplot as plt

    fig, _ = reuse.figure(2, 6)
    assert plt.fignum_exists(fig.number)
    reuse.done_with(fig)
    assert not plt.fignum_exists(fig.number)
    assert empty_pool == {}


def test_the_page_figure_is_a_256_colour_png_at_the_report_resolution(lab_runs, empty_pool):
    from PIL import Image

    from labcli.plotting import plot_runs

    with reuse.reusing_figures(110):
        fig = plot_runs([read_view(lab_runs[0])])
        png = page_png(fig)
        reuse.done_with(fig)
    image = Image.open(io.BytesIO(png))
    assert image.format == "PNG" and image.mode == "P"
    assert image.size == (8 * 110, 6 * 110)  # the step figure: 8 by 6 inches


def test_a_labs_own_pyplot_figure_is_drawn_at_the_report_resolution_too(empty_pool):
    from PIL import Image

    fig, ax = reuse.figure(1, 4)  # outside the pool: pyplot's, at its 100 dpi
    ax.plot([0, 1], [0, 1])
    image = Image.open(io.BytesIO(page_png(fig)))
    reuse.done_with(fig)
    assert image.size == (8 * 110, 4 * 110)
