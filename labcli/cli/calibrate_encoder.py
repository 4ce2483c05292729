"""``labcli calibrate-encoder``: encoder calibration by hand (Lab 3 part A)."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from labcli import units
from labcli.cli.options import Common, lab_command, quantity, shown
from labcli.cli.output import console, fmt, print_design

if TYPE_CHECKING:
    from labcli.experiment import LabResult

LAB = "calibrate-encoder"


class Channel(StrEnum):
    """Which encoder to calibrate."""

    cart = "cart"
    pendulum = "pendulum"


def _print_design(result: Any) -> None:
    from labcli.labs.calibrate_encoder import design_items

    print_design(design_items(result.design))


def _print_trials(result: Any) -> None:
    if result.measured and "trials" in result.measured:
        from rich.table import Table

        t = Table("trial", "counts", "counts/rev", "error", title="trials", title_justify="left")
        for i, tr in enumerate(result.measured["trials"], 1):
            t.add_row(
                str(i),
                f"{tr['counts']:.0f}",
                f"{tr['counts_per_rev']:.1f}",
                fmt(tr["error_percent"], "%"),
            )
        console().print(t)


@lab_command(summary=_print_design, tables=_print_trials)
def calibrate_encoder(
    common: Common,
    length: Annotated[
        float | None,
        typer.Option(
            parser=quantity(units.LENGTH),
            metavar="LENGTH",
            help="Distance the cart is moved by hand (e.g. 11in, 27.94cm). "
            f"{shown(LAB, 'length', units.LENGTH)}",
        ),
    ] = None,
    trials: Annotated[
        int | None,
        typer.Option(
            help=f"Number of trials, each zeroing the encoders first. {shown(LAB, 'trials')}"
        ),
    ] = None,
    channel: Annotated[
        Channel, typer.Option(help="Encoder to calibrate: the cart's or the pendulum's.")
    ] = Channel.cart,
    angle: Annotated[
        float | None,
        typer.Option(
            parser=quantity(units.ANGLE),
            metavar="ANGLE",
            help="Angle the pendulum is turned with --channel pendulum (e.g. 360deg). "
            f"{shown(LAB, 'angle', units.ANGLE)}",
        ),
    ] = None,
    save_params: Annotated[
        Path | None,
        typer.Option(
            metavar="FILE",
            help="Write a parameters file with the calibrated conversion, ready for --params.",
        ),
    ] = None,
) -> LabResult:
    """Calibrate an encoder: move the cart a known distance by hand, count.

    Each trial zeroes the encoders and records for --duration while
    the cart is moved and held; counts per metre, centimetre and pinion revolution and
    the error against the nominal 4096 counts/rev are averaged over the trials. On the
    simulator a simulated hand moves the cart, with a small human error.

    Examples:

      labcli calibrate-encoder --length 11in

      labcli calibrate-encoder --length 11in --trials 3 --save-params my-rig.toml

      labcli calibrate-encoder --channel pendulum --angle 360deg
    """
    from labcli.labs.calibrate_encoder import calibrated_params, run_calibrate
    from labcli.params import dump_params

    opts = common.run_options([("--save-params", save_params)])
    result = run_calibrate(opts, length=length, angle=angle, trials=trials, channel=channel.value)
    if save_params is not None and result.measured and result.status == "complete":
        new = calibrated_params(opts, result)
        key = "cart_counts_per_m" if channel is Channel.cart else "pendulum_counts_per_rad"
        from labcli.outputs import write_replacing

        text = dump_params(
            new, {f"rig.{key}": f"calibrated by labcli calibrate-encoder, run {result.run}"}
        )
        write_replacing(
            save_params, lambda p: p.write_text(text, encoding="utf-8"), "--save-params"
        )
        result.notes.append(
            f"parameters with rig.{key} = {getattr(new.rig, key):.6g} saved to {save_params}"
        )
    return result
