"""The report page of ``labcli identify --report``: the fitted keys, the validation and
the figure, in one self-contained HTML file."""

from __future__ import annotations

import base64
import html
import io
from typing import Any


def report_html(result: Any, fig: Any) -> str:
    """The page of ``result`` (:class:`~labcli.identification.procedure.Identification`) with
    ``fig`` embedded as a PNG."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    image = base64.b64encode(buf.getvalue()).decode()
    rows = []
    for key, f in result.keys.items():
        interval = f"[{f.low:.4g}, {f.high:.4g}]" if f.identifiable and f.low is not None else ""
        value = f"{f.value:.4g}" if f.identifiable else "kept"
        rows.append(
            f"<tr><td>{key}</td><td>{f.base:.4g}</td><td>{value}</td><td>{interval}</td>"
            f"<td>{html.escape(f.why or '')}</td></tr>"
        )
    checks = "".join(
        f"<tr><td>{html.escape(v.run)}</td><td>{v.lab}</td><td>{v.rms_base * 1000:.3g}</td>"
        f"<td>{v.rms_fitted * 1000:.3g}</td></tr>"
        for v in result.validation
    )
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in result.notes)
    verdict = {"better": "better", "tie": "as well as the base (a tie)", "worse": "worse"}[
        result.verdict
    ]
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>labcli identify</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}
td,th{{padding:2px 8px;border-bottom:1px solid #ddd;text-align:left}}</style></head>
<body><h1>labcli identify</h1>
<p>Fitted to {len(result.runs)} run(s) in {result.seconds:.1f} s; on the held-out runs the
fitted file predicts {verdict}{"" if result.verdict == "tie" else " than the base"}.</p>
<h2>Fitted keys</h2><table><tr><th>key</th><th>base</th><th>fitted</th>
<th>95 % interval</th><th>not identifiable because</th></tr>{"".join(rows)}</table>
<h2>Validation (replayed)</h2><table><tr><th>run</th><th>lab</th><th>rms base [mm]</th>
<th>rms fitted [mm]</th></tr>{checks}</table>
<ul>{notes}</ul>
<img alt="held-out runs: measured, base and fitted" src="data:image/png;base64,{image}">
</body></html>
"""
