"""``labcli hardware check``: the bring-up check of a rig, before its first closed loop."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from labcli import units
from labcli.cli.options import force_option, json_option, quantity


def register(app: typer.Typer) -> None:
    """Add the ``hardware`` command group to the app."""
    group = typer.Typer(
        help="The Quanser board: the bring-up check of a new rig.", no_args_is_help=True
    )
    app.add_typer(group, name="hardware")

    @group.command("check")
    def check(
        duration: Annotated[
            float,
            typer.Option(
                parser=quantity(units.TIME),
                metavar="TIME",
                help="How long the encoders are watched while you move them by hand.",
            ),
        ] = 2.0,
        pulse: Annotated[
            float | None,
            typer.Option(
                parser=quantity(units.VOLTAGE),
                metavar="VOLTS",
                help="Also drive the motor with this voltage (at most 2V) to check that a "
                "positive voltage moves the cart toward +x. Off unless given.",
            ),
        ] = None,
        pulse_duration: Annotated[
            float,
            typer.Option(
                parser=quantity(units.TIME), metavar="TIME", help="How long the pulse lasts."
            ),
        ] = 0.05,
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
        save_params: Annotated[
            Path | None,
            typer.Option(
                metavar="FILE",
                help="Write the parameters with every wrong sign (and amplifier gain) corrected.",
            ),
        ] = None,
        timing: Annotated[
            float,
            typer.Option(
                parser=quantity(units.TIME),
                metavar="TIME",
                help="How long the closing timing test runs at 1 kHz, the motor at 0 V: "
                "what this PC achieves (p99 tick, stale ticks, priority). 0s skips it.",
            ),
        ] = 10.0,
        force: force_option("the --save-params file") = False,
        yes: Annotated[bool, typer.Option("--yes", "-y", help="Do not wait for Enter.")] = False,
        json_out: json_option() = False,
    ) -> None:
        """Check a rig before its first closed-loop run: the board, its watchdog, the
        direction of each encoder, and (with --pulse) the motor's direction and gain.

        You move the cart toward +x and tilt the pendulum's top toward +x by hand; labcli
        compares the directions the encoders counted with the signs in the parameters. With
        --pulse it drives the centred cart for 50 ms and checks that it moved toward +x,
        then pulses of that voltage and half of it both ways measure the actuator's gain
        against the parameters' (friction cancels): an amplifier of another gain
        (rig.amplifier_gain) or counts per metre off by 2 or 4 (rig.cart_counts_per_m)
        fail. A wrong key is named with its value; --save-params writes the corrected
        file. Exit status 1 when a check fails.

        Examples:

          labcli hardware check

          labcli hardware check --pulse 1V --save-params my-rig.toml

          labcli hardware check --board q8_usb --board-id 0 --json
        """
        import json

        from labcli.backends import check_hardware
        from labcli.errors import UsageError
        from labcli.outputs import check_output
        from labcli.params import dump_params, load_params

        if not 0 < duration <= 600:
            raise UsageError(f"--duration: the check lasts (0, 600] s, got {duration:g} s")
        if not 0 <= timing <= 600:
            raise UsageError(f"--timing: the timing test lasts [0, 600] s, got {timing:g} s")
        p = load_params(params)
        if save_params is not None:
            from labcli.cli.options import read_by_every_command
            from labcli.outputs import check_distinct

            check_distinct([("--save-params", save_params)], read_by_every_command(params))
            check_output(save_params, "--save-params", force)
        result = check_hardware(
            p,
            duration,
            pulse=pulse,
            pulse_duration=pulse_duration,
            board_type=board,
            board_id=board_id,
            ask=None if yes else _ask,
            timing=timing,
        )
        if save_params is not None:
            _save(p, result, save_params, dump_params)
        if json_out:
            typer.echo(json.dumps(result.to_dict(), indent=2))
        else:
            _print(result, save_params)
        if result.status != "pass":
            raise typer.Exit(1)


def _ask(instruction: str) -> None:
    from labcli.runner import Interrupted

    sys.stderr.write(f"{instruction[0].upper()}{instruction[1:]}; press Enter to start: ")
    sys.stderr.flush()
    if not sys.stdin.readline():
        sys.stderr.write("\n")
        raise Interrupted("no answer at the prompt (end of input)")


def _save(params: Any, result: Any, path: Path, dump_params: Any) -> None:
    """Write the corrected file: one labcli loads, whose limit at the motor is never
    above the original's (an amplifier found weaker than the file says lowers
    ``rig.vmax`` to what the converter can give through it, never raises it)."""
    import dataclasses

    from labcli.errors import RunAborted
    from labcli.params import ParamsError, parse_params

    changes = {k.split(".", 1)[1]: v for k, v in result.fixes.items()}
    rig = dataclasses.replace(params.rig, **changes)
    sources = {key: "corrected by labcli hardware check" for key in result.fixes}
    reach = rig.dac_range * abs(rig.amplifier_gain)
    if rig.vmax > reach:
        rig = dataclasses.replace(rig, vmax=float(f"{reach:.3g}"))
        sources["rig.vmax"] = (
            f"lowered by labcli hardware check to what the +/-{rig.dac_range:g} V converter "
            f"gives through the amplifier's gain {rig.amplifier_gain:g}"
        )
    fixed = params.replace(rig=rig)
    text = dump_params(fixed, sources)
    try:
        parse_params(text, str(path))
    except ParamsError as exc:  # never written: a file labcli would refuse
        raise RunAborted(f"--save-params: the corrected file was not written: {exc}") from None
    from labcli.outputs import write_replacing

    write_replacing(path, lambda p: p.write_text(text, encoding="utf-8"), "--save-params")


def _print(result: Any, saved: Path | None) -> None:
    from labcli.cli.output import console

    out = console()
    w = result.watchdog
    out.print(f"board {result.board} {result.board_id}: open", markup=False)
    out.print(
        "watchdog: "
        + (
            f"armed; on expiry analog outputs {w['analog']} go to 0 V"
            + (
                f", digital outputs {w['digital'][0]}-{w['digital'][-1]} tristate"
                if w["digital"]
                else ""
            )
            if w.get("analog")
            else "not armed"
        ),
        markup=False,
    )
    for enc in result.encoders.values():
        verdict = {True: "as the parameters say", False: "WRONG", None: "no movement seen"}
        out.print(
            f"{enc.name} encoder (channel {enc.channel}): counted {enc.direction} "
            f"({enc.first} -> {enc.last}); {verdict[enc.direction_ok]}",
            markup=False,
        )
    if result.pulse is not None:
        pl = result.pulse
        ratio = "-" if pl["gain_ratio"] is None else f"{pl['gain_ratio']:.2f}"
        out.print(
            f"motor: {pl['volts']:g} V for {pl['duration'] * 1000:g} ms moved the cart "
            f"{pl['moved'] * 1000:.1f} mm (model {pl['predicted'] * 1000:.1f} mm, ratio {ratio})",
            markup=False,
        )
        ident = pl.get("identified")
        if ident:
            out.print(
                f"motor: identify's cart stage fits an actuator gain of "
                f"{ident['actuator_gain']:.3g} ({ident['ratio']:.2f} times the file's "
                f"{ident['file_actuator_gain']:g}) and rig.motor_sign = {ident['motor_sign']}",
                markup=False,
            )
    else:
        out.print("motor: not driven (--pulse 1V checks its direction)", markup=False)
    if result.timing is not None:
        from labcli.backends.priority import summary

        tm = result.timing
        out.print(
            f"PC timing at {tm['rate']:g} Hz for {tm['seconds']:g} s (the motor at 0 V): tick "
            f"p99 {tm['tick_p99'] * 1e6:.0f} us, max {tm['tick_max'] * 1e6:.0f} us; "
            f"{tm['stale_ticks']} stale tick(s) of {tm['ticks']} ({tm['acted_share']:.1%} "
            f"acted on), worst lag {tm['max_lag'] * 1000:.2g} ms; {summary(tm['priority'])}",
            markup=False,
            soft_wrap=True,
        )
    for note in result.notes:
        out.print(f"note: {note}", markup=False)
    for problem in result.problems:
        console(stderr=True).print(f"problem: {problem}", markup=False, soft_wrap=True)
    if saved is not None:
        out.print(f"parameters saved to {saved}", markup=False)
    out.print(f"check {'passed' if result.status == 'pass' else 'FAILED'}", markup=False)
