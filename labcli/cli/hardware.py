"""``labcli hardware check``: the board and its encoders, without driving the motor."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from labcli import units
from labcli.cli.options import quantity


def register(app: typer.Typer) -> None:
    """Add the ``hardware`` command group to the app."""
    group = typer.Typer(
        help="The Quanser board: checks that never drive the motor.", no_args_is_help=True
    )
    app.add_typer(group, name="hardware")

    @group.command("check")
    def check(
        duration: Annotated[
            float,
            typer.Option(
                parser=quantity(units.TIME), metavar="TIME", help="How long to read the encoders."
            ),
        ] = 2.0,
        params: Annotated[
            Path | None, typer.Option(metavar="FILE", help="Parameters file (board and wiring).")
        ] = None,
        board: Annotated[
            str | None,
            typer.Option(metavar="TYPE", help="HIL board type. (default: from the parameters)"),
        ] = None,
        board_id: Annotated[
            str | None,
            typer.Option(metavar="ID", help="HIL board identifier. (default: from the parameters)"),
        ] = None,
        yes: Annotated[bool, typer.Option("--yes", "-y", help="Do not wait for Enter.")] = False,
        json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    ) -> None:
        """Open the board and watch both encoders while you move the cart and pendulum.

        Writes 0 V and never drives the motor. Reports, per encoder, whether it counted
        and in which direction.

        Example: labcli hardware check --board q8_usb --board-id 0
        """
        import json

        from labcli.backends import check_hardware
        from labcli.cli.output import console
        from labcli.errors import UsageError
        from labcli.params import load_params

        if not 0 < duration <= 600:
            raise UsageError(f"--duration: the check lasts (0, 600] s, got {duration:g} s")
        p = load_params(params)
        if not yes:
            typer.prompt(
                f"Move the cart and the pendulum by hand during the next "
                f"{duration:g} s. Press Enter to start",
                default="",
                show_default=False,
                err=True,
            )
        reports = check_hardware(p, duration, board_type=board, board_id=board_id)
        if json_out:
            typer.echo(
                json.dumps(
                    {
                        "board": board or p.rig.board_type,
                        "board_id": board_id or p.rig.board_id,
                        "encoders": [r.to_dict() for r in reports],
                    },
                    indent=2,
                )
            )
            return
        out = console()
        for r in reports:
            what = (
                f"counts {r.direction} ({r.first} -> {r.last}, range {r.low}..{r.high})"
                if r.counting
                else "no counts seen: is it connected, and did it move?"
            )
            out.print(f"{r.name} encoder (channel {r.channel}): {what}", markup=False)
        out.print("motor: 0 V written, never driven")
