"""Options shared by every lab command, defined once, and the decorator that adds them.

A lab command is written with its own options plus a ``common: Common`` parameter;
:func:`lab_command` adds ``--backend``, ``--params``, ``--rate``, ``--duration``,
``--realtime``, ``--seed``, ``--yes``, ``--no-run``, ``--out``, ``--no-save``, ``--json``
and ``--plot`` to its signature and collects them into a :class:`Common`.
"""

from __future__ import annotations

import inspect
import shlex
import sys
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from labcli import units
from labcli.errors import UsageError


def quantity(kind: units.Kind) -> Callable[[str], float]:
    """A Typer parser for a quantity of ``kind`` (``--step 15cm`` -> 0.15)."""

    def parse(text: str) -> float:
        if isinstance(text, int | float):  # a default, already SI
            return float(text)
        try:
            return units.parse_quantity(text, kind)
        except UsageError as exc:
            raise typer.BadParameter(str(exc)) from None

    parse.__name__ = kind.name.replace(" ", "_")
    return parse


def quantity_list(kind: units.Kind) -> Callable[[str], list[float]]:
    """A Typer parser for a comma list or ``start:stop:step`` range of quantities."""

    def parse(text: str) -> list[float]:
        try:
            return units.parse_range(text, kind)
        except UsageError as exc:
            raise typer.BadParameter(str(exc)) from None

    parse.__name__ = f"{kind.name.replace(' ', '_')}_list"
    return parse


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


def theta0_option(panel: str | None = None) -> Any:
    """``--theta0``: the angle the virtual pendulum is released at."""
    return Annotated[
        float | None,
        typer.Option(
            "--theta0",
            parser=quantity(units.ANGLE),
            metavar="ANGLE",
            help="Angle the pendulum is released at (simulator). (default: 2deg)",
            rich_help_panel=panel,
        ),
    ]


def allow_unstable_option(panel: str | None = None) -> Any:
    """``--allow-unstable``: accept poles in the right half-plane."""
    return Annotated[
        bool,
        typer.Option(
            "--allow-unstable", help="Accept poles in the right half-plane.", rich_help_panel=panel
        ),
    ]


def weight_option(name: str, what: str, default: float, panel: str | None = None) -> Any:
    """An LQR weight option, e.g. ``--q1``."""
    return Annotated[
        float | None,
        typer.Option(
            f"--{name}",
            parser=quantity(units.NUMBER),
            help=f"Weight of {what}. (default: {default:g})",
            rich_help_panel=panel,
        ),
    ]


class BackendName(StrEnum):
    """Where a lab runs."""

    sim = "sim"
    quanser = "quanser"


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

    def run_options(self, default_rate: float = 1000.0) -> Any:
        """Validate and turn into the library's :class:`~labcli.labs.common.RunOptions`."""
        from labcli.labs.common import RunOptions
        from labcli.params import load_params

        rate = default_rate if self.rate is None else self.rate
        if not rate > 0:
            raise UsageError(f"--rate: the loop rate must be positive (e.g. 1kHz), got {rate:g}")
        if rate > 20000:
            raise UsageError(f"--rate: {rate:g} Hz is above the 20 kHz labcli supports")
        if self.duration is not None and not self.duration > 0:
            raise UsageError(
                f"--duration: the run time must be positive (e.g. 3s), got {self.duration:g} s"
            )
        if self.out is not None and self.no_save:
            raise UsageError("--out and --no-save contradict each other: give one")
        params = load_params(self.params)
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
        )


_RUN = "Run"
_OUT = "Output"

COMMON_OPTIONS: dict[str, tuple[Any, Any]] = {
    "backend": (
        Annotated[
            BackendName,
            typer.Option(
                help="Where to run: the virtual IP02 or the Quanser board.", rich_help_panel=_RUN
            ),
        ],
        BackendName.sim,
    ),
    "params": (
        Annotated[
            Path | None,
            typer.Option(
                metavar="FILE",
                help="Parameters file replacing the shipped data/params/ip02.toml.",
                rich_help_panel=_RUN,
            ),
        ],
        None,
    ),
    "rate": (
        Annotated[
            float | None,
            typer.Option(
                parser=quantity(units.FREQUENCY),
                metavar="HZ",
                help="Control-loop rate (e.g. 1kHz, 500Hz). (default: 1 kHz)",
                rich_help_panel=_RUN,
            ),
        ],
        None,
    ),
    "duration": (
        Annotated[
            float | None,
            typer.Option(
                parser=quantity(units.TIME),
                metavar="TIME",
                help="Length of the run (e.g. 3s, 500ms). (default: from the lab sheet)",
                rich_help_panel=_RUN,
            ),
        ],
        None,
    ),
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
}


def lab_command(app: typer.Typer, name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register ``func`` as ``labcli <name>`` with the shared options added.

    ``func`` takes its own options plus ``common: Common``.
    """

    def decorate(func: Callable[..., Any]) -> Callable[..., Any]:
        own = [
            p
            for p in inspect.signature(func, eval_str=True).parameters.values()
            if p.name != "common"
        ]
        shared = [
            inspect.Parameter(key, inspect.Parameter.KEYWORD_ONLY, annotation=ann, default=dflt)
            for key, (ann, dflt) in COMMON_OPTIONS.items()
        ]

        def command(**kwargs: Any) -> Any:
            common = Common(**{key: kwargs.pop(key) for key in COMMON_OPTIONS})
            return func(common=common, **kwargs)

        params = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own] + shared
        command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
        command.__annotations__ = {p.name: p.annotation for p in params}
        command.__doc__ = func.__doc__
        command.__name__ = func.__name__
        command.__module__ = func.__module__
        app.command(name)(command)
        return func

    return decorate
