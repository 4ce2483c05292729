"""Formatting lab results for people (rich tables) and for scripts (JSON)."""

from __future__ import annotations

import json
import sys
from typing import Any

import typer

from labcli.formatting import fmt

EXIT_FOR_STATUS = {"complete": 0, "aborted": 1, "interrupted": 130}


def console(stderr: bool = False) -> Any:
    """A rich console on stdout (or stderr)."""
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


def print_result(result: Any, as_json: bool) -> None:
    """Print a :class:`~labcli.labs.common.LabResult` and exit with its status."""
    if as_json:
        sys.stdout.write(json.dumps(result.to_json(), indent=2) + "\n")
    else:
        print_table(result)
    code = EXIT_FOR_STATUS.get(result.status, 1)
    if code:
        raise typer.Exit(code)


def print_table(result: Any) -> None:
    """The predicted-against-measured table, then the run's file and status."""
    from rich.table import Table

    out = console()
    title = f"labcli {result.lab}"
    table = Table(title=title, title_justify="left")
    table.add_column("metric")
    limited = getattr(result, "predicted_limited", None)
    if result.predicted is not None:
        table.add_column("predicted (model)", justify="right")
    if limited:
        vmax = limited.get("vmax")
        table.add_column(f"limited (±{vmax:g} V)" if vmax else "limited", justify="right")
    rig = getattr(result, "predicted_rig", None)
    if rig:
        table.add_column("your rig (--params)", justify="right")
    if result.measured is not None:
        table.add_column(f"measured ({result.extra.get('backend', 'run')})", justify="right")

    def cell(values: dict | None, row: Any) -> str:
        if not values or row.key not in values:
            return "-"  # not part of this experiment
        return fmt(values[row.key], row.unit, row.scale)

    for row in result.rows:
        cells = [row.label]
        if result.predicted is not None:
            cells.append(cell(result.predicted, row))
        if limited:
            cells.append(cell(limited, row))
        if rig:
            cells.append(cell(rig, row))
        if result.measured is not None:
            cells.append(cell(result.measured, row))
        table.add_row(*cells)
    if result.rows and (result.predicted or result.measured):
        out.print(table)
    for note in result.notes:
        out.print(note)
    timing = result.extra.get("timing")
    if timing and timing.get("compute_p50") is not None:
        summary = f"; {timing['summary']}" if timing.get("summary") else ""
        out.print(
            f"tick timing: compute p50 {timing['compute_p50'] * 1e6:.0f} us, p99 "
            f"{timing['compute_p99'] * 1e6:.0f} us, max {timing['compute_max'] * 1e6:.0f} us"
            + summary,
            soft_wrap=True,
        )
    if timing and timing.get("timing_note"):
        out.print(timing["timing_note"], markup=False, soft_wrap=True)
    if result.run:
        out.print(f"run saved to {result.run}")
    if result.status != "complete":
        console(stderr=True).print(
            f"run {result.status}: {result.reason}", markup=False, soft_wrap=True
        )


def print_design(items: list[tuple[str, str]]) -> None:
    """A two-column block of design values (name, formatted value)."""
    from rich.table import Table

    table = Table(show_header=False, box=None, pad_edge=False)
    table.add_column(style="bold")
    table.add_column()
    for name, value in items:
        table.add_row(name, value)
    console().print(table)


def print_frequency_table(
    predicted: list[dict[str, Any]], measured: list[dict[str, Any]], title: str
) -> None:
    """The model's gain and phase at each frequency beside the run's at the same
    frequency: the fit's residual (sine runs) or the coherence (a chirp), and whether
    the point is compared with the model (why not is a note below the table)."""
    from rich.table import Table

    from labcli.formatting import frequency_rows

    columns, rows = frequency_rows(predicted, measured)
    table = Table(title=title, title_justify="left")
    for col in columns:
        table.add_column(col, justify="right")
    for row in rows:
        table.add_row(*row)
    console().print(table)


#: candidates the robust search's table shows
ROBUST_ROWS = 8


def print_robust(robust: dict[str, Any], *settings: tuple[str, str]) -> None:
    """The robust search's best candidates (``design.robust``): P of meeting every limit
    with its 95 % interval, the rise time's 5-95 % range over the rigs, the 95 %
    overshoot, the shares saturated and stopped (``--json`` has each limit's P alone).
    ``settings`` are the design's keys and their column heads."""
    from rich.table import Table
    from rich.text import Text

    def num(value: Any, fmt: str = ".3g") -> str:
        if value is None:
            return "-"
        return "0" if abs(value) < 5e-5 else format(value, fmt)  # no 4.44e-14 %

    ranked = sorted(robust["candidates"], key=lambda c: -c["p_meet"])[:ROBUST_ROWS]
    spread = ", ".join(f"{k} in [{lo:.4g}, {hi:.4g}]" for k, (lo, hi) in robust["scatter"].items())
    table = Table(
        title=f"robust search: {robust['rigs']} rig(s)" + (f" ({spread})" if spread else ""),
        title_justify="left",
    )
    heads = [head for _, head in settings]
    heads += ["P\nmeet", "95 %\ninterval", "tr 5-95 %\n[s]", "Mp 95\n[%]"]
    heads.append("sat/\nstop")
    for col in heads:
        table.add_column(Text(col), justify="right", no_wrap=True)
    for c in ranked:
        q = c["quantiles"]
        row = [format(c[key], "g") for key, _ in settings]
        row += [f"{c['p_meet']:.2f}", f"{c['p_low']:.2f}-{c['p_high']:.2f}"]
        low, _, high = q["rise_time"]
        row += [f"{num(low)}-{num(high)}", num(q["overshoot_95"])]
        row.append(f"{c['saturated']:.0%}/{c['aborted']:.0%}")
        table.add_row(*row)
    console().print(table)
