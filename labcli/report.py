"""A lab report: one self-contained HTML file (figures embedded as PNG data).

Per lab, in the order the runs were made: the design, the table of predicted against
measured metrics that the course put in its reports, and the lab's figure.

The figures are most of the work (about 0.15 s each): they are drawn in worker
processes (each also reads its files' metadata, so drawing starts at once), on figures
reused from run to run (:mod:`labcli.plotting.reuse`), each drawn once and kept as a PNG
of 256 colours; and kept in a cache keyed by the run file's content and the figure code
(``$LABCLI_CACHE``, default ``~/.cache/labcli``), so that a report made again after a
few more runs draws only the new ones.
"""

from __future__ import annotations

import base64
import functools
import html
import io
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from labcli.errors import LabcliError
from labcli.formatting import fmt
from labcli.labs.registry import all_labs, find_lab
from labcli.records import read_view
from labcli.storage import Run, read_run, timing_note

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 60em; margin: 2em auto; color: #222; }
h1 { border-bottom: 2px solid #444; } h2 { margin-top: 2em; border-bottom: 1px solid #aaa; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f0f0f0; } td.name { text-align: left; }
img.figure { max-width: 100%; border: 1px solid #ddd; }
.meta { color: #666; font-size: 0.9em; }
.warn { color: #b00; font-weight: bold; }
"""


def _num(value: Any) -> str:
    return html.escape(fmt(value))


#: a figure is drawn again when this changes (as when the figure code changes)
FIGURE_FORMAT = "report-figure-3"


def cache_folder() -> Path:
    """Where the report keeps the figures it drew: ``$LABCLI_CACHE/figures`` (default
    ``~/.cache/labcli/figures``)."""
    root = os.environ.get("LABCLI_CACHE") or Path.home() / ".cache" / "labcli"
    return Path(root) / "figures"


@functools.cache
def _code_digest() -> str:
    """A digest of the code that draws the figures (the plotting package, the labs and
    the responses): a change to any draws every figure again."""
    import hashlib

    from labcli import labs, plotting, responses

    digest = hashlib.blake2b(FIGURE_FORMAT.encode(), digest_size=16)
    sources = sorted(Path(plotting.__file__).parent.glob("*.py"))
    sources += sorted(Path(labs.__file__).parent.rglob("*.py"))
    sources.append(Path(responses.__file__))
    for source in sources:
        digest.update(source.read_bytes())
    return digest.hexdigest()


def _figure_key(path: Path) -> str:
    import hashlib

    digest = hashlib.blake2b(_code_digest().encode(), digest_size=20)
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def report_task(task: tuple[str, str | None]) -> tuple[Run | str, list[str] | str]:
    """One run file's part of the report, in a worker process: its run without signals
    (or the line saying why it cannot be read) and its figures (the lab's figure and
    those it adds, such as a Bode figure) as base64 PNG, from the cache when they are
    there; a failure to draw is a line ``error: ...``.

    ``task`` is (run file, cache folder or None). The file is read once.
    """
    import json

    path, folder = task
    cached = Path(folder) / f"{_figure_key(Path(path))}.json" if folder is not None else None
    try:
        if cached is not None:
            try:
                return read_run(path, load_signals=False), list(json.loads(cached.read_text()))
            except (OSError, ValueError):
                pass  # not drawn yet (or a damaged entry): draw it
        run = read_view(path)
    except LabcliError as exc:
        return str(exc), []
    try:
        figures = [base64.b64encode(png).decode() for png in _pngs(run)]
    except Exception as exc:
        return _bare(run), f"error: {type(exc).__name__}: {exc}"
    if cached is not None:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            partial = cached.with_suffix(f".{os.getpid()}.part")
            partial.write_text(json.dumps(figures))
            partial.replace(cached)  # whole or not at all, whoever else writes it
        except OSError:
            pass  # no cache (read-only home): the figures are drawn next time again
    return _bare(run), figures


def _bare(run: Run) -> Run:
    """``run`` without its signals and predictions (what the page's tables read), to
    hand back from a worker."""
    import dataclasses

    return dataclasses.replace(
        run,
        signals={},
        predicted={},
        predicted_limited={},
        predicted_rig={},
        runs=[_bare(sub) for sub in run.runs],
        source=None,
    )


#: the resolution of the report's figures [dots per inch]
DPI = 110


def _pngs(run: Run) -> list[bytes]:
    """The lab's figure of ``run`` and the figures it adds (a Bode figure), as PNG, on
    figures reused from run to run (:mod:`labcli.plotting.reuse`)."""
    from labcli.plotting import extra_figures, plot_runs
    from labcli.plotting.reuse import done_with, reusing_figures

    with reusing_figures(DPI):
        figures = [plot_runs([run])]
        try:
            figures += extra_figures(run)
            return [page_png(fig) for fig in figures]
        finally:
            for fig in figures:
                done_with(fig)


def page_png(fig: Any) -> bytes:
    """``fig`` as the page shows it: a PNG of 256 colours (a line figure's antialiased
    edges need no more), drawn once at the figure's own resolution.

    A third of the size of matplotlib's full-colour PNG, and about half its time
    (``savefig`` draws a laid-out figure twice and compresses four channels).
    """
    from PIL import Image

    if fig.dpi != DPI:  # a lab's figure made outside the pool (pyplot's, 100 dpi)
        fig.set_dpi(DPI)
    fig.canvas.draw()
    width, height = fig.canvas.get_width_height(physical=True)
    image = Image.frombuffer("RGBA", (width, height), fig.canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
    buf = io.BytesIO()
    image.convert("RGB").quantize(256, method=Image.Quantize.FASTOCTREE).save(buf, "png")
    return buf.getvalue()


def _died(task: tuple[str, str | None]) -> tuple[None, str]:
    return None, "error: the process drawing it died"


def _img(name: str, figures: list[str] | str) -> str:
    if isinstance(figures, str):
        return f"<p>(no figure: {html.escape(figures.removeprefix('error: '))})</p>"
    return "".join(
        f'<img class="figure" alt="figure of {html.escape(name)}" '
        f'src="data:image/png;base64,{data}">'
        for data in figures
    )


def _design_table(design: dict[str, Any], lab: Any) -> str:
    """The design block as the terminal prints it (its names, in its order)."""
    if lab is not None:
        items = lab.design_items(design)
    else:
        items = [(k, str(v)) for k, v in design.items() if isinstance(v, int | float | str)]
    cell = '<td class="name">{}</td>'
    rows = [
        f"<tr>{cell.format(html.escape(name))}{cell.format(html.escape(value))}</tr>"
        for name, value in items
    ]
    return "<table><tr><th>design</th><th>value</th></tr>" + "".join(rows) + "</table>"


def _metrics_table(
    predicted: dict[str, Any] | None,
    measured: dict[str, Any],
    rows: list[Any],
    lab: str | None = None,
) -> str:
    """The lab's metric table (its labels, units and order, as the terminal prints it),
    then any other scalar with its label and unit; nothing for a run without scalars."""
    from labcli.labs.registry import MetricRow, metric_row

    def scalar(values: dict[str, Any] | None, key: str) -> bool:
        return key in (values or {}) and not isinstance(values[key], dict | list)  # type: ignore[index]

    listed = {r.key for r in rows}
    rows = [r for r in rows if scalar(measured, r.key) or scalar(predicted, r.key)]
    for values in (measured, predicted):
        for k in values or {}:
            if k not in listed and scalar(values, k):
                rows.append(metric_row(k, lab))
                listed.add(k)
    head = (
        "<tr><th>metric</th>"
        + ("<th>predicted (model)</th>" if predicted else "")
        + "<th>measured</th></tr>"
    )

    def cell(values: dict[str, Any] | None, r: MetricRow) -> str:
        if not scalar(values, r.key):
            return "-"
        value = values[r.key]  # type: ignore[index]
        return _num(value * r.scale if isinstance(value, float) else value)

    out = []
    for r in rows:
        name = f"{r.label} [{r.unit}]" if r.unit else r.label
        cells = f'<td class="name">{html.escape(name)}</td>'
        if predicted:
            cells += f"<td>{cell(predicted, r)}</td>"
        cells += f"<td>{cell(measured, r)}</td>"
        out.append(f"<tr>{cells}</tr>")
    if not out:  # a run measured as a frequency response alone: its own table says it
        return ""
    return f"<table>{head}{''.join(out)}</table>"


def _frequency_table(predicted: list[dict[str, Any]], measured: list[dict[str, Any]]) -> str:
    """The frequency table of a sine or chirp run, as the terminal prints it."""
    from labcli.formatting import frequency_rows

    columns, rows = frequency_rows(predicted, measured)
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(v)}</td>" for v in row) + "</tr>" for row in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def write_report(
    files: list[Path],
    out: str | Path,
    jobs: int = 2,
    progress: Callable[[int], None] | None = None,
    cache: Path | None | bool = True,
) -> tuple[Path, list[tuple[str, str]]]:
    """Write the report of ``files``; returns its path and the files skipped (and why).

    Parameters
    ----------
    jobs
        Processes drawing the figures (at most one per CPU).
    progress
        Called with the number of files done, as they are (a progress bar).
    cache
        Where drawn figures are kept: True for :func:`cache_folder`, a folder, or
        False/None to draw every figure.
    """
    from labcli.parallel import map_tasks

    folder = cache_folder() if cache is True else (cache or None)
    # each worker reads a file's metadata beside drawing its figure: the drawing starts
    # at once, not after every file was read here
    tasks = [(str(f), str(folder) if folder else None) for f in files]
    runs: list[Run] = []
    figures: dict[str, list[str] | str] = {}
    skipped: list[tuple[str, str]] = []
    for f, (run, drawn) in zip(
        files, map_tasks(report_task, tasks, jobs, _died, progress), strict=True
    ):
        if run is None:  # its worker died: what is left to read is read here
            try:
                run = read_run(f, load_signals=False)
            except LabcliError as exc:
                run = str(exc)
        if isinstance(run, str):
            skipped.append((str(f), run))
            continue
        runs.append(run)
        figures[str(run.path)] = drawn
    if not runs:
        raise LabcliError("no readable runs to report on")
    runs.sort(key=lambda r: str(r.attrs.get("created", "")))
    present = {r.lab for r in runs}
    labs = [lab.name for lab in all_labs() if lab.name in present]
    labs += sorted(present - set(labs))  # runs of labs this labcli does not know
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>Lab report</title>"
        f"<style>{STYLE}</style></head><body><h1>Lab report</h1>"
        f"<p class='meta'>{len(runs)} run(s), made with labcli</p>"
    ]
    for lab in labs:
        known = find_lab(lab)
        parts.append(f"<h2>{html.escape(known.section if known else lab)}</h2>")
        for r in (r for r in runs if r.lab == lab):
            parts.append(
                f"<h3>{html.escape(Path(r.path).name)}</h3>"
                f"<p class='meta'>{html.escape(str(r.attrs.get('created', '')))} · "
                f"backend {html.escape(str(r.attrs.get('backend', '')))} · "
                f"status {html.escape(r.status)}"
                + (f" ({html.escape(r.reason)})" if r.reason else "")
                + "</p>"
            )
            if timing_note(r.attrs):
                parts.append(f"<p class='warn'>{html.escape(timing_note(r.attrs))}</p>")
            design = r.attrs.get("design") or {}
            parts.append(_design_table(design, known))
            rows = known.rows(design) if known else []
            predicted = r.attrs.get("predicted_metrics") or {}
            parts.append(_metrics_table(predicted, r.metrics, rows, r.lab))
            if r.metrics.get("frequency_response") or predicted.get("frequency_response"):
                parts.append(
                    _frequency_table(
                        predicted.get("frequency_response") or [],
                        r.metrics.get("frequency_response") or [],
                    )
                )
            parts.append(_img(Path(r.path).name, figures[str(r.path)]))
    parts.append("</body></html>")
    from labcli.outputs import write_replacing

    out = Path(out)
    page = "\n".join(parts)
    write_replacing(out, lambda p: p.write_text(page, encoding="utf-8"), "-o")
    return out, skipped
