"""A run's figure, whichever its lab: the registry's figure of each lab, titled and saved,
and the figures a lab adds for the report."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labcli.plotting.common import design_title, is_preview, lay_out, stem
from labcli.plotting.reuse import done_with

if TYPE_CHECKING:
    from labcli.storage import Run


def extra_figures(run: Run) -> list[Any]:
    """The figures a lab adds to its run's figure in the report (place-poles: Bode)."""
    from labcli.labs.registry import find_lab

    lab = find_lab(run.lab)
    figures = lab.extra_figures(run) if lab is not None else []
    for fig in figures:
        fig.axes[0].set_title(f"{run.lab}: {design_title(run)} ({stem(run)})", fontsize=10)
        lay_out(fig)
    return figures


def plot_runs(runs: list[Run], path: str | Path | None = None) -> Any:
    """Each lab's own figure; several runs (or stored runs) are overlaid. Returns it."""
    from labcli.labs.registry import get_lab

    lab = runs[0].lab
    spec = get_lab(lab, "lab")
    fig = spec.preview_figure(runs) if all(is_preview(r) for r in runs) else spec.figure(runs)
    axes = [a for a in fig.axes if a.get_label() != "<colorbar>"]
    for a in axes:
        a.grid(alpha=0.3)
    if not axes[-1].get_xlabel():
        axes[-1].set_xlabel("t [s]")
    for a in axes:  # the grid on both axes of a log plot
        if a.get_xscale() == "log":
            a.grid(alpha=0.3, which="both")
    names = ", ".join(stem(r) for r in runs[:3]) + (" ..." if len(runs) > 3 else "")
    if all(is_preview(r) for r in runs):
        names = "prediction, nothing run"
    title = design_title(runs[0]) if len(runs) == 1 and not runs[0].runs else ""
    fig.axes[0].set_title(f"{lab}: {title} ({names})" if title else f"{lab}: {names}", fontsize=10)
    lay_out(fig)
    if path is not None:
        from labcli.outputs import write_replacing

        try:
            if isinstance(path, str | os.PathLike):
                # whole or not at all: the figure is drawn beside its name, then renamed
                write_replacing(Path(path), lambda p: fig.savefig(p, dpi=110), "--plot")
            else:  # an open file (a buffer the report reads)
                fig.savefig(path, dpi=110)
        finally:
            done_with(fig)
    return fig


def plot_run(run: Run, path: str | Path | None = None) -> Any:
    """The lab's figure of one run; saved to ``path`` when given. Returns the figure."""
    return plot_runs([run], path)


def plot_file(run_path: str | Path, out: str | Path) -> Path:
    """Read a run file and save its figure to ``out`` (a long run at a bounded
    resolution, :func:`labcli.records.read_view`)."""
    from labcli.records import read_view

    plot_run(read_view(run_path), out)
    return Path(out)
