"""Options shared by every lab command, defined once, and what every lab command does.

A lab command is written as a function of its own options plus ``common: Common`` that
returns the lab's :class:`~labcli.experiment.LabResult`, marked with :func:`lab_command`.
:func:`register_lab` adds it to the app under the lab's name with ``--backend``,
``--params``, ``--rate``, ``--duration``, ``--realtime``, ``--seed``, ``--yes``,
``--no-run``, ``--board``, ``--board-id``, ``--out``, ``--no-save``, ``--json`` and
``--plot``, their defaults in the help taken from the lab's sheet, and owns what follows
the lab's work for every lab: the prompt before a run on a real rig, the figure of
``--plot``, the design block and the table of predicted against measured, or the JSON.
"""

from __future__ import annotations

import inspect
import math
import os
import shlex
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from labcli import units
from labcli.backends import BACKENDS, DEFAULT_BACKEND
from labcli.errors import UsageError

#: figure formats matplotlib writes (``--plot``)
FIGURE_FORMATS = ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


def _parser(parse_text: Callable[[str, units.Kind], Any], kind: units.Kind, suffix: str) -> Any:
    """A Typer parser: ``parse_text(text, kind)``, a UsageError as Typer's BadParameter."""

    def parse(text: str) -> Any:
        try:
            return parse_text(text, kind)
        except UsageError as exc:
            raise typer.BadParameter(str(exc)) from None

    parse.__name__ = kind.name.replace(" ", "_") + suffix
    return parse


def quantity(kind: units.Kind) -> Callable[[str], float]:
    """A Typer parser for a quantity of ``kind`` (``--step 15cm`` -> 0.15)."""

    def parse_one(text: str, kind: units.Kind) -> float:
        if isinstance(text, int | float):  # a default, already SI
            return float(text)
        return units.parse_quantity(text, kind)

    return _parser(parse_one, kind, "")


def quantity_list(kind: units.Kind) -> Callable[[str], list[float]]:
    """A Typer parser for a comma list or ``start:stop:step`` range of quantities."""
    return _parser(units.parse_range, kind, "_list")


def quantity_band(kind: units.Kind) -> Callable[[str], tuple[float, float]]:
    """A Typer parser for a band ``low:high`` of quantities (``--chirp 0.5:20rad/s``)."""
    return _parser(units.parse_band, kind, "_band")


def percent() -> Callable[[str], float]:
    """A Typer parser for a percentage (``4.5%`` -> 4.5); a bare number is a ratio
    (``0.045`` -> 4.5), and a bare number above 1 is refused as ambiguous."""

    def parse(text: str) -> float:
        if isinstance(text, int | float):  # a default, already in percent
            return float(text)
        try:
            value = units.parse_quantity(text, units.RATIO)
        except UsageError as exc:
            raise typer.BadParameter(str(exc)) from None
        if "%" not in text and abs(value) > 1:
            raise typer.BadParameter(
                f"{text!r} is ambiguous: write {text}% for a percentage (a bare number is a "
                f"ratio, e.g. 0.045 for 4.5%)"
            )
        return value * 100.0

    parse.__name__ = "percentage"
    return parse


def flat(values: list | None) -> list[float] | None:
    """A list option parsed as ranges (Typer hands a list of lists) made flat."""
    if values is None:
        return None
    out: list[float] = []
    for v in values:
        out.extend(v if isinstance(v, list) else [v])
    return out


#: the metavar of an option by the name of the kind of its quantity
_KIND_METAVARS = {
    "length": "LENGTH",
    "time": "TIME",
    "angle": "ANGLE",
    "angular frequency": "RAD/S",
    "frequency": "HZ",
    "voltage": "VOLTS",
    "ratio": "PERCENT",
    "number": "NUMBER",
}


def quantity_option(
    flag: str,
    kind: units.Kind,
    help: str,
    lab: str | None = None,
    key: str | None = None,
    metavar: str | None = None,
    panel: str | None = None,
    default: str | None = None,
) -> Any:
    """An option taking one quantity of ``kind`` (``--step 15cm``), None when not given.

    Its help ends with the default: ``default`` as given, else ``lab``'s sheet's
    ``[defaults] key`` (``key`` defaults to the flag's name) as a user would type it.
    """
    if default is not None:
        help = f"{help} (default: {default})"
    elif lab is not None:
        help = f"{help} {shown(lab, key or flag.lstrip('-').replace('-', '_'), kind)}"
    return Annotated[
        float | None,
        typer.Option(
            flag,
            parser=quantity(kind),
            metavar=metavar or _KIND_METAVARS.get(kind.name, "VALUE"),
            help=help,
            rich_help_panel=panel,
        ),
    ]


