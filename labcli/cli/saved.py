"""Commands on saved runs: ``analyze``, ``runs``, ``plot``, ``export``, ``import``,
``report``."""

from __future__ import annotations

import glob
import json
import re
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import typer

from labcli.cli.options import (
    force_option,
    jobs_option,
    json_option,
    os_max_option,
    percent,
    tr_max_option,
)
from labcli.errors import LabcliError, UsageError


def expand_paths(paths: list[str]) -> list[Path]:
    """Files, folders (searched recursively for .h5) and globs, in a stable order."""
    out: list[Path] = []
    for text in paths:
        if not text.strip():
            raise UsageError(
                "PATH: an empty name names no file (it is not the current folder); give a "
                "run file, a folder (e.g. .) or a pattern"
            )
        p = Path(text)
        if any(ch in text for ch in "*?["):
            matches = sorted(glob.glob(text, recursive=True))
            if not matches:
                raise UsageError(f"{text}: the pattern matches no file")
            out.extend(Path(m) for m in matches if not Path(m).is_dir())
        elif p.is_dir():
            found = sorted(p.rglob("*.h5"))
            if not found:
                raise UsageError(f"{text}: no run files (*.h5) in this folder")
            out.extend(found)
        elif p.exists():
            out.append(p)
        else:
            raise UsageError(f"{text}: no such file or folder")
    seen: set[Path] = set()
    return [p for p in out if not (p in seen or seen.add(p))]


def parse_yfinal(text: str | None) -> float | str | None:
    """``--yfinal``: None, ``"reference"`` (typed ``ref`` or ``reference``), ``"last"``
    (the last sample, MATLAB's ``stepinfo(y, t)``) or a position [m]."""
    from labcli import units

    if text is None:
        return None
    if text.strip().lower() in ("ref", "reference"):
        return "reference"
    if text.strip().lower() == "last":
        return "last"
    try:
        return units.parse_quantity(text, units.LENGTH)
    except UsageError as exc:
        raise UsageError(
            f"--yfinal: {exc}; or 'ref' for the run's reference step, 'last' for its last sample"
        ) from None


def parse_yinit(text: str | None) -> float | None:
    """``--yinit``: None (typed ``first``: the record's first sample) or a position [m]."""
    from labcli import units

    if text is None or text.strip().lower() == "first":
        return None
    try:
        return units.parse_quantity(text, units.LENGTH)
    except UsageError as exc:
        raise UsageError(f"--yinit: {exc}; or 'first' for the record's first sample") from None


def _work(args: tuple[str, Any, bool]) -> list[Any]:
    from labcli.reanalysis import analyse_file

    path, limits, per_run = args
    return analyse_file(path, limits, per_run)


def _scalar_items(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in metrics.items() if v is None or isinstance(v, int | float | str)}


