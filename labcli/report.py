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
from labcli.storage import Run, read_run

TITLES = {
    "calibrate-encoder": "Lab 3 A: encoder calibration",
    "step-p": "Labs 3 B and 4: proportional position control",
    "tune-pd": "Lab 4: PD position control",
    "place-poles": "Lab 6a: pole placement",
    "observer": "Lab 6b: Luenberger observer",
    "lqr": "Lab 6c: LQR",
    "swingup": "Lab 6d: swing-up",
}
ORDER = list(TITLES)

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


def _metrics_table(predicted: dict[str, Any] | None, measured: dict[str, Any]) -> str:
    keys = [k for k in measured if not isinstance(measured[k], dict | list)]
    keys += [
        k for k in (predicted or {}) if k not in keys and not isinstance(predicted[k], dict | list)
    ]
    head = (
        "<tr><th>metric</th>"
        + ("<th>predicted (model)</th>" if predicted else "")
        + "<th>measured</th></tr>"
    )
    rows = []
    for k in keys:
        cells = f'<td class="name">{html.escape(k)}</td>'
        if predicted:
            cells += f"<td>{_num(predicted.get(k)) if k in predicted else '-'}</td>"
        cells += f"<td>{_num(measured.get(k)) if k in measured else '-'}</td>"
        rows.append(f"<tr>{cells}</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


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
    labs = sorted(
        {r.lab for r in runs}, key=lambda lab: ORDER.index(lab) if lab in ORDER else len(ORDER)
    )
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>Lab report</title>"
        f"<style>{STYLE}</style></head><body><h1>Lab report</h1>"
        f"<p class='meta'>{len(runs)} run(s), made with labcli</p>"
    ]
    for lab in labs:
        parts.append(f"<h2>{html.escape(TITLES.get(lab, lab))}</h2>")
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
            measured = r.metrics if not r.runs else {**r.metrics}
            parts.append(_metrics_table(r.attrs.get("predicted_metrics"), measured))
            try:
                parts.append(_figure(r))
            except Exception as exc:  # noqa: BLE001 - a figure must not sink the report
                parts.append(f"<p>(no figure: {html.escape(str(exc))})</p>")
    parts.append("</body></html>")
    out = Path(out)
    out.write_text("\n".join(parts), encoding="utf-8")
    return out, skipped