def quantity_list_option(
    flag: str,
    kind: units.Kind,
    help: str,
    default: list[float] | None = None,
    metavar: str = "LIST",
    panel: str | None = None,
) -> Any:
    """An option taking a comma list or ``start:stop:step`` range of quantities of
    ``kind`` (``--omega 1,2,5rad/s``), its default (SI values) said in the help."""
    if default is not None:
        help = f"{help} (default: {','.join(f'{v:g}' for v in default)}{kind.si_unit})"
    return Annotated[
        list[float] | None,
        typer.Option(
            flag,
            parser=quantity_list(kind),
            metavar=metavar,
            help=help,
            rich_help_panel=panel,
        ),
    ]


def force_option(what: str) -> Any:
    """``--force``: replace ``what`` if it exists (without it an existing file is kept)."""
    return Annotated[bool, typer.Option("--force", help=f"Overwrite {what} if it exists.")]


def json_option(what: str = "JSON") -> Any:
    """``--json``: print ``what`` on standard output instead of the tables."""
    return Annotated[bool, typer.Option("--json", help=f"Print {what}.")]


def jobs_option(what: str, default: int) -> Any:
    """``--jobs``/``-j``: how many processes do ``what``."""
    return Annotated[
        int, typer.Option("--jobs", "-j", min=1, help=f"Processes {what}. (default: {default})")
    ]


def os_max_option(note: str, panel: str | None = None) -> Any:
    """The ``--os-max`` overshoot limit, with a note on its default or its effect."""
    return Annotated[
        float | None,
        typer.Option(
            "--os-max",
            parser=percent(),
            metavar="PERCENT",
            help=f"Overshoot limit (e.g. 4.5%). {note}",
            rich_help_panel=panel,
        ),
    ]


def tr_max_option(note: str, panel: str | None = None) -> Any:
    """The ``--tr-max`` rise-time limit, with a note on its default or its effect."""
    return Annotated[
        float | None,
        typer.Option(
            "--tr-max",
            parser=quantity(units.TIME),
            metavar="TIME",
            help=f"Rise-time limit (e.g. 0.5s). {note}",
            rich_help_panel=panel,
        ),
    ]


def theta0_option(lab: str, panel: str | None = None) -> Any:
    """``--theta0``: the angle the virtual pendulum is released at (default: the lab's)."""
    return Annotated[
        float | None,
        typer.Option(
            "--theta0",
            parser=quantity(units.ANGLE),
            metavar="ANGLE",
            help="Angle the pendulum is released at (simulator). "
            f"{shown(lab, 'theta0', units.ANGLE)}",
            rich_help_panel=panel,
        ),
    ]


def push_options(lab: str, example: str, panel: str | None = None) -> tuple[Any, Any]:
    """``--push`` (times of taps on the virtual pendulum) and ``--push-size`` (the change
    of its rate a tap gives, default from ``lab``'s sheet)."""
    times = Annotated[
        list[float] | None,
        typer.Option(
            parser=quantity_list(units.TIME),
            metavar="TIMES",
            help=f"Tap the pendulum at these times, e.g. {example} (simulator; on the rig, "
            "push by hand).",
            rich_help_panel=panel,
        ),
    ]
    size = Annotated[
        float | None,
        typer.Option(
            parser=quantity(units.ANGULAR_FREQUENCY),
            metavar="RATE",
            help="Change of the pendulum's rate a tap gives. "
            f"{shown(lab, 'push_size', units.ANGULAR_FREQUENCY)}",
            rich_help_panel=panel,
        ),
    ]
    return times, size


def design_model_option(panel: str | None = None) -> Any:
    """``--design-model linear|limited|rig|robust``: whose answer a search runs."""
    return Annotated[
        str,
        typer.Option(
            metavar="linear|limited|rig|robust",
            help="Whose answer --search takes: the course's linear model; the limited "
            "model (the loop as it runs: sampled, with the voltage limit, on the ideal "
            "rig; both are reported); rig (the params file's own friction, gain and delay, "
            "run on the simulator); or robust (the design most likely to meet the limits "
            "on rigs drawn from --scatter, with its odds). (default: linear)",
            rich_help_panel=panel,
        ),
    ]