def analyze(
    paths: Annotated[
        list[str],
        typer.Argument(
            metavar="PATH...", help="Run files, folders (searched recursively) or globs."
        ),
    ],
    os_max: os_max_option("Adds a pass/fail column.") = None,
    tr_max: tr_max_option("Adds a pass/fail column.") = None,
    settling_band: Annotated[
        float, typer.Option(parser=percent(), metavar="PERCENT", help="Settling band.")
    ] = 2.0,
    yfinal: Annotated[
        str | None,
        typer.Option(
            metavar="ref|last|VALUE",
            help="Final value step metrics are measured against, as MATLAB's "
            "stepinfo(y, t, yfinal): 'ref' (the run's reference step), 'last' (its last "
            "sample, as stepinfo(y, t) with none) or a position (0.15m). Default: the mean "
            "of the last 10 % of the run, if it settled.",
        ),
    ] = None,
    yinit: Annotated[
        str | None,
        typer.Option(
            metavar="first|VALUE",
            help="Value before the step, step metrics are measured from, as MATLAB's "
            "stepinfo(y, t, yfinal, yinit): 'first' (the record's first sample, the "
            "default) or a position (0m; MATLAB's own default is 0).",
        ),
    ] = None,
    per_run: Annotated[
        bool, typer.Option("--per-run", help="One row per stored run of multi-run files.")
    ] = False,
    csv: Annotated[
        Path | None,
        typer.Option(metavar="FILE", help="Also write the rows of good files as CSV."),
    ] = None,
    json_out: json_option("a JSON list, one object per row") = False,
    jobs: Annotated[int, typer.Option(metavar="N", help="Parallel processes.")] = 1,
    force: force_option("the CSV file") = False,
) -> None:
    """Re-analyse saved runs: each lab's metrics recomputed from the stored signals.

    A file that is not a run, is truncated or is of a newer format is listed with its
    reason while the others are still analysed; the exit status is 1 if any failed.

    Examples:

      labcli analyze runs/

      labcli analyze 'runs/**/*step-p*.h5' --os-max 5% --tr-max 0.2s --csv lab4.csv

      labcli analyze runs/ --jobs 2 --json

      labcli analyze imported.h5 --yfinal ref --yinit 0m
    """
    from labcli.reanalysis import Limits, finite, headline

    if jobs < 1:
        raise UsageError(f"--jobs: at least one process, got {jobs}")
    # more processes than CPUs only compete: --jobs is capped at the CPU count
    from labcli.labs.kit.step import check_limits

    check_limits(os_max, tr_max)
    if not 0 < settling_band < 100:
        raise UsageError(f"--settling-band: a band in (0, 100) %, got {settling_band:g} %")
    files = expand_paths(paths)
    if csv is not None:
        from labcli.outputs import check_distinct, check_output

        check_distinct([("--csv", csv)], [("run", f) for f in files])
        check_output(csv, "--csv", force)
    limits = Limits(os_max, tr_max, settling_band / 100.0, parse_yfinal(yfinal), parse_yinit(yinit))
    tasks = [(str(f), limits, per_run) for f in files]
    rows = _run_tasks(tasks, jobs, show=len(files) > 5 and not json_out)
    bad = [r for r in rows if r.error]
    if json_out:
        typer.echo(json.dumps([_clean(r.to_json(), finite) for r in rows], indent=2))
    else:
        _print_rows(rows, limits, headline)
    if csv is not None:
        _write_csv(csv, [r for r in rows if not r.error], finite)
    failed_files = len({r.path for r in bad})
    summary = f"analysed {len(files) - failed_files} file(s), {failed_files} failed"
    typer.echo(summary, err=json_out)
    if bad:
        raise typer.Exit(1)


def runs(
    folder: Annotated[Path, typer.Argument(help="Folder of runs.")] = Path("runs"),
    lab: Annotated[str | None, typer.Option(help="Only this lab.")] = None,
    since: Annotated[
        str | None,
        typer.Option(metavar="DATE", help="Only runs made on or after this date (YYYY-MM-DD)."),
    ] = None,
    json_out: json_option() = False,
) -> None:
    """List saved runs: date, lab, backend, main settings, status, headline metric.

    Example: labcli runs runs/ --lab step-p --since 2026-12-01
    """
    from labcli.labs.registry import get_lab
    from labcli.reanalysis import list_runs

    if lab is not None:
        get_lab(lab)
    cutoff = None
    if since is not None:
        try:
            cutoff = datetime.fromisoformat(since).replace(tzinfo=UTC)
        except ValueError:
            raise UsageError(f"--since: {since!r} is not a date; write YYYY-MM-DD") from None
    if not folder.is_dir():
        raise UsageError(f"{folder}: no such folder")
    from labcli.experiment import jsonable

    items = list_runs(folder, lab, cutoff)
    broken = sum("error" in it for it in items)
    if json_out:
        typer.echo(json.dumps(jsonable(items), indent=2))
        if broken:
            raise typer.Exit(1)
        return
    _print_runs(items, folder)
    if broken:
        raise typer.Exit(1)


def plot(
    runs: Annotated[list[Path], typer.Argument(metavar="RUN...", help="Run files.")],
    out: Annotated[
        Path | None,
        typer.Option("-o", "--out", metavar="FILE", help="Figure file (.png, .svg or .pdf)."),
    ] = None,
    force: force_option("the figure") = False,
) -> None:
    """Draw each lab's figure of a run; several runs are overlaid.

    Without -o the figure is saved next to the (first) run as RUN.png.

    Example: labcli plot runs/a.h5 runs/b.h5 -o compare.png
    """
    from labcli.cli.options import check_figure_path
    from labcli.outputs import check_distinct, check_output
    from labcli.plotting import plot_runs

    target = out or runs[0].with_suffix(".png")
    check_figure_path(target, "-o")
    check_distinct([("-o", target)], [("run", r) for r in runs])
    check_output(target, "-o", force)
    loaded, failed = _read_all(runs)
    if not loaded:
        raise failed[0]
    for exc in failed:
        typer.echo(f"labcli: error: {exc}", err=True)
    plot_runs(loaded, target)
    typer.echo(f"figure saved to {target}")
    if failed:
        raise typer.Exit(1)


