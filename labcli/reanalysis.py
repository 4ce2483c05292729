"""Metrics of stored runs recomputed from their signals (``labcli analyze``).

Each file is analysed by its lab's one analysis function (from the lab registry), the
same function the lab command called when it made the run, with the settings taken from
the run's own metadata; only the signals that analysis reads are loaded. Step responses
can be judged against rise-time and overshoot limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from labcli.analysis import AnalysisOptions
from labcli.errors import RunFileError
from labcli.labs.registry import Lab, find_lab
from labcli.storage import read_run, timing_note


@dataclass(frozen=True)
class Limits:
    """Limits a step response is judged against (None: not judged)."""

    os_max: float | None = None  # %
    tr_max: float | None = None  # s
    settling_band: float = 0.02  # fraction
    yfinal: float | str | None = None  # None (tail mean), "reference", "last" or a value
    yinit: float | None = None  # None (the first sample) or a value

    @property
    def judged(self) -> bool:
        """True if any pass/fail limit is given."""
        return self.os_max is not None or self.tr_max is not None


@dataclass
class Row:
    """One analysed file (or one stored run of it with ``--per-run``)."""

    path: str
    lab: str
    status: str
    metrics: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    run: int | None = None
    passed: bool | None = None
    #: the run's timing note when it did not keep its rate (:func:`storage.timing_note`)
    timing: str | None = None

    def to_json(self) -> dict[str, Any]:
        """JSON form (``labcli analyze --json``)."""
        out = {
            "path": self.path,
            "lab": self.lab,
            "status": self.status,
            "metrics": self.metrics,
            "error": self.error,
        }
        if self.run is not None:
            out["run"] = self.run
        if self.passed is not None:
            out["pass"] = self.passed
        out["timing_ok"] = self.timing is None
        if self.timing is not None:
            out["timing_note"] = self.timing
        return out


def judge(lab: Lab, metrics: dict[str, Any], limits: Limits) -> bool | None:
    """Pass or fail of a step response against the limits (None: not judged)."""
    from labcli.analysis import STEP_METRICS, StepMetrics

    if not (lab.judged_by_step and limits.judged) or not (
        {"rise_time", "overshoot"} & set(metrics)
    ):
        return None  # only step responses are judged against step limits
    step = StepMetrics(**{k: metrics.get(k) for k in STEP_METRICS})
    return step.meets(limits.tr_max, limits.os_max)


def analyse_file(path: str | Path, limits: Limits = Limits(), per_run: bool = False) -> list[Row]:
    """Analyse one run file: one row (its combined result) or one row per stored run.

    A file that cannot be read becomes one row with ``error`` set (never an exception).
    """
    path_s = str(path)
    try:

        def signals_of(attrs: dict[str, Any]) -> Any:
            known = find_lab(str(attrs.get("lab", "")))
            return known.signals if known is not None else False

        run = read_run(path, load_signals=signals_of)  # the file is opened once
        lab = run.lab
        spec = find_lab(lab)
        if spec is None:
            return [Row(path_s, lab or "?", run.status, error=f"no analysis for lab {lab!r}")]
    except RunFileError as exc:
        return [Row(path_s, "?", "unreadable", error=str(exc).replace(f"{path_s}: ", ""))]
    except Exception as exc:
        return [Row(path_s, "?", "unreadable", error=f"{type(exc).__name__}: {exc}")]
    try:
        metrics, per = spec.analyse_run(
            run,
            AnalysisOptions(
                settling_band=limits.settling_band, yfinal=limits.yfinal, yinit=limits.yinit
            ),
        )
    except Exception as exc:
        return [Row(path_s, lab, run.status, error=f"analysis failed: {type(exc).__name__}: {exc}")]
    note = timing_note(run.attrs)
    if per_run and run.runs:
        return [
            Row(path_s, lab, sub.status, m, run=i, passed=judge(spec, m, limits), timing=note)
            for i, (sub, m) in enumerate(zip(run.runs, per, strict=True))
        ]
    return [Row(path_s, lab, run.status, metrics, passed=judge(spec, metrics, limits), timing=note)]


def headline(lab: str, metrics: dict[str, Any] | None = None) -> str | None:
    """The metric a lab's run is best summarised by (the first of its lab's headlines
    that ``metrics`` has)."""
    spec = find_lab(lab)
    if spec is None:
        return None
    for key in spec.headlines:
        if metrics is None or key in metrics:
            return key
    return spec.headlines[0]


def finite(value: Any) -> Any:
    """NaN to None, for JSON and CSV."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def list_runs(
    folder: str | Path, lab: str | None = None, since: datetime | None = None
) -> list[dict[str, Any]]:
    """The runs below ``folder`` (``*.h5``, recursively, in name order), of ``lab`` only
    and made at or after ``since`` if given: each its ``path``, ``created``, ``lab``,
    ``backend``, ``settings`` (as its lab describes them), ``status``, ``headline`` (the
    metric it is summarised by) and its ``value``; a file that cannot be read is listed
    with its ``error``."""
    from labcli.errors import LabcliError

    items: list[dict[str, Any]] = []
    for f in sorted(Path(folder).rglob("*.h5")):
        try:
            r = read_run(f, load_signals=False)
            created = str(r.attrs.get("created", ""))
            if lab and r.lab != lab:
                continue
            when = datetime.fromisoformat(created.replace("Z", "+00:00")) if created else None
            if since and when and when < since:
                continue
            known = find_lab(r.lab)
            key = headline(r.lab, r.metrics)
            items.append(
                {
                    "path": str(f),
                    "created": created,
                    "lab": r.lab,
                    "backend": r.attrs.get("backend"),
                    "settings": known.describe(r.attrs.get("design") or {}) if known else "",
                    "status": r.status,
                    "timing_ok": timing_note(r.attrs) is None,
                    "headline": key,
                    "value": r.metrics.get(key) if key else None,
                }
            )
        except (LabcliError, ValueError, TypeError, AttributeError, KeyError) as exc:
            text = str(exc) if isinstance(exc, LabcliError) else f"{f}: {exc}"
            items.append({"path": str(f), "error": text})
    return items