def robust_options(panel: str | None = None) -> tuple[Any, Any]:
    """``--robust N`` and ``--scatter KEY=LOW:HIGH|KEY=PCT%`` (repeatable): the robust
    search's rigs and what is not known about them."""
    rigs = Annotated[
        int | None,
        typer.Option(
            "--robust",
            metavar="N",
            help="Rigs the robust search draws (--design-model robust). (default: 400)",
            rich_help_panel=panel,
        ),
    ]
    scatter = Annotated[
        list[str] | None,
        typer.Option(
            "--scatter",
            metavar="KEY=LOW:HIGH|KEY=PCT%",
            help="What is not known about the rig, for --design-model robust: a key's "
            "range (sim.actuator_gain=1.2:1.6) or share of its value (plant.M=10%), each "
            "uniform; repeat for more keys. (default: the interval = [low, high] of each "
            "key of the params file that has one)",
            rich_help_panel=panel,
        ),
    ]
    return rigs, scatter


def allow_unstable_option(panel: str | None = None) -> Any:
    """``--allow-unstable``: accept poles in the right half-plane."""
    return Annotated[
        bool,
        typer.Option(
            "--allow-unstable", help="Accept poles in the right half-plane.", rich_help_panel=panel
        ),
    ]


def weight_option(name: str, what: str, lab: str, panel: str | None = None) -> Any:
    """An LQR weight option, e.g. ``--q1``, with the default of ``lab``'s sheet."""
    return Annotated[
        float | None,
        typer.Option(
            f"--{name}",
            parser=quantity(units.NUMBER),
            help=f"Weight of {what}. {shown(lab, name)}",
            rich_help_panel=panel,
        ),
    ]


#: where a lab runs: one choice per entry of the backend table
BackendName = StrEnum("BackendName", {name: name for name in BACKENDS})  # type: ignore[misc]


def shown(lab: str, key: str, kind: units.Kind | None = None) -> str:
    """``(default: 2deg)``: a default of the lab's sheet, as a user would type it."""
    from labcli.sheets import default

    value = default(lab, key)
    if isinstance(value, list):
        return f"(default: {','.join(str(v) for v in value)})"
    if kind is units.ANGLE:
        return f"(default: {math.degrees(value):.4g}deg)"
    if kind is units.RATIO:
        return f"(default: {value * 100:g}%)"
    unit = kind.si_unit if kind is not None else ""
    return (
        f"(default: {value:g}{unit})" if isinstance(value, int | float) else f"(default: {value})"
    )


def check_figure_path(path: Path | None, option: str = "--plot") -> None:
    """Refuse a figure file matplotlib cannot write, before anything runs."""
    if path is None:
        return
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in FIGURE_FORMATS:
        raise UsageError(
            f"{option}: cannot write a figure as {path.name!r}; use a file ending in "
            + ", ".join(f".{f}" for f in FIGURE_FORMATS[:3])
            + " (or another matplotlib format)"
        )
    if path.parent != Path("") and not path.parent.is_dir():
        raise UsageError(f"{option}: the folder {path.parent} does not exist")


def read_by_every_command(params: str | Path | None = None) -> list[tuple[str, Path]]:
    """The files a lab command reads: its ``--params`` file (or the shipped ip02), and
    the lab sheets and parameter files labcli ships (no output may be one of them)."""
    from labcli.params import params_file
    from labcli.resources import lab_sheet_folder, shipped_params

    shipped = [("a file labcli ships", p) for p in shipped_params().values()]
    sheets = [("a lab sheet labcli ships", p) for p in sorted(lab_sheet_folder().glob("*.toml"))]
    return [("--params", params_file(params)), *shipped, *sheets]