def export(
    run: Annotated[Path, typer.Argument(metavar="RUN", help="A run file.")],
    csv: Annotated[
        Path | None,
        typer.Option(
            metavar="FOLDER",
            help="Write CSV files (one per stored run) with a header of names and units.",
        ),
    ] = None,
    mat: Annotated[
        Path | None,
        typer.Option(
            metavar="FILE",
            help="Write a MATLAB .mat file: one variable per signal, plus the metadata.",
        ),
    ] = None,
    force: force_option("the files") = False,
) -> None:
    """Export a run for MATLAB, a spreadsheet or pandas.

    Examples:

      labcli export runs/a.h5 --csv exported/

      labcli export runs/a.h5 --mat a.mat
    """
    from labcli.exchange import export_csv, export_mat
    from labcli.outputs import check_distinct, check_output
    from labcli.storage import read_run

    if csv is None and mat is None:
        raise UsageError("give --csv FOLDER or --mat FILE (or both)")
    check_distinct([("--mat", mat)], [("run", run)])
    if csv is not None:
        check_output(csv, "--csv", folder=True)
    if mat is not None:
        check_output(mat, "--mat", force)
    r = read_run(run)
    if csv is not None:
        for f in export_csv(r, csv, force):
            typer.echo(f"wrote {f}")
    if mat is not None:
        typer.echo(f"wrote {export_mat(r, mat)}")


def import_(
    files: Annotated[
        list[Path],
        typer.Argument(
            metavar="FILE...",
            help="CSV or MATLAB .mat files with time and signal columns.",
        ),
    ],
    lab: Annotated[str, typer.Option(help="The lab the recording belongs to.")],
    columns: Annotated[
        str | None,
        typer.Option(
            metavar="NAMES",
            help="Names of the file's columns in order, e.g. t,x,ref (default: the header).",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            metavar="RUN.h5",
            help="Run file to write, for one FILE. (default: each next to its FILE)",
        ),
    ] = None,
    mapping: Annotated[
        str | None,
        typer.Option(
            "--map",
            metavar="NAME=VAR,...",
            help="Which variable, label or column each signal is, e.g. x=cart_pos,"
            "theta=pend or x=simout[0].",
        ),
    ] = None,
    force: force_option("the run file") = False,
) -> None:
    """Bring a response recorded elsewhere (a CSV, or MATLAB: Simulink's or QUARC's
    To Workspace variables) in as a run.

    Columns are named by the CSV header (a unit in brackets, "t [s]", is allowed) or by
    --columns; a time column t is required, x (cart position, m) and ref are used
    by the step analysis. From a .mat file: each Structure With Time variable (its
    time and signals.values; a signal whose signals.label names it, x or <x, ref> for a
    Mux, needs no --map), plain vectors by their names (the time as t, time or tout),
    or an N-by-k array whose columns --columns names; --map says which variable, label
    or column (simout[0]) each signal is.

    Examples:

      labcli import old/k16.csv --lab step-p --columns t,x,ref

      labcli import simout.mat --lab step-p --map x=cart_pos,ref=setpoint

      labcli import simout.mat --lab step-p --map x=simout[0],ref=simout[1]

      labcli import old/*.csv --lab step-p      (each to a run file beside it)
    """
    from labcli.cli.live import progress_bar
    from labcli.cli.output import fmt
    from labcli.exchange import import_file, parse_map
    from labcli.labs.registry import get_lab, ordered_metrics
    from labcli.outputs import check_distinct, check_output

    get_lab(lab)
    if out is not None and len(files) > 1:
        raise UsageError(
            f"--out names one run file, and {len(files)} files were given: give one "
            "FILE, or leave --out out to write each run beside its file"
        )
    for file in files:
        if not file.is_file():
            raise UsageError(f"{file}: no such file")
    # every target is checked before anything is written
    targets = [out or f.with_suffix(".h5") for f in files]
    check_distinct(
        [
            ("--out" if out is not None else f"the run file of {f}", t)
            for f, t in zip(files, targets, strict=True)
        ],
        [("file", f) for f in files],
    )
    targets = [check_output(t, "--out", force) for t in targets]
    names = columns.split(",") if columns else None
    signals = parse_map(mapping)
    if len(files) == 1:
        path, metrics = import_file(files[0], lab, names, targets[0], force, signals)
        typer.echo(f"imported {files[0]} as {path}")
        for row, v in ordered_metrics(metrics, lab):
            if isinstance(v, int | float) or v is None:
                typer.echo(f"  {row.label}: {fmt(v, row.unit, row.scale)}")
        return
    failed = 0
    with progress_bar(len(files), "importing", len(files) > 5) as advance:
        for file, target in zip(files, targets, strict=True):
            try:
                path, _ = import_file(file, lab, names, target, force, signals)
                typer.echo(f"imported {file} as {path}")
            except LabcliError as exc:
                failed += 1
                typer.echo(f"{file}: {exc}", err=True)
            advance(1)
    typer.echo(f"imported {len(files) - failed} file(s), {failed} failed")
    if failed:
        raise typer.Exit(1)


