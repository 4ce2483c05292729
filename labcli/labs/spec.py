"""What a lab is, declared once: the keys of its sheet's ``[lab]`` table and the hooks of
its procedure module, each with what it means.

:class:`LabSpec` is read from a lab's module by :meth:`LabSpec.from_module`, which checks
it: a missing hook, a hook of the wrong kind, or a name that looks like a misspelt hook
(``analyze`` for ``analyse``) is refused in one line naming the module and the hook. The
registry (:mod:`labcli.labs.registry`) holds one per lab and everything else (the CLI,
``analyze``, ``plot``, ``report``) goes through it; docs/adding-a-lab.md lists these
tables as :func:`hooks_markdown` and :func:`sheet_markdown` write them (a test compares).
"""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Callable, Sequence
from dataclasses import MISSING, dataclass, field, fields
from types import ModuleType
from typing import Any

from labcli.errors import ParamsError

_CALL = "function"
_VALUE = "value"


def _hook(kind: str, doc: str, default: Any = MISSING) -> Any:
    """A field of :class:`LabSpec`: a hook of ``kind`` (a function or a value), its
    meaning, and its default (none: the hook is required)."""
    return field(default=default, metadata={"kind": kind, "doc": doc})


@dataclass(frozen=True)
class LabSpec:
    """The hooks of one lab's procedure module (names as the module spells them)."""

    LAB: str = _hook(_VALUE, "the lab's name, as its sheet's `[lab] name`")
    procedure: Callable[..., Any] = _hook(
        _CALL,
        "`procedure(opts, **options) -> LabResult`: what the command does (design, runs "
        "through `experiment.execute`, the notes)",
    )
    SIGNALS: tuple[str, ...] = _hook(
        _VALUE,
        "the signals `analyse` reads from a run file (`check_recorded` refuses a file without one)",
    )
    HEADLINES: tuple[str, ...] = _hook(
        _VALUE,
        "the metrics `labcli runs` and `analyze` summarise a run by; the first one present wins",
    )
    analyse: Callable[..., dict[str, Any]] = _hook(
        _CALL,
        "`analyse(run, options) -> dict`: the one analysis of one stored run, a pure "
        "function of its signals and the settings stored with them",
    )
    rows: Callable[..., list[Any]] = _hook(
        _CALL, "`rows(design) -> list[MetricRow]`: the metric table of a run of this design"
    )
    figure: Callable[..., Any] = _hook(
        _CALL,
        "`figure(runs) -> Figure`: the lab's figure of one or several runs, overlaid (made "
        "with `labcli.plotting.common.new_figure`, the report reuses it from run to run)",
    )
    OPTIONAL_SIGNALS: tuple[str, ...] = _hook(
        _VALUE,
        "signals of `SIGNALS` the analysis can do without (the reference of an imported recording)",
        (),
    )
    combine: Callable[..., dict[str, Any]] | None = _hook(
        _CALL,
        "`combine(per_run, run) -> dict`: the metrics of a file of several runs (default: "
        "the mean of each numeric metric)",
        None,
    )
    describe: Callable[..., str] | None = _hook(
        _CALL,
        "`describe(design) -> str`: the main settings in a few words (`labcli runs`; "
        "default: the design's numbers and words)",
        None,
    )
    title: Callable[..., str] | None = _hook(
        _CALL,
        "`title(design) -> str`: the same with units, for a figure's title (default: `describe`)",
        None,
    )
    design_items: Callable[..., list[tuple[str, str]]] | None = _hook(
        _CALL,
        "`design_items(design) -> list[(name, value)]`: the design block, as the terminal "
        "and the report show it (default: the design's numbers and words)",
        None,
    )
    preview_figure: Callable[..., Any] | None = _hook(
        _CALL,
        "`preview_figure(runs) -> Figure`: the pre-lab figure of a prediction alone "
        "(`--no-run --plot`; default: each predicted signal over time)",
        None,
    )
    extra_figures: Callable[..., list[Any]] | None = _hook(
        _CALL,
        "`extra_figures(run) -> list[Figure]`: figures the report shows after the lab's "
        "figure of a run (a Bode figure)",
        None,
    )
    METRIC_ROWS: tuple[Any, ...] = _hook(
        _VALUE,
        "every `MetricRow` any of the lab's tables lists, so that a stored metric is "
        "labelled without its design (`show`, `analyze`, the report)",
        (),
    )
    JUDGED_BY_STEP: bool = _hook(
        _VALUE, "its runs are judged against step limits (`analyze --os-max --tr-max`)", False
    )
    LIVE_COUNTS: bool = _hook(
        _VALUE, "the live panel of its runs shows the raw encoder counts (a calibration)", False
    )
    READS_IN_CHUNKS: bool = _hook(
        _VALUE,
        "`analyse` takes a long run's signals read from its file by slices "
        "(`kit.step.step_analysis` does): a run of an hour is analysed without loading it",
        False,
    )

    @classmethod
    def hooks(cls) -> list[tuple[str, str, bool, str]]:
        """``(name, kind, required, meaning)`` of every hook, in the order declared."""
        return [
            (f.name, f.metadata["kind"], f.default is MISSING, f.metadata["doc"])
            for f in fields(cls)
        ]

    @classmethod
    def from_module(cls, module: ModuleType, name: str) -> LabSpec:
        """The spec of lab ``name`` from its procedure ``module``, checked."""
        where = f"lab {name} ({module.__name__})"
        values: dict[str, Any] = {}
        for f in fields(cls):
            present = hasattr(module, f.name)
            if not present and f.default is MISSING:
                hint = _misspelt(module, f.name)
                raise ParamsError(
                    f"{where}: no hook {f.name} ({f.metadata['doc'].split(':')[0]})"
                    + (f"; is {hint} a misspelling of it?" if hint else "")
                )
            if not present:
                continue
            value = getattr(module, f.name)
            if f.metadata["kind"] == _CALL and not callable(value):
                raise ParamsError(f"{where}: hook {f.name} must be a function")
            if f.metadata["kind"] == _VALUE and isinstance(f.default, bool):
                if not isinstance(value, bool):
                    raise ParamsError(f"{where}: hook {f.name} must be True or False")
            elif f.metadata["kind"] == _VALUE:
                if f.name == "LAB":
                    if value != name:
                        raise ParamsError(f"{where}: LAB is {value!r}, the sheet names {name!r}")
                elif isinstance(value, str) or not isinstance(value, Sequence):
                    raise ParamsError(f"{where}: hook {f.name} must be a tuple or list")
                else:
                    value = tuple(value)
            values[f.name] = value
        for attr in _own_names(module):
            hint = _misspelt_hook(attr, set(values))
            if hint is not None:
                raise ParamsError(f"{where}: {attr} is not a lab hook; did you mean {hint}?")
        return cls(**values)