@dataclass
class Common:
    """The shared options of a lab command, as given."""

    backend: BackendName
    params: Path | None
    rate: float | None
    duration: float | None
    realtime: bool
    seed: int
    yes: bool
    no_run: bool
    out: Path | None
    no_save: bool
    json: bool
    plot: Path | None
    board: str | None = None
    board_id: str | None = None
    force: bool = False
    no_watchdog: bool = False
    keep_going: bool = False
    max_lag: float = 0.005
    centre: bool | None = None
    default_rate: float = 1000.0
    scope: bool = False
    live: Any = None  # the live view of the run, once made
    summary: Callable[[Any], None] | None = None  # prints the lab's design block
    announced: bool = False  # the design block is printed already (before the run)

    def run_options(self, outputs: Sequence[tuple[str, Path | None]] = ()) -> Any:
        """Validate and turn into the library's :class:`~labcli.experiment.RunOptions`.

        ``outputs`` are the lab's own files (``--rlocus``, ``--save-params``...): each is
        checked with ``--out`` and ``--plot`` (writable, not taken unless ``--force``, no
        input of the command and no other of its outputs) before anything runs."""
        from labcli.experiment import RunOptions, check_shared
        from labcli.outputs import check_distinct, check_output
        from labcli.params import load_params

        rate = self.default_rate if self.rate is None else self.rate
        check_shared(rate, self.duration, self.seed, self.max_lag, self.out, self.no_save)
        if self.centre is True and self.backend.value != "quanser":
            raise UsageError(
                "--centre drives the cart of a real rig to the track's centre: it goes with "
                "--backend quanser (the simulator starts centred)"
            )
        check_figure_path(self.plot)
        if self.scope:
            from labcli.cli.scope import check_display

            check_display()
        params = load_params(self.params)
        written = [("--out", None if self.no_run else self.out), ("--plot", self.plot), *outputs]
        check_distinct(written, read_by_every_command(self.params))
        if self.out is not None and not self.no_run:
            check_output(self.out, "--out", self.force, make_parents=True)
            if self.force and not self.no_save and os.path.lexists(self.out):
                from labcli.outputs import hold

                hold(self.out)  # from now until the run replaces it
        for option, path in written[1:]:
            if path is not None:
                check_output(path, option, self.force)
        return RunOptions(
            params=params,
            backend=self.backend.value,
            rate=rate,
            duration=self.duration,
            realtime=self.realtime,
            seed=self.seed,
            yes=self.yes,
            no_run=self.no_run,
            out=self.out,
            no_save=self.no_save,
            command_line=shlex.join(["labcli", *sys.argv[1:]]),
            board=self.board,
            board_id=self.board_id,
            prompt=None if self.yes else ask_at_the_rig,
            force=self.force,
            watchdog=not self.no_watchdog,
            keep_going=self.keep_going,
            max_lag=self.max_lag,
            centre=self.centre,
            predict_rig=self.params is not None,
            prelab=self.plot is not None,
            monitor=self.live_panel(),
            announce=None if self.json else self.announce,
            progress=None if self.json else WorkProgress(),
        )

    def live_panel(self) -> Any:
        """The live view of the run: the panel (:class:`~labcli.cli.live.LivePanel`) in a
        terminal, unless --json; the window of ``--scope``; None when neither."""
        from labcli.backends import backend_class
        from labcli.cli.live import LivePanel, Monitors

        panel = None
        if not self.json and sys.stderr.isatty():
            paced = self.realtime or getattr(backend_class(self.backend.value), "paced", False)
            if paced:  # drawn by a process of its own: nothing competes with the loop
                from labcli.cli.panel_process import PanelProcess

                panel = PanelProcess()
                panel.start()
            else:
                panel = LivePanel()
        scope = None
        if self.scope and not self.no_run:
            from labcli.cli.scope import Scope

            scope = Scope()
        if panel is None and scope is None:
            return None
        self.live = Monitors(panel, scope)
        return self.live

    def announce(self, meta: dict[str, Any]) -> None:
        """Print the design block before the run (``meta``: the run file's attributes)."""
        from labcli.experiment import LabResult

        if self.summary is not None and not self.announced:
            self.summary(LabResult(meta["lab"], meta.get("design") or {}, None))
            sys.stdout.flush()
        self.announced = True


def ask_at_the_rig(run: int, instruction: str) -> None:
    """Ask the person at the rig to get it ready for run ``run`` (0-based), then wait
    for Enter."""
    from labcli.runner import Interrupted

    sys.stderr.write(f"Run {run + 1}: {instruction}; then press Enter to start: ")
    sys.stderr.flush()
    if not sys.stdin.readline():  # end of input: nobody is there to answer
        sys.stderr.write("\n")
        raise Interrupted("no answer at the prompt (end of input)")


_RUN = "Run"
_OUT = "Output"


def _rate_option(note: str) -> tuple[Any, Any]:
    return (
        Annotated[
            float | None,
            typer.Option(
                parser=quantity(units.FREQUENCY),
                metavar="HZ",
                help=f"Control-loop rate (e.g. 1kHz, 500Hz). {note}",
                rich_help_panel=_RUN,
            ),
        ],
        None,
    )