def report(
    paths: Annotated[list[str], typer.Argument(metavar="PATH...", help="Runs, folders or globs.")],
    out: Annotated[
        Path, typer.Option("-o", "--out", metavar="FILE.html", help="The report to write.")
    ] = Path("report.html"),
    force: force_option("the report") = False,
    jobs: jobs_option("drawing the figures", 2) = 2,
    no_cache: Annotated[
        bool,
        typer.Option(
            "--no-cache",
            help="Draw every figure again (default: reuse those drawn before for the "
            "same run file, kept in $LABCLI_CACHE or ~/.cache/labcli).",
        ),
    ] = False,
) -> None:
    """Write a lab report: one self-contained HTML file with, per lab, the design, the
    predicted-against-measured tables and the figures, in the order the runs were
    made.

    Examples:

      labcli report runs/ -o report.html

      labcli report 'runs/2026-12-*' -o week50.html --force
    """
    from labcli.cli.live import progress_bar
    from labcli.outputs import check_distinct, check_output
    from labcli.report import write_report

    files = expand_paths(paths)
    check_distinct([("-o", out)], [("run", f) for f in files])
    check_output(out, "-o", force)
    with progress_bar(len(files), "drawing the figures", len(files) > 5) as advance:
        path, skipped = write_report(files, out, jobs, advance, cache=not no_cache)
    for name, why in skipped:
        typer.echo(f"skipped {name}: {why}", err=True)
    typer.echo(f"report of {len(files) - len(skipped)} run(s) saved to {path}")
    if skipped:
        raise typer.Exit(1)


#: the saved-run commands: (name, function)
COMMANDS = (
    ("analyze", analyze),
    ("runs", runs),
    ("plot", plot),
    ("export", export),
    ("import", import_),
    ("report", report),
)


def register(app: typer.Typer) -> None:
    """Add the saved-run commands to the app."""
    for name, command in COMMANDS:
        app.command(name)(command)


#: the name labcli gives a run file: the date, the time and the lab
_DEFAULT_NAME = re.compile(r"^(\d{8})-(\d{6})-(.+?)(-\d+)?\.h5$")


def _print_runs(items: list[dict[str, Any]], folder: Path) -> None:
    """The table of ``labcli runs``, made to fit 80 columns: the file name whole (a name
    labcli gave says the date, time and lab; another gets them on a second line), the
    settings and the headline with its unit wrapped at spaces, the backend under the
    status only when the runs were made on more than one."""
    from rich import box
    from rich.table import Table
    from rich.text import Text

    from labcli.cli.output import console, fmt
    from labcli.labs.registry import metric_row

    good = [it for it in items if "error" not in it]
    backends = {str(it["backend"]) for it in good}
    table = Table(
        title=f"runs in {folder} (times in UTC)", title_justify="left", box=box.SIMPLE_HEAD
    )
    table.add_column("file", no_wrap=True)
    table.add_column("settings", min_width=12, overflow="fold")  # never cut with "..."
    table.add_column("status", no_wrap=True)
    table.add_column("headline", min_width=14, overflow="fold")
    for it in items:
        name = Path(it["path"]).name
        if "error" in it:
            table.add_row(name, "-", "unreadable", it["error"])
            continue
        cell = Text(name)
        match = _DEFAULT_NAME.match(name)
        if not (match and match.group(3) == it["lab"]):
            made = it["created"].replace("T", " ")[:16] or "date unknown"
            cell.append(f"\n{it['lab']}, {made}", style="dim")
        headline = "-"
        if it["headline"]:
            r = metric_row(it["headline"], it["lab"])
            value = fmt(it["value"], r.unit, r.scale).replace(" ", "\u00a0")
            headline = f"{r.label}\n{value}"
        status = Text(it["status"])
        if it.get("timing_ok") is False:
            status.append("\ntiming not clean", style="bold red")
        if len(backends) > 1:
            status.append(f"\n{it['backend']}", style="dim")
        table.add_row(cell, it["settings"], status, headline)
    console().print(table)


