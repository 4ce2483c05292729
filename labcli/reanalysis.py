"""Metrics of stored runs recomputed from their signals, lab by lab (``labcli analyze``).

Each lab's analysis uses the same metric functions as the lab command (step metrics,
tracking and sinusoid fit, calibration, balance, observer noise, swing-up), with the
settings it needs taken from the run's own metadata and the limits overridable. Only the
signals a lab's analysis needs are read.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labcli.analysis import frequency_response, step_metrics, tracking_metrics
from labcli.errors import RunFileError
from labcli.storage import Run, read_run


@dataclass(frozen=True)
class Limits:
    """Limits a step response is judged against (None: not judged)."""

    os_max: float | None = None  # %
    tr_max: float | None = None  # s
    settling_band: float = 0.02  # fraction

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
        return out


def _step(run: Run, limits: Limits) -> dict[str, Any]:
    s = run.signals
    if len(s.get("t", [])) < 2:
        return {}
    ref = float(s["ref"][-1]) if "ref" in s and len(s["ref"]) else None
    return step_metrics(s["t"], s["x"], reference=ref, settling_band=limits.settling_band).to_dict()


def _reference_kind(run: Run) -> str:
    ref = run.attrs.get("reference")
    if isinstance(ref, list):
        ref = ref[0] if ref else {}
    return (ref or {}).get("kind", "step")


def _tune_pd(run: Run, limits: Limits) -> dict[str, Any]:
    kind = _reference_kind(run)
    if kind == "step":
        return _step(run, limits)
    s = run.signals
    out: dict[str, Any] = tracking_metrics(s["t"], s["ref"], s["x"])
    if kind == "sine":
        omega = float(run.attrs["reference"]["omega"])
        transient = min(1.0, float(s["t"][-1]) / 3)
        out.update(frequency_response(s["t"], s["ref"], s["x"], omega, transient) or {})
    return out


def _calibrate(run: Run, limits: Limits) -> dict[str, Any]:
    from labcli.labs.calibrate_encoder import _conversions
    from labcli.params import Plant

    design = run.attrs.get("design", {})
    channel = design.get("channel", "cart")
    amount = design.get("length" if channel == "cart" else "angle")
    plant = Plant(**run.attrs["params"]["plant"])
    col = 0 if channel == "cart" else 1
    c = run.signals["counts"][:, col]
    if len(c) == 0 or amount is None:
        return {}
    return _conversions(float(abs(c[-1] - c[0])), float(amount), channel, plant)


def _balance(run: Run, limits: Limits) -> dict[str, Any]:
    from labcli.labs.balance import balance_metrics, velocity_noise

    s = run.signals
    if len(s.get("t", [])) < 2:
        return {}
    vmax = float(run.attrs["params"]["rig"]["vmax"])
    out = balance_metrics(s, vmax)
    if run.lab == "observer" and "xdot_est" in s:
        noise = velocity_noise(s, 0.05)
        for v in ("xdot", "thetadot"):
            for src, value in noise[v].items():
                out[f"{v}_noise_{src}"] = value
    settings = run.attrs.get("settings") or {}
    if run.lab == "place-poles" and "omega" in settings:
        out["frequency_response"] = frequency_response(
            s["t"], s["ref"], s["x"], float(settings["omega"]), 4.0
        )
    if run.lab == "lqr":
        t_step = float(run.attrs.get("design", {}).get("step_time", 0.0))
        after = s["t"] >= t_step
        if after.sum() > 10:
            out.update(
                step_metrics(
                    s["t"][after],
                    s["x"][after],
                    reference=float(s["ref"][-1]),
                    settling_band=limits.settling_band,
                ).to_dict()
            )
    return out


def _swingup(run: Run, limits: Limits) -> dict[str, Any]:
    from labcli.labs.swingup import swingup_metrics

    if len(run.signals.get("t", [])) == 0:
        return dict(run.metrics)  # Monte Carlo files may hold metrics only
    return swingup_metrics(run.signals, 5.0, run.status)


@dataclass(frozen=True)
class LabAnalysis:
    """How to reanalyse one lab's runs."""

    signals: tuple[str, ...]
    analyse: Callable[[Run, Limits], dict[str, Any]]
    headlines: tuple[str, ...]  # the first of these a run has sums it up
    judged_by_step: bool = False


