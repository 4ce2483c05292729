"""``labcli show RUN.h5``: a run's metadata and metrics."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from labcli.cli.options import json_option


def register(app: typer.Typer) -> None:
    """Add the command to the app."""

    @app.command("show")
    def show(
        run: Annotated[Path, typer.Argument(metavar="RUN.h5", help="A run file.")],
        json_out: json_option() = False,
    ) -> None:
        """Print a run's metadata and metrics.

        Example: labcli show runs/20261214-101500-step-p.h5
        """
        import json

        from labcli.cli.output import console, fmt
        from labcli.experiment import jsonable
        from labcli.storage import read_run

        r = read_run(run, load_signals=False)
        keys = (
            "lab",
            "created",
            "backend",
            "command_line",
            "sample_rate",
            "duration",
            "labcli_version",
            "format_version",
        )
        if json_out:
            doc = {k: r.attrs.get(k) for k in keys}
            doc.update(
                status=r.status,
                reason=r.reason,
                metrics=r.metrics,
                path=str(run),
                design=r.attrs.get("design"),
                runs=[
                    {
                        "label": s.attrs.get("label"),
                        "status": s.status,
                        "reason": s.reason,
                        "metrics": s.metrics,
                    }
                    for s in r.runs
                ],
            )
            typer.echo(json.dumps(jsonable(doc), indent=2))
            return
        from rich.table import Table

        out = console()
        meta = Table(show_header=False, box=None, title=str(run), title_justify="left")
        meta.add_column(style="bold")
        meta.add_column()
        units = {"sample_rate": "Hz", "duration": "s"}
        for k in keys:
            if k in r.attrs:
                value = r.attrs[k]
                text = fmt(value, units[k]) if k in units else str(value)
                meta.add_row(k.replace("_", " "), text)
        meta.add_row("status", r.status + (f" ({r.reason})" if r.reason else ""))
        from labcli.storage import timing_note

        if timing_note(r.attrs):
            meta.add_row("timing", timing_note(r.attrs))
        if r.units.get("t") is not None or r.runs:
            meta.add_row("recorded", f"{len(r.runs) or 1} run(s)")
        out.print(meta)
        from labcli.labs.registry import ordered_metrics

        design = r.attrs.get("design") or {}
        metrics = Table("metric", "value", "key", title="metrics", title_justify="left")
        metrics.columns[1].justify = "right"
        metrics.columns[2].style = "dim"
        for row, v in ordered_metrics(r.metrics, r.lab, design):
            metrics.add_row(row.label, fmt(v, row.unit, row.scale), row.key)
        out.print(metrics)
        for i, sub in enumerate(r.runs):
            label = sub.attrs.get("label") or f"run {i}"
            line = ", ".join(
                f"{row.key} = {fmt(v, row.unit, row.scale)}"
                for row, v in ordered_metrics(sub.metrics, r.lab, design)
            )
            out.print(f"/runs/{i} {label}: {sub.status}  {line}", markup=False)