def _read_all(paths: list[Path]) -> tuple[list[Any], list[Exception]]:
    """The runs that can be read (a long run at the resolution of its figure), and the
    errors of those that cannot."""
    from labcli.errors import RunFileError
    from labcli.labs.registry import find_lab
    from labcli.records import read_view

    loaded, failed = [], []
    for p in paths:
        try:
            run = read_view(p)
            lab = find_lab(run.lab)
            if lab is None:
                raise RunFileError(
                    f"{p}: a run of lab {run.lab!r}, which this labcli does not know"
                )
            lab.check(run)
            loaded.append(run)
        except RunFileError as exc:
            failed.append(exc)
    return loaded, failed


def _died(task: tuple) -> list[Any]:
    from labcli.reanalysis import Row

    return [Row(task[0], "?", "unreadable", error="the analysis process died reading this file")]


def _run_tasks(tasks: list[tuple], jobs: int, show: bool) -> list[Any]:
    """Analyse ``tasks`` on ``jobs`` processes (:func:`labcli.parallel.map_tasks`)."""
    from labcli.cli.live import progress_bar
    from labcli.parallel import map_tasks

    with progress_bar(len(tasks), "analysing", show) as advance:
        results = map_tasks(_work, tasks, jobs, _died, advance)
    return [row for rows in results for row in rows]


def _clean(doc: Any, finite: Any) -> Any:
    if isinstance(doc, dict):
        return {k: _clean(v, finite) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_clean(v, finite) for v in doc]
    return finite(doc)


def _print_rows(rows: list[Any], limits: Any, headline: Any) -> None:
    from rich.table import Table

    from labcli.cli.output import console, fmt
    from labcli.labs.registry import metric_row

    table = Table("file", "lab", "status", "headline", title="analysis", title_justify="left")
    if limits.judged:
        table.add_column("pass")
    for r in rows:
        key = headline(r.lab, r.metrics) if r.lab else None
        name = Path(r.path).name + (f" /runs/{r.run}" if r.run is not None else "")
        cells = [
            name,
            r.lab,
            r.status + ("\ntiming not clean" if r.timing else ""),
            _headline_cell(metric_row(key, r.lab), r.metrics.get(key), fmt)
            if key and not r.error
            else "-",
        ]
        if limits.judged:
            cells.append("-" if r.passed is None else ("pass" if r.passed else "FAIL"))
        table.add_row(*cells)
    console().print(table)
    for r in dict((r.path, r) for r in rows if r.timing).values():
        console().print(f"{Path(r.path).name}: {r.timing}", markup=False, soft_wrap=True)
    for r in rows:
        if r.error:  # each failed file on its own line, whole, on stderr
            typer.echo(f"{r.path}: {r.error}", err=True)


def _headline_cell(row: Any, value: Any, fmt: Any) -> str:
    """A headline as a person reads it: the metric's label, its value and unit."""
    return f"{row.label} {fmt(value, row.unit, row.scale)}"


def _write_csv(path: Path, rows: list[Any], finite: Any) -> None:
    import csv as csvlib

    keys: list[str] = []
    for r in rows:
        for k in _scalar_items(r.metrics):
            if k not in keys:
                keys.append(k)
    from labcli.labs.registry import metric_row

    units = [metric_row(k).unit for k in keys]
    header = [f"{k} [{unit}]" if unit else k for k, unit in zip(keys, units, strict=True)]

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            w = csvlib.writer(f)
            w.writerow(["path", "run", "lab", "status", "pass", *header])
            for r in rows:
                m = _scalar_items(r.metrics)
                w.writerow(
                    [
                        r.path,
                        "" if r.run is None else r.run,
                        r.lab,
                        r.status,
                        "" if r.passed is None else r.passed,
                        *("" if finite(m.get(k)) is None else m.get(k) for k in keys),
                    ]
                )

    from labcli.outputs import write_replacing

    write_replacing(path, write, "--csv")
