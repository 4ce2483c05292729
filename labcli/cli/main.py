"""The ``labcli`` entry point: the app, its commands, and one-line errors.

Errors the user can fix (a bad value, a missing file) print one line and exit 2; a
failure while running prints one line and exits 1; nothing a user does should show a
traceback (set LABCLI_DEBUG=1 to see one for an internal error).
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Annotated

import typer

from labcli import __version__
from labcli.cli import hardware, params, saved, show

HELP = (
    "The Quanser IP02 control labs from one command: design on the model, run on the "
    "virtual IP02 (default) or the real rig, record the run in an HDF5 file, and print "
    "what the model predicted beside what was measured.\n\n"
    "Quantities take units (0.15m, 15cm, 11in, 3s, 500ms, 15deg, 2rad/s, 1Hz, 4.5%); "
    "a bare number is SI."
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"labcli {__version__}")
        raise typer.Exit()


def build_app() -> typer.Typer:
    """The ``labcli`` app: one command per lab of the registry, then the saved-run and
    hardware commands."""
    from labcli.cli.options import register_lab
    from labcli.labs.registry import all_labs

    app = typer.Typer(
        name="labcli",
        help=HELP,
        no_args_is_help=True,
        add_completion=True,
        pretty_exceptions_enable=False,
        context_settings={"help_option_names": ["-h", "--help"]},
    )

    @app.callback()
    def root(
        version: Annotated[
            bool,
            typer.Option(
                "--version", callback=_version, is_eager=True, help="Print the version and exit."
            ),
        ] = False,
    ) -> None:
        """labcli: the IP02 labs."""

    for lab in all_labs():
        register_lab(app, lab)
    show.register(app)
    saved.register(app)
    hardware.register(app)
    params.register(app)
    _stoppable(app)
    return app


def _stoppable(app: typer.Typer) -> None:
    """Let a stop signal's reason through every command (see :class:`Stopped`)."""
    import functools

    from labcli.errors import Stopped

    def wrap(func):
        @functools.wraps(func)
        def command(*args, **kwargs):
            try:
                return func(*args, **kwargs)
            except KeyboardInterrupt as exc:
                reason = getattr(exc, "reason", None) or "interrupted by the user (Ctrl-C)"
                raise Stopped(reason) from None

        return command

    for info in app.registered_commands:
        info.callback = wrap(info.callback)
    for group in app.registered_groups:
        _stoppable(group.typer_instance)


def _terminate(signum: int, frame: object) -> None:
    from labcli.runner import Interrupted

    raise Interrupted(f"terminated by signal {signal.Signals(signum).name}")


def _fail(message: str, code: int) -> None:
    prog = "labcli"
    sys.stderr.write(f"{prog}: error: {message}\n")
    sys.exit(code)


def main(argv: list[str] | None = None) -> None:
    """Run the CLI with ``argv`` (default: ``sys.argv[1:]``)."""
    import warnings

    from labcli.errors import LabcliError, Stopped

    for stop in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(stop, _terminate)
    # numbers the user gave are checked where they enter; a numerical library's warning on
    # the way (an overflow in a design that is then refused) is not for the user to read
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    warnings.filterwarnings("ignore", module=r"(numpy|scipy|control|matplotlib)(\..*)?")
    try:
        code = build_app()(args=argv, prog_name="labcli", standalone_mode=False)
    except Stopped as exc:
        sys.stderr.write(f"labcli: interrupted: {exc}\n")
        sys.exit(130)
    except LabcliError as exc:
        _fail(str(exc), exc.exit_code)
    except KeyboardInterrupt as exc:
        reason = getattr(exc, "reason", None)
        sys.stderr.write(f"labcli: interrupted{': ' + reason if reason else ''}\n")
        sys.exit(130)
    except Exception as exc:  # noqa: BLE001 - decide below whether it is a usage error
        if hasattr(exc, "exit_code") and hasattr(exc, "format_message"):
            # Typer's usage errors (bad option value, missing argument, unknown option)
            message = exc.format_message().replace("\n", " ").replace("Value error, ", "")
            if not message.strip():  # a command group given no command: its help was shown
                sys.exit(0)
            _fail(message, int(exc.exit_code))
        if type(exc).__name__ == "Abort":  # Ctrl-C at a prompt
            sys.stderr.write("labcli: aborted\n")
            sys.exit(130)
        if os.environ.get("LABCLI_DEBUG"):
            raise
        _fail(
            f"internal error: {type(exc).__name__}: {exc} (set LABCLI_DEBUG=1 for the "
            "traceback, and please report it)",
            1,
        )
    sys.exit(code if isinstance(code, int) else 0)