ANALYSES: dict[str, LabAnalysis] = {
    "step-p": LabAnalysis(("t", "x", "ref"), _step, ("rise_time",), True),
    "tune-pd": LabAnalysis(("t", "x", "ref"), _tune_pd, ("rise_time", "gain", "rms_error"), True),
    "calibrate-encoder": LabAnalysis(("t", "counts"), _calibrate, ("counts_per_rev",)),
    "place-poles": LabAnalysis(
        ("t", "x", "theta", "u", "u_cmd", "ref"), _balance, ("theta_max", "runs")
    ),
    "observer": LabAnalysis(
        ("t", "x", "theta", "u", "u_cmd", "ref", "xdot_est", "thetadot_est", "x_hat"),
        _balance,
        ("thetadot_noise_observer",),
    ),
    "lqr": LabAnalysis(("t", "x", "theta", "u", "u_cmd", "ref"), _balance, ("x_max",), True),
    "swingup": LabAnalysis(
        ("t", "x", "theta", "u", "mode"), _swingup, ("catch_time", "success_rate")
    ),
}

MULTI_COMBINE = {
    "calibrate-encoder": (
        "counts_per_m",
        "counts_per_cm",
        "counts_per_rev",
        "error_percent",
        "counts_per_rad",
    ),
}


def _judge(metrics: dict[str, Any], limits: Limits) -> bool | None:
    if not limits.judged or not ({"rise_time", "overshoot"} & set(metrics)):
        return None  # only step responses are judged against step limits
    tr, os_ = metrics.get("rise_time"), metrics.get("overshoot")
    ok = True
    if limits.tr_max is not None:
        ok = ok and tr is not None and tr <= limits.tr_max
    if limits.os_max is not None:
        ok = ok and os_ is not None and os_ <= limits.os_max
    return ok


def _combine(lab: str, per: list[dict[str, Any]]) -> dict[str, Any]:
    """The combined result of a multi-run file: means of its runs' numeric metrics."""
    keys = MULTI_COMBINE.get(lab)
    out: dict[str, Any] = {}
    numeric = {
        k
        for m in per
        for k, v in m.items()
        if isinstance(v, int | float) and not isinstance(v, bool)
    }
    for k in sorted(numeric if keys is None else set(keys) & numeric):
        values = [m[k] for m in per if isinstance(m.get(k), int | float)]
        out[k] = float(np.mean(values)) if values else None
    out["runs"] = len(per)
    if lab == "swingup":
        out["successes"] = sum(bool(m.get("balanced")) for m in per)
        out["success_rate"] = out["successes"] / len(per) if per else None
    return out


def analyse_file(path: str | Path, limits: Limits = Limits(), per_run: bool = False) -> list[Row]:
    """Analyse one run file: one row (its combined result) or one row per stored run.

    A file that cannot be read becomes one row with ``error`` set (never an exception).
    """
    path_s = str(path)
    try:
        head = read_run(path, load_signals=False)
        lab = head.lab
        spec = ANALYSES.get(lab)
        if spec is None:
            return [Row(path_s, lab or "?", head.status, error=f"no analysis for lab {lab!r}")]
        run = read_run(path, load_signals=spec.signals)
    except RunFileError as exc:
        return [Row(path_s, "?", "unreadable", error=str(exc).replace(f"{path_s}: ", ""))]
    except Exception as exc:  # noqa: BLE001 - one bad file must not stop the batch
        return [Row(path_s, "?", "unreadable", error=f"{type(exc).__name__}: {exc}")]
    try:
        subs = run.runs or [run]
        per = [spec.analyse(sub, limits) for sub in subs]
    except Exception as exc:  # noqa: BLE001
        return [Row(path_s, lab, run.status, error=f"analysis failed: {type(exc).__name__}: {exc}")]
    if per_run and run.runs:
        return [
            Row(
                path_s,
                lab,
                sub.status,
                m,
                run=i,
                passed=_judge(m, limits) if spec.judged_by_step else None,
            )
            for i, (sub, m) in enumerate(zip(subs, per, strict=True))
        ]
    metrics = per[0] if not run.runs else _combine(lab, per)
    return [
        Row(
            path_s,
            lab,
            run.status,
            metrics,
            passed=_judge(metrics, limits) if spec.judged_by_step else None,
        )
    ]


def headline(lab: str, metrics: dict[str, Any] | None = None) -> str | None:
    """The metric a lab's run is best summarised by (the first of its lab's headlines
    that ``metrics`` has)."""
    spec = ANALYSES.get(lab)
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