def _duration_option(note: str) -> tuple[Any, Any]:
    return (
        Annotated[
            float | None,
            typer.Option(
                parser=quantity(units.TIME),
                metavar="TIME",
                help=f"Length of the run (e.g. 3s, 500ms). {note}",
                rich_help_panel=_RUN,
            ),
        ],
        None,
    )


COMMON_OPTIONS: dict[str, tuple[Any, Any]] = {
    "backend": (
        Annotated[
            BackendName,
            typer.Option(
                help="Where to run: "
                + ", ".join(f"{name} ({what})" for name, (_, _, what) in BACKENDS.items())
                + ".",
                rich_help_panel=_RUN,
            ),
        ],
        BackendName(DEFAULT_BACKEND),
    ),
    "params": (
        Annotated[
            Path | None,
            typer.Option(
                metavar="FILE",
                help="Parameters file, or a shipped one by name (labcli params list: ip02, "
                "ideal). (default: ip02)",
                rich_help_panel=_RUN,
            ),
        ],
        None,
    ),
    "rate": _rate_option("(default: 1kHz)"),
    "duration": _duration_option("(default: from the lab sheet)"),
    "realtime": (
        Annotated[
            bool, typer.Option(help="Pace the simulator to the wall clock.", rich_help_panel=_RUN)
        ],
        False,
    ),
    "seed": (
        Annotated[int, typer.Option(help="Seed of the simulator's noise.", rich_help_panel=_RUN)],
        0,
    ),
    "yes": (
        Annotated[
            bool,
            typer.Option(
                "--yes",
                "-y",
                help="Answer every prompt with yes (scripted runs).",
                rich_help_panel=_RUN,
            ),
        ],
        False,
    ),
    "no_run": (
        Annotated[
            bool,
            typer.Option(
                "--no-run",
                help="Design and predict only (the pre-lab); nothing runs.",
                rich_help_panel=_RUN,
            ),
        ],
        False,
    ),
    "board": (
        Annotated[
            str | None,
            typer.Option(
                metavar="TYPE",
                help="HIL board type for "
                "--backend quanser, e.g. q4, q8_usb. (default: from the rig parameters)",
                rich_help_panel=_RUN,
            ),
        ],
        None,
    ),
    "board_id": (
        Annotated[
            str | None,
            typer.Option(
                metavar="ID",
                help="HIL board identifier. (default: from the rig parameters, 0)",
                rich_help_panel=_RUN,
            ),
        ],
        None,
    ),
    "no_watchdog": (
        Annotated[
            bool,
            typer.Option(
                "--no-watchdog",
                help="Run on a board whose watchdog cannot put 0 V on the motor (a warning "
                "every run).",
                rich_help_panel=_RUN,
            ),
        ],
        False,
    ),
    "keep_going": (
        Annotated[
            bool,
            typer.Option(
                "--keep-going",
                help="On the board, in a lab of several runs (freq-resp, --run-sweep, "
                "identify --run): go on to the next run after one is aborted (it fell "
                "behind, the supervisor stopped it); by default the lab stops there.",
                rich_help_panel=_RUN,
            ),
        ],
        False,
    ),
    "max_lag": (
        Annotated[
            float,
            typer.Option(
                parser=quantity(units.TIME),
                metavar="TIME",
                help="On the board: the loop never acts on a sample older than this, by the "
                "board's clock; after a pause the older samples are recorded, not acted on "
                "(docs/hardware.md). (default: 5ms)",
                rich_help_panel=_RUN,
            ),
        ],
        0.005,
    ),
    "centre": (
        Annotated[
            bool | None,
            typer.Option(
                "--centre/--no-centre",
                help="On the board, before each run: drive the cart gently to the -x end "
                "stop and back to the track's centre, where the run zeroes its encoder "
                "(a cart left off centre runs into an end stop). (default: the cart labs "
                "do, after a person answers the prompt; with --yes they need one of the "
                "two)",
                rich_help_panel=_RUN,
            ),
        ],
        None,
    ),
    "out": (
        Annotated[
            Path | None,
            typer.Option(
                metavar="FILE",
                help="Run file to write. (default: runs/<date>-<time>-<lab>.h5)",
                rich_help_panel=_OUT,
            ),
        ],
        None,
    ),
    "no_save": (
        Annotated[
            bool, typer.Option("--no-save", help="Do not store the run.", rich_help_panel=_OUT)
        ],
        False,
    ),
    "force": (
        Annotated[
            bool,
            typer.Option(
                "--force",
                help="Replace the --out file and the --plot figure if they exist (each "
                "written beside its name, then renamed; a regular file only).",
                rich_help_panel=_OUT,
            ),
        ],
        False,
    ),
    "json": (
        Annotated[
            bool,
            typer.Option(
                "--json",
                help="Print one JSON document and nothing else on standard output.",
                rich_help_panel=_OUT,
            ),
        ],
        False,
    ),
    "plot": (
        Annotated[
            Path | None,
            typer.Option(
                metavar="FILE",
                help="Save the lab's figure (.png, .svg or .pdf).",
                rich_help_panel=_OUT,
            ),
        ],
        None,
    ),
    "scope": (
        Annotated[
            bool,
            typer.Option(
                "--scope",
                help="Show x, theta and u of the last 5 s in a window while the run goes "
                "(needs a display).",
                rich_help_panel=_OUT,
            ),
        ],
        False,
    ),
}


