"""``labcli tune-pd``: PD (lead) position control and other references (Lab 4)."""

from __future__ import annotations

from enum import StrEnum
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
    percent,
    quantity,
    quantity_list,
    quantity_option,
    robust_options,
    tr_max_option,
)
from labcli.cli.output import print_design, print_robust
from labcli.errors import UsageError
from labcli.sheets import default, load_sheet

if TYPE_CHECKING:
    from labcli.experiment import LabResult

LAB = "tune-pd"
_DESIGN = "Design (Lab 4)"
_ROBUST, _SCATTER = robust_options(_DESIGN)
_INPUT = "Reference signal"


class InputKind(StrEnum):
    """Reference signals of Lab 4."""

    step = "step"
    pulse = "pulse"
    sine = "sine"
    triangle = "triangle"
    sawtooth = "sawtooth"
    expsine = "expsine"


def parse_zeros(text: str | None) -> list[tuple[str, float]] | None:
    """``"12,15,25"`` -> [("12", 12.0), ...]: each zero keeps its text as given."""
    if text is None:
        return None
    out = []
    for item in (s.strip() for s in text.split(",") if s.strip()):
        try:
            value = units.parse_quantity(item, units.NUMBER)
        except UsageError:
            raise UsageError(f"--zero: {item!r} is not a number (e.g. 12 or 12,15,25)") from None
        out.append((item, value))
    if not out:
        raise UsageError("--zero: give one zero or a list, e.g. 12 or 12,15,25")
    return out


def _print_design(result: Any) -> None:
    from labcli.labs.tune_pd import design_items

    print_design(design_items(result.design))


def _print_tables(result: Any) -> None:
    if result.design.get("robust"):
        print_robust(result.design["robust"], ("zero", "zero\n[1/s]"), ("Kd", "Kd\n[V s/m]"))


def _rlocus(opts, result, path: str, zeros, grid: list[float] | None = None) -> None:
    import numpy as np

    from labcli.design import pd_loop, second_order_bounds
    from labcli.plotting import root_locus

    d = result.design
    a = zeros[0][1] if zeros else d.get("zero", default(LAB, "zero"))
    pole = d.get("pole", default(LAB, "pole"))
    # over the gains given (--kd-range), else from 0 to 15 V s/m
    lo, hi = (min(grid), max(grid)) if grid else (0.0, 15.0)
    gains = np.linspace(lo, hi if hi > lo else lo + 1.0, 800)
    loop = pd_loop(opts.params.plant, gains, a, pole)
    spec = load_sheet(LAB)["specifications"]["lab4"]
    bounds = second_order_bounds(
        d.get("search", {}).get("os_max", spec["os_max"]),
        d.get("search", {}).get("tr_max", spec["tr_max"]),
    )
    marked = pd_loop(opts.params.plant, d["Kd"], a, pole).poles[0] if "Kd" in d else None
    root_locus(
        loop.poles,
        gains,
        path,
        bounds["zeta_min"],
        bounds["omega_n_min"],
        title=f"tune-pd: root locus over Kd = {gains[0]:g} to {gains[-1]:g} V s/m, "
        f"zero at -{a:g}, pole at -{pole:g}",
        marked=marked,
        gain_name="Kd",
    )
    result.notes.append(f"root locus saved to {path}")


