"""``labcli step-p``: proportional position control of the cart (Labs 3 and 4)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from labcli import units
from labcli.cli.options import (
    Common,
    check_figure_path,
    design_model_option,
    flat,
    lab_command,
    os_max_option,
    quantity_list,
    quantity_option,
    robust_options,
    tr_max_option,
)
from labcli.cli.output import console, print_design, print_robust

if TYPE_CHECKING:
    from labcli.experiment import LabResult

LAB = "step-p"
_DESIGN = "Design (Labs 3 and 4)"
_ROBUST, _SCATTER = robust_options(_DESIGN)


def _rlocus(opts, result, path: Path, grid: list[float] | None) -> None:
    import numpy as np

    from labcli.design import proportional_loop
    from labcli.model import cart_transfer_function
    from labcli.plotting import root_locus

    # over the gains given (--k-range, --sweep), else from 0 to 100 V/m
    lo, hi = (min(grid), max(grid)) if grid else (0.0, 100.0)
    gains = np.linspace(lo, hi if hi > lo else lo + 1.0, 600)
    loop = proportional_loop(opts.params.plant, gains)
    d = result.design
    num, den = cart_transfer_function(opts.params.plant)
    marked = None
    if d.get("K"):
        marked = proportional_loop(opts.params.plant, d["K"]).poles[0]
    root_locus(
        loop.poles,
        gains,
        path,
        d.get("zeta_min"),
        d.get("omega_n_min"),
        title=f"step-p: root locus of {num[0]:.4g} K / (s (s + {den[1]:.4g})), "
        f"K = {gains[0]:g} to {gains[-1]:g} V/m",
        marked=marked,
        gain_name="K",
    )
    result.notes.append(f"root locus saved to {path}")


def _print_design(result: Any) -> None:
    from labcli.labs.step_p import design_items

    print_design(design_items(result.design))


def _print_tables(result) -> None:
    if "sweep" in result.extra:
        _print_sweep(result.extra["sweep"])
    if result.design.get("robust"):
        print_robust(result.design["robust"], ("K", "K\n[V/m]"))


def _print_sweep(entries) -> None:
    """The sweep's table: units in the headers and plain numbers in the cells (in mm for
    the steady-state error), so that it fits 80 columns without cutting a value."""
    from rich.table import Table
    from rich.text import Text

    def num(value: Any, scale: float = 1.0) -> str:
        if value is None:
            return "-"
        value *= scale
        return "0" if abs(value) < 5e-5 else f"{value:.4g}"  # no 2.22e-14 %

    ran = any(e["measured"] for e in entries)
    table = Table(title="gain sweep (0.15 m step unless --step)", title_justify="left")
    heads = ["K\n\n[V/m]", "tr\nmodel\n[s]", "Mp\nmodel\n[%]", "tr\nlimited\n[s]"]
    heads.append("Mp\nlimited\n[%]")
    if ran:
        heads += ["tr\nrun\n[s]", "Mp\nrun\n[%]", "sse\nrun\n[mm]"]
    for col in heads:
        table.add_column(Text(col), justify="right")  # Text: "[s]" is no markup
    for e in entries:
        p = e["predicted"]
        q = e.get("predicted_limited") or {}
        row = [f"{e['K']:g}", num(p["rise_time"]), num(p["overshoot"])]
        row += [num(q.get("rise_time")), num(q.get("overshoot"))]
        if ran:
            m = e["measured"] or {}
            row += [
                num(m.get("rise_time")),
                num(m.get("overshoot")),
                num(m.get("steady_state_error"), 1000.0),
            ]
        table.add_row(*row)
    console().print(table)


@lab_command(summary=_print_design, tables=_print_tables)
def step_p(
    common: Common,
    k: quantity_option("--k", units.NUMBER, "Proportional gain.", LAB, metavar="V/m") = None,
    step: quantity_option(
        "--step", units.LENGTH, "Step of the cart reference (e.g. 0.15m, 15cm).", LAB
    ) = None,
    search: Annotated[
        bool,
        typer.Option(
            "--search",
            help="Find the largest gain on --k-range meeting --os-max and "
            "--tr-max on the linear and on the limited model, then run one of them "
            "(--design-model).",
            rich_help_panel=_DESIGN,
        ),
    ] = False,
    os_max: os_max_option("(default with --search: the Lab 3 spec, 4.5%)", _DESIGN) = None,
    tr_max: tr_max_option("(default with --search: the Lab 3 spec, 0.5 s)", _DESIGN) = None,
    k_range: Annotated[
        list[float] | None,
        typer.Option(
            parser=quantity_list(units.NUMBER),
            metavar="START:STOP:STEP",
            help="Gain grid of the search. (default: 1:20:0.1)",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
    sweep: Annotated[
        list[float] | None,
        typer.Option(
            parser=quantity_list(units.NUMBER),
            metavar="GAINS",
            help="Predict a list (10,20,30) or range (20:70:2) of gains.",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
    run_sweep: Annotated[
        bool,
        typer.Option(
            "--run-sweep",
            help="Also run every gain of --sweep on the backend (one file).",
            rich_help_panel=_DESIGN,
        ),
    ] = False,
    design_model: design_model_option(_DESIGN) = "linear",
    robust: _ROBUST = None,
    scatter: _SCATTER = None,
    rlocus: Annotated[
        Path | None,
        typer.Option(
            metavar="FILE.png",
            help="Save the root locus with the region the limits allow shaded.",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
) -> LabResult:
    """Proportional position control of the cart: u = K (x_ref - x).

    Designs the loop on the model, predicts its step response, runs it (on the
    virtual IP02 unless --backend quanser), and prints predicted against measured.

    Examples:

      labcli step-p --k 16.2 --step 0.15m --duration 3s

      labcli step-p --search --os-max 4.5% --tr-max 0.5s      (Lab 3's gain search)

      labcli step-p --search --os-max 5% --tr-max 0.2s --k-range 1:80:1 --no-run

      labcli step-p --search --design-model limited      (the answer the rig follows)

      labcli step-p --search --design-model robust --scatter sim.actuator_gain=10%

      labcli step-p --sweep 20:70:2 --run-sweep --json

      labcli step-p --no-run --rlocus locus.png      (the pre-lab: prediction only)
    """
    from labcli.labs.step_p import run_step_p

    check_figure_path(rlocus, "--rlocus")
    k_range_ = flat(k_range)
    sweep_ = flat(sweep)
    opts = common.run_options([("--rlocus", rlocus)])
    result = run_step_p(
        opts,
        K=k,
        step=step,
        search=search,
        os_max=os_max,
        tr_max=tr_max,
        k_range=k_range_,
        sweep=sweep_,
        run_sweep=run_sweep,
        design_model=design_model,
        robust=robust,
        scatter=scatter,
    )
    if rlocus is not None:
        _rlocus(opts, result, rlocus, k_range_ or sweep_)
    return result