@dataclass(frozen=True)
class LabCommand:
    """A lab's command: ``func(common=..., **own options) -> LabResult``, the design
    block it prints (``summary(result)``, from ``result.design`` alone: it is printed
    before the run starts) and the tables it prints after the run (``tables(result)``),
    before the table of predicted against measured."""

    func: Callable[..., Any]
    summary: Callable[[Any], None] | None = None
    tables: Callable[[Any], None] | None = None


def lab_command(
    summary: Callable[[Any], None] | None = None,
    tables: Callable[[Any], None] | None = None,
) -> Callable[[Callable[..., Any]], LabCommand]:
    """Mark ``func`` as a lab's command (see :func:`register_lab`)."""

    def decorate(func: Callable[..., Any]) -> LabCommand:
        return LabCommand(func, summary, tables)

    return decorate


def _shared_options(lab: Any) -> dict[str, tuple[Any, Any]]:
    """The shared options with the lab's own defaults in their help."""
    from labcli.sheets import load_sheet

    sheet = load_sheet(lab.name)
    d = sheet.get("defaults", {})
    options = dict(COMMON_OPTIONS)
    if "duration" in d:
        note = f"(default: {d['duration']:g}s)"
    elif "inputs" in sheet:
        note = (
            "(default: by --input: "
            + ", ".join(
                f"{k} {v['duration']:g}s" for k, v in sheet["inputs"].items() if "duration" in v
            )
            + ")"
        )
    else:
        note = "(default: set by the lab's procedure)"
    options["duration"] = _duration_option(note)
    options["rate"] = _rate_option(f"(default: {float(d.get('rate', 1000.0)):g}Hz)")
    return options


def register_lab(app: typer.Typer, lab: Any) -> None:
    """Add ``labcli <lab.name>``: the lab's own options and the shared ones, and the
    epilogue every lab shares."""
    from labcli.sheets import load_sheet

    cmd = lab.load_command()
    if not isinstance(cmd, LabCommand):
        cmd = LabCommand(cmd)
    func = cmd.func
    options = _shared_options(lab)
    default_rate = float(load_sheet(lab.name).get("defaults", {}).get("rate", 1000.0))
    # the parameters' annotations are evaluated (Typer reads them); the return annotation
    # may name a type imported only for type checking
    own = [
        p.replace(annotation=eval(p.annotation, func.__globals__))
        if isinstance(p.annotation, str)
        else p
        for p in inspect.signature(func).parameters.values()
        if p.name != "common"
    ]
    shared = [
        inspect.Parameter(key, inspect.Parameter.KEYWORD_ONLY, annotation=ann, default=dflt)
        for key, (ann, dflt) in options.items()
    ]

    def command(**kwargs: Any) -> None:
        common = Common(
            **{key: kwargs.pop(key) for key in options},
            default_rate=default_rate,
            summary=cmd.summary,
        )
        if not common.json and sys.stderr.isatty():
            # a person at a terminal sees at once that something is under way (the
            # design may import scipy and predict the run for a few seconds first);
            # labcli.cli.main said it already, before the options were read
            from labcli import jit

            if not EARLY_LINE.finish(lab.name):
                sys.stderr.write(f"{preparing(lab.name, common.no_run)}\n")
                sys.stderr.flush()
            jit.announce = _say_once
        try:
            result = func(common=common, **kwargs)
        finally:
            if common.live is not None:
                common.live.pause()
                common.live.close()
        finish(result, common, cmd)

    params = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own] + shared
    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__annotations__ = {p.name: p.annotation for p in params}
    command.__doc__ = func.__doc__ or lab.title
    command.__name__ = func.__name__
    command.__module__ = func.__module__
    app.command(lab.name)(command)


