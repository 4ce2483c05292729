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
        rich_markup_mode=None,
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
    _one_default_style(app)
    return app


#: the metavar of a value by its type, where the option names none
_METAVARS = {int: "N", float: "NUMBER", str: "TEXT"}
#: a default as one would type it, by the option's metavar (the value is in SI)
_UNITS = {
    "TIME": lambda v: f"{v * 1000:g}ms" if 0 < v < 1 else f"{v:g}s",
    "PERCENT": lambda v: f"{v:g}%",  # held in percent
    "VOLTS": lambda v: f"{v:g}V",
    "LENGTH": lambda v: f"{v:g}m",
    "HZ": lambda v: f"{v:g}Hz",
}


def _one_default_style(app: typer.Typer) -> None:
    """Every option's default in one style, ``(default: 0)`` at the end of its help, and
    a metavar that names the value (``N``, ``FILE``), none for a flag: Typer's own
    ``[default: ...]`` shows the value as Python holds it (``0.005`` for 5 ms), which
    is not always what one would type."""
    import inspect
    import typing
    from enum import Enum
    from pathlib import Path

    for info in app.registered_commands:
        func = inspect.unwrap(info.callback)
        try:
            hints = typing.get_type_hints(func, include_extras=True)
        except Exception:
            hints = {}
        if hints:
            # Typer evaluates string annotations again (new option objects): hand it these
            info.callback.__annotations__ = {**hints}
            func.__annotations__ = {**hints}
        for param in inspect.signature(info.callback).parameters.values():
            annotation = hints.get(param.name, param.annotation)
            if typing.get_origin(annotation) is not typing.Annotated:
                continue
            kind, *extras = typing.get_args(annotation)
            option = next((e for e in extras if hasattr(e, "show_default")), None)
            if option is None:
                continue
            default = param.default
            is_option = type(option).__name__ == "OptionInfo"
            if kind is bool and option.metavar is None and is_option:
                option.metavar = ""  # a flag takes no value
            elif option.metavar is None and is_option:
                base = next((t for t in typing.get_args(kind) if t is not type(None)), kind)
                if isinstance(base, type) and issubclass(base, Path):
                    option.metavar = "PATH"
                elif isinstance(base, type) and issubclass(base, Enum):
                    option.metavar = "|".join(str(m.value) for m in base)
                else:
                    option.metavar = _METAVARS.get(base, option.metavar)
            help_text = option.help or ""
            if option.show_default is True:
                option.show_default = False
                shown = None
                if isinstance(default, Enum):
                    shown = str(default.value)
                elif isinstance(default, bool):
                    shown = None  # a flag is off unless given
                elif isinstance(default, int | float) and option.metavar in _UNITS:
                    shown = _UNITS[option.metavar](float(default))
                elif isinstance(default, int | float | str | Path) and default != "":
                    shown = f"{default:g}" if isinstance(default, float) else str(default)
                if shown is not None and "(default" not in help_text:
                    option.help = f"{help_text} (default: {shown})".strip()
    for group in app.registered_groups:
        _one_default_style(group.typer_instance)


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
    from labcli.cli.options import EARLY_LINE

    EARLY_LINE.wipe()  # a lab's first line, if the command never started
    prog = "labcli"
    sys.stderr.write(f"{prog}: error: {message}\n")
    sys.exit(code)


def _ending(argv: list[str] | None) -> None:
    """A stopped labcli is ending already: a further stop signal is ignored, so that a
    second Ctrl-C cannot cut Python's exit short (it would die of the signal, exit -2,
    with a traceback). Only as the program itself (``argv`` None): a caller's process
    keeps its handlers."""
    if argv is None:
        from labcli.interrupts import STOP_SIGNALS

        for stop in STOP_SIGNALS:
            signal.signal(stop, signal.SIG_IGN)


def _stopped_inside(exc: BaseException) -> bool:
    """True if a stop signal's ``KeyboardInterrupt`` caused ``exc`` (a library that turns
    it into an error of its own, as Python's import of an extension does)."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return False


def _command(argv: list[str] | None) -> object:
    """Run the command; whatever happens, the names it held for replacing are let go."""
    from labcli.outputs import release_all

    try:
        return build_app()(args=argv, prog_name="labcli", standalone_mode=False)
    finally:
        release_all()


def main(argv: list[str] | None = None) -> None:
    """Run the CLI with ``argv`` (default: ``sys.argv[1:]``, as the program ``labcli``).

    SIGTERM and SIGHUP stop a command as Ctrl-C does while it runs; called with ``argv``
    (from Python, a test), the caller's handlers are put back when it returns."""
    stops = (signal.SIGTERM, signal.SIGHUP)
    previous = {stop: signal.getsignal(stop) for stop in stops}
    for stop in stops:
        signal.signal(stop, _terminate)
    try:
        _main(argv)
    finally:
        if argv is not None:
            for stop, handler in previous.items():
                signal.signal(stop, handler if handler is not None else signal.SIG_DFL)


def _main(argv: list[str] | None) -> None:
    import warnings

    from labcli.errors import LabcliError, Stopped

    # numbers the user gave are checked where they enter; a numerical library's warning on
    # the way (an overflow in a design that is then refused) is not for the user to read
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    warnings.filterwarnings("ignore", module=r"(numpy|scipy|control|matplotlib)(\..*)?")
    from labcli.cli.options import EARLY_LINE
    from labcli.labs.registry import all_labs

    EARLY_LINE.say(sys.argv[1:] if argv is None else list(argv), {lab.name for lab in all_labs()})
    try:
        code = _command(argv)
    except Stopped as exc:
        EARLY_LINE.wipe()
        _ending(argv)
        sys.stderr.write(f"labcli: interrupted: {exc}\n")
        sys.exit(130)
    except LabcliError as exc:
        _fail(str(exc), exc.exit_code)
    except KeyboardInterrupt as exc:
        EARLY_LINE.wipe()
        _ending(argv)
        reason = getattr(exc, "reason", None)
        sys.stderr.write(f"labcli: interrupted{': ' + reason if reason else ''}\n")
        sys.exit(130)
    except Exception as exc:
        EARLY_LINE.wipe()
        if type(exc).__name__ == "NoArgsIsHelpError":  # plain labcli (or a group): its help
            sys.stdout.write(exc.format_message() + "\n")
            sys.exit(0)
        if hasattr(exc, "exit_code") and hasattr(exc, "format_message"):
            # Typer's usage errors (bad option value, missing argument, unknown option)
            message = exc.format_message().replace("\n", " ").replace("Value error, ", "")
            if not message.strip():  # a command group given no command: its help was shown
                sys.exit(0)
            _fail(message, int(exc.exit_code))
        if type(exc).__name__ == "Abort":  # Ctrl-C at a prompt
            _ending(argv)
            sys.stderr.write("labcli: aborted\n")
            sys.exit(130)
        if _stopped_inside(exc):  # a Ctrl-C inside an import becomes an ImportError
            _ending(argv)
            sys.stderr.write("labcli: interrupted: interrupted by the user (Ctrl-C)\n")
            sys.exit(130)
        if os.environ.get("LABCLI_DEBUG"):
            raise
        _fail(
            f"internal error: {type(exc).__name__}: {exc} (set LABCLI_DEBUG=1 for the "
            "traceback, and please report it)",
            1,
        )
    EARLY_LINE.wipe()  # a command that ended before starting its work (its help)
    sys.exit(code if isinstance(code, int) else 0)
