"""A lab report: one self-contained HTML file (figures embedded as PNG data).

Per lab, in the order the runs were made: the design, the table of predicted against
measured metrics that the course put in its reports, and the lab's figure.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import Any

from labcli.errors import LabcliError
from labcli.formatting import fmt
from labcli.labs.registry import all_labs, find_lab
from labcli.storage import Run, read_run

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 60em; margin: 2em auto; color: #222; }
h1 { border-bottom: 2px solid #444; } h2 { margin-top: 2em; border-bottom: 1px solid #aaa; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f0f0f0; } td.name { text-align: left; }
img.figure { max-width: 100%; border: 1px solid #ddd; }
.meta { color: #666; font-size: 0.9em; }
"""


def _num(value: Any) -> str:
    return html.escape(fmt(value))


def _figure(run: Run) -> str:
    from labcli.plotting import plot_runs

    buf = io.BytesIO()
    plot_runs([run], buf)
    data = base64.b64encode(buf.getvalue()).decode()
    return (
        f'<img class="figure" alt="figure of {html.escape(Path(run.path).name)}" '
        f'src="data:image/png;base64,{data}">'
    )


def _design_table(design: dict[str, Any]) -> str:
    rows = []
    for k, v in design.items():
        if isinstance(v, dict) or (isinstance(v, list) and len(str(v)) > 120):
            continue
        if isinstance(v, list):
            v = ", ".join(
                f"{x[0]:.4g}{x[1]:+.4g}j"
                if isinstance(x, list) and len(x) == 2
                else _num(x)
                if not isinstance(x, list)
                else str(x)
                for x in v
            )
        text = html.escape(v) if isinstance(v, str) else _num(v)
        rows.append(f'<tr><td class="name">{html.escape(k)}</td><td>{text}</td></tr>')
    return "<table><tr><th>design</th><th>value</th></tr>" + "".join(rows) + "</table>"


def _metrics_table(
    predicted: dict[str, Any] | None, measured: dict[str, Any], rows: list[Any]
) -> str:
    """The lab's metric table (its labels, units and order), then any other scalar."""
    from labcli.labs.registry import MetricRow

    def scalar(values: dict[str, Any] | None, key: str) -> bool:
        return key in (values or {}) and not isinstance(values[key], dict | list)  # type: ignore[index]

    listed = {r.key for r in rows}
    rows = [r for r in rows if scalar(measured, r.key) or scalar(predicted, r.key)]
    for values in (measured, predicted):
        for k in values or {}:
            if k not in listed and scalar(values, k):
                rows.append(MetricRow(k, k, ""))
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
    return f"<table>{head}{''.join(out)}</table>"


def write_report(files: list[Path], out: str | Path) -> tuple[Path, list[tuple[str, str]]]:
    """Write the report of ``files``; returns its path and the files skipped (and why)."""
    runs: list[Run] = []
    skipped: list[tuple[str, str]] = []
    for f in files:
        try:
            runs.append(read_run(f))
        except LabcliError as exc:
            skipped.append((str(f), str(exc)))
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
            parts.append(_design_table(r.attrs.get("design") or {}))
            design = r.attrs.get("design") or {}
            rows = known.rows(design) if known else []
            parts.append(_metrics_table(r.attrs.get("predicted_metrics"), r.metrics, rows))
            try:
                parts.append(_figure(r))
            except Exception as exc:  # noqa: BLE001 - a figure must not sink the report
                parts.append(f"<p>(no figure: {html.escape(str(exc))})</p>")
    parts.append("</body></html>")
    out = Path(out)
    out.write_text("\n".join(parts), encoding="utf-8")
    return out, skipped