def preparing(lab: str, no_run: bool) -> str:
    """The line a lab command says first at a terminal.

    Examples
    --------
    >>> preparing("lqr", False)
    'lqr: preparing the design and its predictions...'
    """
    what = "the design" if no_run else "the design and its predictions"
    return f"{lab}: preparing {what}..."


class EarlyLine:
    """The first line of a lab command at a terminal, said before its options are read
    (reading them takes Typer a tenth of a second): left open, it is ended when the
    command starts, or wiped if the options are refused (their one line takes its place).
    """

    def __init__(self) -> None:
        self.lab: str | None = None

    def say(self, argv: list[str], labs: set[str]) -> None:
        """Say the line for ``labcli LAB ...`` at a terminal (not with --json or --help)."""
        if not argv or argv[0] not in labs or not sys.stderr.isatty():
            return
        if any(a in ("--json", "-h", "--help") for a in argv[1:]):
            return
        sys.stderr.write(preparing(argv[0], "--no-run" in argv[1:]))
        sys.stderr.flush()
        self.lab = argv[0]

    def finish(self, lab: str) -> bool:
        """End the line said for ``lab`` (True), or say nothing if none was (False)."""
        if self.lab != lab:
            return False
        self.lab = None
        sys.stderr.write("\n")
        sys.stderr.flush()
        return True

    def wipe(self) -> None:
        """Take back a line still open (the command never started)."""
        if self.lab is not None:
            self.lab = None
            sys.stderr.write("\r\x1b[2K")


EARLY_LINE = EarlyLine()


def _say_once(text: str) -> None:
    """One line on stderr (the first compile of the simulator on this machine)."""
    sys.stderr.write(f"labcli: {text}\n")
    sys.stderr.flush()


def finish(result: Any, common: Common, cmd: LabCommand) -> None:
    """What follows every lab's work: the figure, the design block (unless it was printed
    before the run) and the lab's tables, the result table (or the JSON), and the exit
    status of the run."""
    from labcli.cli.output import print_result

    result.extra.setdefault("backend", common.backend.value)
    if common.plot is not None:
        result.notes.append(save_figure(result, common.plot))
    if not common.json:
        if cmd.summary is not None and not common.announced:
            cmd.summary(result)
        if cmd.tables is not None:
            cmd.tables(result)
    print_result(result, common.json)


class WorkProgress:
    """A transient progress bar on stderr for long work before a run (a terminal only):
    ``progress(what, done, total)``, gone once ``done`` reaches ``total``."""

    def __init__(self) -> None:
        self._bar: Any = None
        self._task: Any = None

    def __call__(self, what: str, done: int, total: int) -> None:
        if not sys.stderr.isatty():
            return
        if self._bar is None:
            if done >= total:  # nothing left: no bar to show
                return
            from rich.progress import Progress

            from labcli.cli.live import stderr_console

            self._bar = Progress(transient=True, console=stderr_console())
            self._bar.start()
            self._task = self._bar.add_task(what, total=total)
        self._bar.update(self._task, completed=done, total=total, description=what)
        if done >= total:
            self._bar.stop()
            self._bar = None


def save_figure(result: Any, path: Path) -> str:
    """Write the lab's figure of the run to ``path``; the note to print."""
    from labcli.plotting import plot_file, plot_runs

    robust = (result.design or {}).get("robust")
    if robust and not result.run:  # a robust search that ran nothing: its odds
        from labcli.plotting.common import save
        from labcli.plotting.odds import odds_figure

        save(odds_figure(robust), path)
        return f"figure of the robust search's odds saved to {path}"
    if result.run:
        plot_file(result.run, path)  # the whole stored run, prediction included
    elif result.recording is not None:
        plot_runs([result.recording], path)
    elif result.preview is not None:
        plot_runs([result.preview], path)
        return f"figure of the prediction (nothing ran) saved to {path}"
    else:
        return f"no figure written to {path}: {result.lab} predicts no signals to draw before a run"
    return f"figure saved to {path}"
