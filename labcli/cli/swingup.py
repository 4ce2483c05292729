"""``labcli swingup``: the self-erecting pendulum (Lab 6d)."""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING, Annotated, Any

import typer

from labcli import units
from labcli.cli.options import (
    Common,
    flat,
    lab_command,
    percent,
    push_options,
    quantity,
    shown,
    weight_option,
)
from labcli.cli.output import print_design
from labcli.sheets import load_sheet

if TYPE_CHECKING:
    from labcli.experiment import LabResult

LAB = "swingup"
_DESIGN = "Design"
_STUDY = "Monte Carlo (simulator)"
_PUSH, _PUSH_SIZE = push_options(LAB, "12s")


class Law(StrEnum):
    """Energy-pumping laws."""

    track = "track"
    course = "course"


def _print_design(result: Any) -> None:
    from labcli.labs.swingup import design_items

    print_design(design_items(result.design))


@lab_command(summary=_print_design)
def swingup(
    common: Common,
    threshold: Annotated[
        float | None,
        typer.Option(
            parser=quantity(units.ANGLE),
            metavar="ANGLE",
            help="Catch angle from upright: the LQR takes over inside it. "
            f"{shown(LAB, 'threshold', units.ANGLE)}",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
    vmax: Annotated[
        float | None,
        typer.Option(
            parser=quantity(units.VOLTAGE),
            metavar="VOLTS",
            help=f"Voltage limit of the swing-up. {shown(LAB, 'vmax', units.VOLTAGE)}",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
    law: Annotated[
        Law,
        typer.Option(
            help="Energy pumping: track (bounded cart acceleration with centring; keeps the "
            "cart on the track) or course (the lab book's bang-bang at +/-Vmax).",
            rich_help_panel=_DESIGN,
        ),
    ] = Law.track,
    q1: weight_option("q1", "x in the catch's LQR", LAB, _DESIGN) = None,
    q3: weight_option("q3", "theta in the catch's LQR", LAB, _DESIGN) = None,
    r: weight_option("r", "u in the catch's LQR", LAB, _DESIGN) = None,
    push: _PUSH = None,
    push_size: _PUSH_SIZE = None,
    monte_carlo: Annotated[
        int,
        typer.Option(
            metavar="N",
            help="Run N perturbed, noisy virtual rigs as one batch and report "
            "the share that catch and stay balanced.",
            rich_help_panel=_STUDY,
        ),
    ] = 0,
    perturb: Annotated[
        float | None,
        typer.Option(
            parser=percent(),
            metavar="PERCENT",
            help="Spread of masses, friction and motor constants. (default: "
            f"{load_sheet(LAB)['monte_carlo']['perturb'] * 100:g}%)",
            rich_help_panel=_STUDY,
        ),
    ] = None,
    keep_signals: Annotated[
        bool,
        typer.Option(
            "--keep-signals",
            help="Store every Monte Carlo run's signals (large).",
            rich_help_panel=_STUDY,
        ),
    ] = False,
) -> LabResult:
    """Swing the pendulum up from hanging, catch it and balance it (Lab 6d).

    The encoder zero is taken hanging (theta = pi + measured angle). While the angle
    is outside --threshold the controller pumps energy; inside it an LQR on an
    observer catches the pendulum (started from the current state), holds the cart
    where it caught it and brings it back to the centre; if the pendulum falls out of
    the catch region it pumps again. The default law, track, commands a bounded
    cart acceleration a = sat(k_E (E_ref - E)) * (-sign(thetadot cos theta)) -
    k_x x - k_v xdot through the motor model and an inner velocity loop (a rig
    whose motor is weaker than the model's still gets that acceleration), fades the
    pump near the ends of the track, and so keeps the cart on it; a catch the rig
    cannot hold lets go before the end and pumps again. --law course is the lab
    book's bang-bang law, which on a frictionless cart leaves the track.

    Examples:

      labcli swingup

      labcli swingup --law course --params data/params/ip02-ideal.toml

      labcli swingup --monte-carlo 50 --perturb 10%

      labcli swingup --push 13s --duration 30s       (knocked down, swung up again)
    """
    from labcli.labs.swingup import run_swingup

    opts = common.run_options()
    pushes = flat(push)
    result = run_swingup(
        opts,
        threshold=threshold,
        vmax=vmax,
        law=law.value,
        weights={"q1": q1, "q3": q3, "r": r},
        monte_carlo=monte_carlo,
        perturb=None if perturb is None else perturb / 100.0,
        keep_signals=keep_signals,
        push=pushes,
        push_size=push_size,
    )
    return result
