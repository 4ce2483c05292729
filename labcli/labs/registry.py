"""The lab registry: one record per lab, which the CLI, the saved-run tools and the
report iterate, so that no other module names a lab.

A lab is its sheet (``labs/<name>.toml``, whose ``[lab]`` table says who it is) and its
procedure module (the hooks). Both are declared once in :mod:`labcli.labs.spec`, which
checks them: a sheet's keys when it is read, a module's hooks when the lab is first used
(the shipped labs, so that ``labcli --help`` imports no lab) or registered
(:func:`register_sheet`, a lab kept outside labcli).
"""

from __future__ import annotations

import difflib
import functools
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labcli.errors import ParamsError, UsageError
from labcli.labs.spec import SHEET_KEYS, LabSpec

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.storage import Run


@dataclass(frozen=True)
class MetricRow:
    """One line of a lab's metric table: the metric's key, its label and its unit."""

    key: str
    label: str
    unit: str
    scale: float = 1.0  # multiply the SI value by this for display (e.g. 100 for cm)


@dataclass(frozen=True)
class Lab:
    """One lab: who it is (from its sheet) and, loaded on first use, what it does."""

    name: str
    title: str
    section: str
    module: str
    command: str | None
    pose: str
    quick: tuple[str, ...]
    sheet_path: Path
    order: float
    multi: tuple[tuple[str, ...], ...] = ()

    @cached_property
    def impl(self) -> Any:
        """The lab's procedure module (imported on first use)."""
        return import_module(self.module)

    @cached_property
    def spec(self) -> LabSpec:
        """The lab's hooks, read from its module and checked (on first use)."""
        return LabSpec.from_module(self.impl, self.name)

    @property
    def procedure(self) -> Any:
        """``procedure(opts, **options) -> LabResult``: what the command does."""
        return self.spec.procedure

    @property
    def signals(self) -> tuple[str, ...]:
        """The signals the analysis reads."""
        return self.spec.SIGNALS

    @property
    def headlines(self) -> tuple[str, ...]:
        """The metrics a run is summarised by, in order of preference."""
        return self.spec.HEADLINES

    @property
    def live_counts(self) -> bool:
        """True if the live panel of a run shows the raw encoder counts (a calibration)."""
        return bool(self.spec.LIVE_COUNTS)

    @property
    def reads_in_chunks(self) -> bool:
        """True if the analysis takes a long run's signals read from disk by slices."""
        return bool(self.spec.READS_IN_CHUNKS)

    @property
    def judged_by_step(self) -> bool:
        """True if the lab's runs are judged against step limits (rise time, overshoot)."""
        return bool(self.spec.JUDGED_BY_STEP)

    def analyse(self, run: Run, options: AnalysisOptions) -> dict[str, Any]:
        """The metrics of one stored run."""
        return self.spec.analyse(run, options)

    def combine(self, per_run: list[dict[str, Any]], run: Run) -> dict[str, Any]:
        """The metrics of a file from those of its runs (one run: its own metrics)."""
        if self.spec.combine is not None:
            return self.spec.combine(per_run, run)
        return mean_of_runs(per_run) if run.runs else per_run[0]

    def check(self, run: Run) -> None:
        """Refuse a run whose recorded signals this lab cannot analyse or draw
        (:func:`check_recorded` of each stored run)."""
        for sub in run.runs or [run]:
            check_recorded(sub, self.signals, self.spec.OPTIONAL_SIGNALS)

    def analyse_run(
        self, run: Run, options: AnalysisOptions, each: Callable[[Run], Run] | None = None
    ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """The metrics of a run file and those of each of its stored runs (each first
        given to ``each``: a long run's, loaded one at a time)."""
        self.check(run)
        subs = run.runs or [run]
        per = [self.analyse(each(sub) if each else sub, options) for sub in subs]
        return self.combine(per, run), per

    def rows(self, design: dict[str, Any]) -> list[MetricRow]:
        """The metric table of a run with this design."""
        return list(self.spec.rows(design or {}))

    def figure(self, runs: Sequence[Run]) -> Any:
        """The lab's matplotlib figure of ``runs`` (overlaid)."""
        return self.spec.figure(list(runs))

    def extra_figures(self, run: Run) -> list[Any]:
        """The figures the report adds after the lab's figure of ``run``."""
        extra = self.spec.extra_figures
        return list(extra(run)) if extra is not None else []

    def describe(self, design: dict[str, Any]) -> str:
        """The main settings of a run, in a few words (``labcli runs``)."""
        if self.spec.describe is not None:
            return self.spec.describe(design or {})
        return describe_scalars(design or {})

    def preview_figure(self, runs: list[Run]) -> Any:
        """The pre-lab figure of predictions alone (``--no-run --plot``)."""
        if self.spec.preview_figure is not None:
            return self.spec.preview_figure(runs)
        from labcli.plotting import prediction_figure

        return prediction_figure(runs)

    def design_items(self, design: dict[str, Any]) -> list[tuple[str, str]]:
        """The design block, (name, value) lines, as the terminal prints it (default:
        the design's numbers and words)."""
        if self.spec.design_items is not None:
            return list(self.spec.design_items(design or {}))
        return [
            (k, f"{v:g}" if isinstance(v, int | float) and not isinstance(v, bool) else str(v))
            for k, v in (design or {}).items()
            if isinstance(v, int | float | str)
        ]

    def title_of(self, design: dict[str, Any]) -> str:
        """The design in a few words with units, for a figure's title (``K = 16.2 V/m``)."""
        title = self.spec.title
        return title(design or {}) if title is not None else self.describe(design)

    def load_command(self) -> Any:
        """The CLI command of the lab (see :mod:`labcli.cli.options`)."""
        target = self.command or f"{self.module}:command"
        module, _, name = target.partition(":")
        return getattr(import_module(module), name or "command")


def check_recorded(run: Run, names: Sequence[str], optional: Sequence[str] = ()) -> None:
    """Refuse to analyse samples that are not a recording: a signal the analysis needs is
    missing, fewer than two samples, or values that are not finite."""
    import numpy as np

    from labcli.errors import RunFileError
    from labcli.records import first_not_finite, on_disk

    where = f"{run.path}" + (f" (run {run.attrs['label']})" if run.attrs.get("label") else "")
    t = run.signals.get("t")
    if t is None:
        return  # a file of metrics only (a Monte Carlo stored without signals)
    if len(t) < 2:
        raise RunFileError(f"{where}: {len(t)} sample(s) recorded, too few to analyse")
    missing = [n for n in names if n not in run.signals and n not in optional]
    if missing:
        raise RunFileError(f"{where}: no signal {missing[0]} recorded, which the analysis reads")
    for name in names:
        values = run.signals.get(name)
        if values is None or values.dtype.kind not in "fc":
            continue
        if on_disk(values):  # a long run: read a chunk at a time
            first = first_not_finite(values)
        else:
            bad = (~np.isfinite(values)).reshape(len(values), -1).any(axis=1)
            first = int(np.argmax(bad)) if bad.any() else None
        if first is not None:
            raise RunFileError(
                f"{where}: signal {name} is not finite (NaN or inf) from sample {first} on"
            )


def mean_of_runs(per_run: list[dict[str, Any]]) -> dict[str, Any]:
    """Means of the numeric metrics the runs have, and how many runs there were.

    Examples
    --------
    >>> mean_of_runs([{"rise_time": 0.4, "ok": True}, {"rise_time": 0.5}])
    {'rise_time': 0.45, 'runs': 2}
    """
    import numpy as np

    numeric = sorted(
        {
            k
            for m in per_run
            for k, v in m.items()
            if isinstance(v, int | float) and not isinstance(v, bool)
        }
    )
    out: dict[str, Any] = {}
    for k in numeric:
        values = [m[k] for m in per_run if isinstance(m.get(k), int | float)]
        out[k] = float(np.mean(values)) if values else None
    out["runs"] = len(per_run)
    return out


#: labels and units of metrics no lab's table lists (each lab's rows come first)
OTHER_METRICS = [
    MetricRow("counts", "counts moved", "counts"),
    MetricRow("direction", "direction counted (+1 up, -1 down)", ""),
    MetricRow("balanced_time", "time balanced", "s"),
    MetricRow("saturated_time", "time at the voltage limit", "s"),
    MetricRow("saturated_share", "share of the run at the voltage limit", ""),
    MetricRow("last_catch_time", "time of the last catch", "s"),
    MetricRow("settled", "settled", ""),
    MetricRow("outcome", "outcome", ""),
    MetricRow("runs", "runs", ""),
]


@functools.cache
def _every_row() -> dict[str, MetricRow]:
    rows: dict[str, MetricRow] = {}
    for lab in all_labs():
        try:
            found = lab.rows({})
        except Exception:
            found = []
        found += list(lab.spec.METRIC_ROWS)
        for r in found:
            rows.setdefault(r.key, r)
    for r in OTHER_METRICS:
        rows.setdefault(r.key, r)
    return rows


def metric_row(key: str, lab: str | None = None, design: dict[str, Any] | None = None) -> MetricRow:
    """The label and unit of metric ``key``: from ``lab``'s table (for ``design``) if it
    lists it, else from any lab's, else the key itself without a unit.

    Examples
    --------
    >>> metric_row("rise_time").unit
    's'
    >>> metric_row("no_such_metric")
    MetricRow(key='no_such_metric', label='no such metric', unit='', scale=1.0)
    """
    known = find_lab(lab) if lab else None
    if known is not None:
        for r in known.rows(design or {}):
            if r.key == key:
                return r
    return _every_row().get(key) or MetricRow(key, key.replace("_", " "), "")


def ordered_metrics(
    metrics: dict[str, Any], lab: str | None = None, design: dict[str, Any] | None = None
) -> list[tuple[MetricRow, Any]]:
    """The scalar metrics in the order of the lab's table (as the terminal prints them),
    then the others in their stored order; each with its label and unit."""
    scalar = {k: v for k, v in metrics.items() if not isinstance(v, dict | list)}
    known = find_lab(lab) if lab else None
    first = [r.key for r in known.rows(design or {})] if known is not None else []
    keys = [k for k in first if k in scalar] + [k for k in scalar if k not in first]
    return [(metric_row(k, lab, design), scalar[k]) for k in keys]


def describe_scalars(design: dict[str, Any], keys: Sequence[str] | None = None) -> str:
    """``K=16.2 step=0.15``: the design's scalar settings named in ``keys`` (default:
    every number and word of the design).

    Examples
    --------
    >>> describe_scalars({"K": 16.2, "step": 0.15, "poles": [1, 2]}, ("K", "step", "x"))
    'K=16.2 step=0.15'
    """
    keys = [
        k
        for k in (keys if keys is not None else design)
        if k in design
        and isinstance(design[k], int | float | str)
        and not isinstance(design[k], bool)
    ]
    return " ".join(
        f"{k}={design[k]:g}" if isinstance(design[k], int | float) else f"{k}={design[k]}"
        for k in keys
    )


_LABS: dict[str, Lab] = {}


def _read_sheet(path: Path) -> Lab:
    try:
        sheet = tomllib.loads(path.read_text(encoding="utf-8"))
        head = sheet["lab"]
    except (OSError, tomllib.TOMLDecodeError, KeyError) as exc:
        raise ParamsError(f"lab sheet {path}: {type(exc).__name__}: {exc}") from None
    known = {key for key, _, _ in SHEET_KEYS}
    for key in head:
        if key not in known:
            close = difflib.get_close_matches(key, sorted(known), n=1)
            raise ParamsError(
                f"lab sheet {path}: [lab] {key} is not a key of a lab sheet"
                + (f"; did you mean {close[0]}?" if close else f"; use {', '.join(sorted(known))}")
            )
    for key, required, _ in SHEET_KEYS:
        if required and key not in head:
            raise ParamsError(f"lab sheet {path}: [lab] has no {key}")
    return Lab(
        name=head["name"],
        title=head["title"],
        section=head.get("section", head["title"]),
        module=head["module"],
        command=head.get("command"),
        pose=head.get("pendulum", "absent"),
        quick=tuple(head.get("quick", ())),
        sheet_path=path,
        order=float(head.get("order", 1000)),
        multi=tuple(tuple(options) for options in head.get("multi", ())),
    )


def _load() -> dict[str, Lab]:
    if not _LABS:
        from labcli.resources import lab_sheet_folder

        labs = [_read_sheet(p) for p in sorted(lab_sheet_folder().glob("*.toml"))]
        for lab in sorted(labs, key=lambda lab: lab.order):
            _LABS[lab.name] = lab
    return _LABS


def all_labs() -> list[Lab]:
    """Every lab, in the course's order."""
    return list(_load().values())


def lab_names() -> list[str]:
    """The names of every lab, in the course's order."""
    return list(_load())


def find_lab(name: str) -> Lab | None:
    """The lab called ``name``, or None."""
    return _load().get(name)


def get_lab(name: str, option: str = "--lab") -> Lab:
    """The lab called ``name``; a usage error naming the labs if there is none."""
    lab = find_lab(name)
    if lab is None:
        raise UsageError(f"{option}: {name!r} is not a lab; use one of {', '.join(lab_names())}")
    return lab


def register_sheet(path: str | Path) -> Lab:
    """Add the lab described by the sheet at ``path`` (its module must be importable)."""
    labs = _load()
    lab = _read_sheet(Path(path))
    lab.spec  # noqa: B018 - a lab registered from outside is checked now
    labs[lab.name] = lab
    ordered = sorted(labs.values(), key=lambda lab: lab.order)
    labs.clear()
    labs.update((lab.name, lab) for lab in ordered)
    _every_row.cache_clear()
    return lab


def unregister(name: str) -> None:
    """Remove a lab added with :func:`register_sheet`."""
    _load().pop(name, None)
    _every_row.cache_clear()
