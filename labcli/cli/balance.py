"""``labcli place-poles``, ``labcli observer`` and ``labcli lqr``: the balancing labs
(6a to 6c)."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from labcli import units
from labcli.cli.options import (
    Common,
    allow_unstable_option,
    check_figure_path,
    flat,
    lab_command,
    push_options,
    quantity_list_option,
    quantity_option,
    shown,
    theta0_option,
    weight_option,
)
from labcli.cli.output import print_design, print_frequency_table
from labcli.sheets import load_sheet

if TYPE_CHECKING:
    from labcli.experiment import LabResult

_DESIGN = "Design"
_RUN = "Experiment"
_PUSH, _PUSH_SIZE = push_options("place-poles", "3s,6s", _RUN)


class Velocity(StrEnum):
    """Where the velocities of the state come from."""

    derivative = "derivative"
    observer = "observer"


class RefKind(StrEnum):
    """Reference of the cart during a balancing run."""

    none = "none"
    sine = "sine"


def _print_frequency(result: Any) -> None:
    print_frequency_table(
        (result.predicted or {}).get("frequency_response") or [],
        (result.measured or {}).get("frequency_response") or [],
        "frequency response, r1 -> x",
    )


def _print_place_poles(result: Any) -> None:
    from labcli.labs.place_poles import design_items

    print_design(design_items(result.design))


def _print_place_poles_tables(result: Any) -> None:
    if result.design.get("ref") == "sine":
        _print_frequency(result)


def _print_observer(result: Any) -> None:
    from labcli.labs.observer import design_items

    print_design(design_items(result.design))


def _print_lqr(result: Any) -> None:
    from labcli.labs.lqr import design_items

    print_design(design_items(result.design))


@lab_command(summary=_print_place_poles, tables=_print_place_poles_tables)
def place_poles(
    common: Common,
    poles: Annotated[
        str | None,
        typer.Option(
            metavar="P1,P2,P3,P4",
            help="Closed-loop poles, complex ones in conjugate pairs (--poles "
            f"-1.9+10j,-1.9-10j,-1.6+3j,-1.6-3j). {shown('place-poles', 'poles')}",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
    allow_unstable: allow_unstable_option(_DESIGN) = False,
    theta0: theta0_option("place-poles", _RUN) = None,
    push: _PUSH = None,
    push_size: _PUSH_SIZE = None,
    ref: Annotated[
        RefKind,
        typer.Option(
            help="Cart reference: none (balance at 0) or sine (one run per --omega).",
            rich_help_panel=_RUN,
        ),
    ] = RefKind.none,
    amp: quantity_option(
        "--amp",
        units.LENGTH,
        "Sine amplitude.",
        default=f"{load_sheet('place-poles')['sine']['amp']:g}m",
        panel=_RUN,
    ) = None,
    omega: quantity_list_option(
        "--omega",
        units.ANGULAR_FREQUENCY,
        "Sine frequencies, e.g. 1,2,5rad/s.",
        load_sheet("place-poles")["sine"]["omegas"],
        panel=_RUN,
    ) = None,
    velocity: Annotated[
        Velocity | None,
        typer.Option(
            help="Velocity source: filtered derivatives or the observer. "
            f"{shown('place-poles', 'velocity')}",
            rich_help_panel=_RUN,
        ),
    ] = None,
    bode: Annotated[
        Path | None,
        typer.Option(
            metavar="FILE.png",
            help="Save the Bode figure of the closed loop r1 -> x: the model's gain and "
            "phase from 0.1 to 100 rad/s, with the measured points of the --ref sine runs.",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
) -> LabResult:
    """Full-state feedback by pole placement on the balancing pendulum (Lab 6a).

    K by Ackermann places eig(A - B K); u = K (r - x). The run balances from upright
    (the encoders are zeroed upright), with taps if asked, or tracks a sine reference
    of the cart at each frequency and compares measured gain and phase of x with the
    model's frequency response.

    Examples:

      labcli place-poles --no-run --json

      labcli place-poles --poles -1.9+10j,-1.9-10j,-1.6+3j,-1.6-3j --push 3s,6s

      labcli place-poles --ref sine --amp 0.1m --omega 1,2,5 --bode bode.png

      labcli place-poles --ref sine --no-run --bode bode.png      (the pre-lab figure)
    """
    from labcli.labs.place_poles import run_place_poles

    check_figure_path(bode, "--bode")
    opts = common.run_options([("--bode", bode)])
    result = run_place_poles(
        opts,
        poles=poles,
        allow_unstable=allow_unstable,
        theta0=theta0,
        push=flat(push),
        push_size=push_size,
        ref=ref.value,
        amp=amp,
        omegas=flat(omega),
        velocity=velocity.value if velocity else None,
    )
    if bode is not None:
        from labcli.labs.place_poles import bode as bode_of
        from labcli.plotting import save

        save(bode_of(result.recording or result.preview), bode, option="--bode")
        result.notes.append(f"Bode figure saved to {bode}")
    return result


@lab_command(summary=_print_observer)
def observer(
    common: Common,
    poles: Annotated[
        str | None,
        typer.Option(
            metavar="P1,P2,P3,P4",
            help=f"Observer poles, eig(A - L C). {shown('observer', 'poles')}",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
    k_poles: Annotated[
        str | None,
        typer.Option(
            metavar="P1,P2,P3,P4",
            help=f"Poles of the state feedback K during the run. {shown('observer', 'k_poles')}",
            rich_help_panel=_DESIGN,
        ),
    ] = None,
    allow_unstable: allow_unstable_option(_DESIGN) = False,
    theta0: theta0_option("observer", _RUN) = None,
) -> LabResult:
    """A Luenberger observer for the balancing pendulum (Lab 6b).

    L places eig(A - L C); with two outputs L is not unique and the method used is
    reported. The prediction gives the estimation error from x(0) = (0.1 m, 0, 5 deg,
    0) with x_hat(0) = 0; the run balances on the observer's estimates and compares
    their noise with the numerical-derivative velocities.

    Examples:

      labcli observer --no-run

      labcli observer --poles -10+15j,-10-15j,-12+17j,-12-17j --json
    """
    from labcli.labs.observer import run_observer

    opts = common.run_options()
    result = run_observer(
        opts,
        poles=poles,
        k_poles=k_poles,
        allow_unstable=allow_unstable,
        theta0=theta0,
    )
    return result


@lab_command(summary=_print_lqr)
def lqr(
    common: Common,
    q1: weight_option("q1", "x (over xs^2)", "lqr", _DESIGN) = None,
    q2: weight_option("q2", "xdot (over vs^2)", "lqr", _DESIGN) = None,
    q3: weight_option("q3", "theta (over ts^2)", "lqr", _DESIGN) = None,
    q4: weight_option("q4", "thetadot (over ws^2)", "lqr", _DESIGN) = None,
    r: weight_option("r", "u (over us^2)", "lqr", _DESIGN) = None,
    xs: quantity_option("--xs", units.LENGTH, "Scale of x.", "lqr", panel=_DESIGN) = None,
    vs: quantity_option(
        "--vs", units.NUMBER, "Scale of xdot, in m/s.", "lqr", metavar="M/S", panel=_DESIGN
    ) = None,
    ts: quantity_option("--ts", units.ANGLE, "Scale of theta.", "lqr", panel=_DESIGN) = None,
    ws: quantity_option(
        "--ws", units.ANGULAR_FREQUENCY, "Scale of thetadot.", "lqr", panel=_DESIGN
    ) = None,
    us: quantity_option("--us", units.VOLTAGE, "Scale of u.", "lqr", panel=_DESIGN) = None,
    step: quantity_option(
        "--step", units.LENGTH, "Step of the cart reference during the run.", "lqr", panel=_RUN
    ) = None,
    theta0: theta0_option("lqr", _RUN) = None,
) -> LabResult:
    """The linear-quadratic regulator on the balancing pendulum (Lab 6c).

    Q = diag(q1/xs^2, q2/vs^2, q3/ts^2, q4/ws^2), R = r/us^2. The prediction starts
    the linear model at x(0) = (0.3 m, 0, 0.05 rad, 0), state known, no saturation;
    the run balances on an observer, then steps the cart reference with the 6 V
    limit.

    Examples:

      labcli lqr --q1 1 --q3 1 --r 1 --no-run

      labcli lqr --q1 10

      labcli lqr --r 10 --step 0.2m --json
    """
    from labcli.labs.lqr import run_lqr

    opts = common.run_options()
    weights = {
        "q1": q1,
        "q2": q2,
        "q3": q3,
        "q4": q4,
        "r": r,
        "xs": xs,
        "vs": vs,
        "ts": ts,
        "ws": ws,
        "us": us,
    }
    result = run_lqr(opts, weights, step=step, theta0=theta0)
    return result