@lab_command(summary=_print_design, tables=_print_tables)
def tune_pd(
    common: Common,
    kd: quantity_option("--kd", units.NUMBER, "Derivative gain Kd.", LAB, metavar="V*s/m") = None,
    zero: Annotated[
        str | None,
        typer.Option(
            "--zero",
            metavar="A",
            help=f"Zero of the controller at s = -a (1/s); with "
            f"--search a list, e.g. 12,15,25. (default: {default(LAB, 'zero'):g})",
        ),
    ] = None,
    pole: quantity_option(
        "--pole", units.NUMBER, "Filtering pole p (1/s).", LAB, metavar="P"
    ) = None,
    step: Annotated[
        float | None,
        typer.Option(
            parser=quantity(units.LENGTH),
            metavar="LENGTH",
            help="Step of the reference (same as --input step --amp).",
        ),
    ] = None,
    input_kind: Annotated[
        InputKind, typer.Option("--input", help="Reference signal.", rich_help_panel=_INPUT)
    ] = InputKind.step,
    amp: Annotated[
        float | None,
        typer.Option(
            parser=quantity(units.LENGTH),
            metavar="LENGTH",
            help="Amplitude (defaults: "
            + ", ".join(f"{k} {v['amp']:g}m" for k, v in load_sheet(LAB)["inputs"].items())
            + ").",
            rich_help_panel=_INPUT,
        ),
    ] = None,
    freq: Annotated[
        float | None,
        typer.Option(
            parser=quantity(units.FREQUENCY),
            metavar="HZ",
            help="Frequency (defaults: "
            + ", ".join(
                f"{k} {v['freq']:g}Hz" if "freq" in v else f"{k} {v['omega']:g}rad/s"
                for k, v in load_sheet(LAB)["inputs"].items()
                if "freq" in v or "omega" in v
            )
            + ").",
            rich_help_panel=_INPUT,
        ),
    ] = None,
    period: Annotated[
        float | None,
        typer.Option(
            parser=quantity(units.TIME),
            metavar="TIME",
            help="Period of the pulse train. "
            f"(default: {load_sheet(LAB)['inputs']['pulse']['period']:g}s)",
            rich_help_panel=_INPUT,
        ),
    ] = None,
    duty: Annotated[
        float | None,
        typer.Option(
            parser=percent(),
            metavar="PERCENT",
            help="Duty cycle of the pulse train. (default: "
            f"{load_sheet(LAB)['inputs']['pulse']['duty'] * 100:g}%)",
            rich_help_panel=_INPUT,
        ),
    ] = None,
    search: Annotated[
        bool,
        typer.Option(
            "--search",
            help="For each --zero, the interval of Kd meeting --tr-max and "
            "--os-max on the model (design only).",
            rich_help_panel=_DESIGN,
        ),
    ] = False,
    kd_range: Annotated[
        list[float] | None,
        typer.Option(
            parser=quantity_list(units.NUMBER),
            metavar="START:STOP:STEP",
            help="Kd grid of the search. (default: 2:6:0.01)",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
    os_max: os_max_option("(default with --search: 5%)", _DESIGN) = None,
    tr_max: tr_max_option("(default with --search: 0.2s)", _DESIGN) = None,
    design_model: design_model_option(_DESIGN) = "linear",
    robust: _ROBUST = None,
    scatter: _SCATTER = None,
    rlocus: Annotated[
        str | None,
        typer.Option(
            metavar="FILE.png",
            help="Save the root locus over Kd for the zero, with the "
            "region the limits allow shaded.",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
) -> LabResult:
    """PD position control of the cart: C(s) = Kd (s + a) / (s/p + 1).

    Runs in discrete time at the loop rate (Tustin). A step gives the step metrics;
    the other references give the RMS and peak tracking error, and the sine the gain
    and phase from a least-squares sinusoid fit, predicted and measured.

    Examples:

      labcli tune-pd --kd 5.62 --zero 12 --no-run     (the model: tr 0.1420 s, Mp 5.31 %)

      labcli tune-pd --search --tr-max 0.2s --os-max 5% --zero 12,15,25

      labcli tune-pd --search --zero 12,25 --kd-range 2:8:0.5 --design-model robust
        --scatter sim.actuator_gain=10% --scatter plant.M=10%      (with the odds)

      labcli tune-pd --kd 4.7 --zero 12 --input sine --amp 0.1m --freq 1Hz

      labcli tune-pd --input pulse --duty 50% --period 3s
    """
    from labcli.labs.tune_pd import run_tune_pd

    check_figure_path(None if rlocus is None else Path(rlocus), "--rlocus")
    zeros = parse_zeros(zero)
    if duty is not None:
        duty = duty / 100.0
    if step is not None:
        if input_kind is not InputKind.step:
            raise UsageError("--step goes with --input step; use --amp for other inputs")
        amp = step
    if zeros is not None and len(zeros) > 1 and not search:
        raise UsageError("--zero: a list of zeros goes with --search; give one zero to run")
    grid = flat(kd_range)
    opts = common.run_options([("--rlocus", None if rlocus is None else Path(rlocus))])
    result = run_tune_pd(
        opts,
        Kd=kd,
        zero=zeros[0][1] if zeros and not search else None,
        pole=pole,
        input_kind=input_kind.value,
        amp=amp,
        freq=freq,
        period=period,
        duty=duty,
        search=search,
        zeros=zeros,
        kd_grid=grid,
        design_model=design_model,
        robust=robust,
        scatter=scatter,
        os_max=os_max,
        tr_max=tr_max,
    )
    if rlocus is not None:
        _rlocus(opts, result, rlocus, zeros, grid)
    return result