def _own_names(module: ModuleType) -> list[str]:
    """The public functions defined in ``module`` and its upper-case names."""
    out = []
    for attr, value in vars(module).items():
        if attr.startswith("_"):
            continue
        if attr.isupper() or (inspect.isfunction(value) and value.__module__ == module.__name__):
            out.append(attr)
    return out


def _hook_names() -> list[str]:
    return [f.name for f in fields(LabSpec)]


def _misspelt_hook(attr: str, present: set[str]) -> str | None:
    """The hook that ``attr`` (a name the module defines, not a hook) looks like a
    misspelling of, when the module lacks that hook; None otherwise."""
    names = _hook_names()
    if attr in names:
        return None
    missing = [n for n in names if n not in present]
    close = difflib.get_close_matches(attr, missing, n=1, cutoff=0.8)
    if not close and attr.lower() in {n.lower() for n in missing}:
        close = [n for n in missing if n.lower() == attr.lower()]
    return close[0] if close else None


def _misspelt(module: ModuleType, hook: str) -> str | None:
    """A name of ``module`` that looks like ``hook`` misspelt."""
    close = difflib.get_close_matches(hook, _own_names(module), n=1, cutoff=0.8)
    return close[0] if close else None


#: the keys of a sheet's ``[lab]`` table: (key, required, meaning)
SHEET_KEYS: tuple[tuple[str, bool, str], ...] = (
    ("name", True, "the command (`labcli <name>`) and the registry's key"),
    ("title", True, "one line, for `--help`"),
    ("section", False, "its heading in the report (default: the title)"),
    ("module", True, "the procedure module, which holds the hooks below"),
    ("command", False, "the CLI command, `module:function` (default: `<module>:command`)"),
    ("pendulum", False, "where the pendulum encoder is zeroed: absent, hanging or upright"),
    ("order", False, "its place in the course (lists, the report; default: last)"),
    ("quick", False, "options of a short run (the contract tests, the docs)"),
    (
        "multi",
        False,
        "a list of option lists, each a short run that stores several runs in one file "
        "(the stand-in tests run each on the board)",
    ),
)

#: the tables of a sheet besides ``[lab]``: (table, required, meaning)
SHEET_TABLES: tuple[tuple[str, bool, str], ...] = (
    ("[defaults]", False, "the procedure's defaults; `duration` and `rate` show in `--help`"),
    (
        "[course.model]",
        False,
        'the lab book\'s *(model)* numbers, `"json.path" = value`, which '
        "`labcli <name> --no-run --json` must reproduce: every lab labcli ships has one "
        "(the contract test checks each number)",
    ),
    (
        "[course.hardware]",
        False,
        "the lab book's *(hardware)* numbers, which a run on the virtual rig resembles within 5 %",
    ),
)


def hooks_markdown() -> str:
    """The table of hooks, as docs/adding-a-lab.md lists it."""
    lines = ["| hook | kind | required | what it is |", "|---|---|---|---|"]
    for name, kind, required, doc in LabSpec.hooks():
        lines.append(f"| `{name}` | {kind} | {'yes' if required else 'no'} | {doc} |")
    return "\n".join(lines)


def sheet_markdown() -> str:
    """The table of sheet keys and tables, as docs/adding-a-lab.md lists it."""
    lines = ["| key or table | required | what it is |", "|---|---|---|"]
    for key, required, doc in SHEET_KEYS:
        lines.append(f"| `[lab] {key}` | {'yes' if required else 'no'} | {doc} |")
    for table, required, doc in SHEET_TABLES:
        lines.append(f"| `{table}` | {'yes' if required else 'no'} | {doc} |")
    return "\n".join(lines)
