"""What every lab shares: run options, the result object, making a backend, and the
run -> store -> analyse stage that follows every design."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labcli.backends.sim import Push, SimBackend, Start
from labcli.controllers import Controller
from labcli.errors import LabcliError, UsageError
from labcli.params import Params
from labcli.runner import (
    ABORTED,
    COMPLETE,
    INTERRUPTED,
    MemorySink,
    RigOutcome,
    RunOutcome,
    RunSpec,
    run_loop,
)
from labcli.storage import RunPlan, RunWriter, default_run_path, open_run_file


@dataclass
class RunOptions:
    """The options every lab command shares (see ``labcli <lab> --help``)."""

    params: Params
    backend: str = "sim"
    rate: float = 1000.0
    duration: float | None = None
    realtime: bool = False
    seed: int = 0
    yes: bool = False
    no_run: bool = False
    out: Path | None = None
    no_save: bool = False
    command_line: str = ""
    runs_folder: Path = Path("runs")
    board: str | None = None
    board_id: str | None = None


@dataclass
class MetricRow:
    """One line of the predicted-against-measured table."""

    key: str
    label: str
    unit: str
    scale: float = 1.0  # multiply SI value by this for display (e.g. 100 for cm)


@dataclass
class LabResult:
    """What a lab command computed: the CLI prints it, stores it and serialises it."""

    lab: str
    design: dict[str, Any]
    predicted: dict[str, Any] | None
    measured: dict[str, Any] | None = None
    run: str | None = None
    status: str = COMPLETE
    reason: str | None = None
    rows: list[MetricRow] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def record(self, ex: Execution, metrics: dict[str, Any]) -> None:
        """Take what a run measured, where it was stored, how it ended (and its timing)."""
        self.measured = metrics
        self.run = str(ex.path) if ex.path else None
        self.status, self.reason = ex.outcome.status, ex.outcome.reason
        if ex.timing is not None:
            self.extra["timing"] = ex.timing

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` document."""
        doc = {
            "lab": self.lab,
            "design": self.design,
            "predicted": self.predicted,
            "measured": self.measured,
            "run": self.run,
            "status": self.status,
            "reason": self.reason,
        }
        doc.update(self.extra)
        return _jsonable(doc)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, complex):
        return [value.real, value.imag]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def make_backend(
    opts: RunOptions,
    start: Start,
    n: int = 1,
    pushes: Sequence[Push] = (),
    seeds: Sequence[int] | None = None,
    params: Params | None = None,
    hand: Callable[[float], np.ndarray] | None = None,
    hand_channel: str = "cart",
) -> Any:
    """The backend named by ``--backend``, for ``n`` rigs."""
    params = params or opts.params
    if opts.backend == "sim":
        seeds = seeds if seeds is not None else [opts.seed + i for i in range(n)]
        return SimBackend(
            params,
            n=n,
            start=start,
            seeds=seeds,
            realtime=opts.realtime,
            pushes=pushes,
            hand=hand,
            hand_channel=hand_channel,
        )
    if opts.backend == "quanser":
        from labcli.backends.quanser import QuanserBackend

        if n != 1:
            raise UsageError("--backend quanser runs one rig at a time")
        return QuanserBackend(
            params,
            pendulum=start.pendulum != "absent",
            board_type=opts.board,
            board_id=opts.board_id,
        )
    raise UsageError(f"--backend {opts.backend!r}: use sim or quanser")


def check_track(reference_peak: float, params: Params, option: str = "--step") -> None:
    """Refuse a reference that would take the cart past the software track limit."""
    limit = params.rig.track_limit
    if abs(reference_peak) > limit:
        raise UsageError(
            f"{option}: a reference of {reference_peak:g} m would take the cart past the "
            f"software track limit of {limit:g} m; use at most {limit:g} m, or --no-run "
            "to only predict"
        )


@dataclass
class Execution:
    """The result of running and storing: outcome, file and the signals per run."""

    outcome: RunOutcome
    path: Path | None
    signals: list[dict[str, np.ndarray]]
    timing: dict[str, Any] | None = None  # tick timing on hardware


@dataclass
class Job:
    """One call of the run loop: ``backend.n`` rigs stored from run ``offset`` on."""

    backend: Any
    controller: Controller
    reference: Callable[[float], Any]
    spec: RunSpec
    offset: int = 0
    before: Callable[[], None] | None = None  # e.g. a prompt before a trial
    on_tick: Callable[[int, Any], None] | None = None  # e.g. a live display


def run_jobs(jobs: Sequence[Job], rig: Any, sink: Any) -> RunOutcome:
    """Run jobs one after another; stop at the first interrupted one."""
    rigs = []
    status, reason, error = COMPLETE, None, None
    for job in jobs:
        if job.before is not None:
            job.before()
        out = run_loop(
            job.backend, job.controller, job.reference, job.spec, rig, sink, offset=job.offset
        )
        rigs.extend(out.rigs)
        if out.status != COMPLETE and status == COMPLETE:
            status, reason, error = out.status, out.reason, out.error
        if out.status == INTERRUPTED:
            break
    return RunOutcome(status, reason, rigs, error)


def execute(
    opts: RunOptions,
    lab: str,
    jobs: Sequence[Job],
    meta: dict[str, Any],
    plans: list[RunPlan],
    analyse: Callable[[Execution], tuple[dict[str, Any], list[dict[str, Any]]]],
    keep: Sequence[str] = ("t", "x", "theta", "u", "ref"),
    store_signals: bool = True,
    study: bool = False,
) -> tuple[Execution, dict[str, Any]]:
    """Run designed controllers on the backend, store the runs, analyse them.

    ``plans`` has one entry per stored run (each rig of each job). ``analyse`` receives
    the execution (with the signals named in ``keep`` loaded) and returns the combined
    metrics and the metrics per stored run; both are written to the file. With
    ``store_signals=False`` the file holds the metrics of each run but no signals (large
    batch studies); the signals are analysed from memory. A ``study`` (Monte Carlo) is
    complete when it ran to its end: its rigs that stopped early are results, recorded per
    run, not a failure of the whole.
    """
    path: Path | None = None
    writer: RunWriter | None = None
    memory: MemorySink | None = None
    controller = jobs[0].controller
    if not opts.no_save:
        path = opts.out or default_run_path(lab, opts.runs_folder)
        full_meta = {
            "lab": lab,
            "command_line": opts.command_line,
            "backend": opts.backend,
            "params": opts.params.to_dict(),
            "controller": controller.describe(),
            "sample_rate": jobs[0].spec.rate,
            "duration": jobs[0].spec.duration,
            "seed": opts.seed,
            **meta,
        }
        try:
            writer = RunWriter(
                path, full_meta, plans, signals=controller.signals, store_signals=store_signals
            )
        except OSError as exc:
            raise LabcliError(f"cannot create the run file {path}: {exc}") from None
        for plan in plans:
            plan.predicted = {}  # written to the file: no need to hold it through the run
        sink: Any = writer
        if not store_signals:
            memory = MemorySink()
            sink = memory
    else:
        memory = MemorySink()
        sink = memory
    try:
        outcome = run_jobs(jobs, opts.params.rig, sink)
    except LabcliError:
        # the backend could not start (no board, no SDK): no run happened, keep no file
        if writer is not None:
            writer.abandon()
            path.unlink(missing_ok=True)  # type: ignore[union-attr]
        raise
    while len(outcome.rigs) < len(plans):  # runs never started (after an interrupt)
        outcome.rigs.append(RigOutcome(outcome.status, "not run", 0))
    if study and outcome.status == ABORTED:
        outcome.status, outcome.reason = COMPLETE, None
    hardware = [job.backend for job in jobs if hasattr(job.backend, "late_ticks")]
    keep = (*keep, "compute_time") if hardware else keep
    signals = _load_signals(path, memory, len(plans), keep)
    execution = Execution(outcome, path, signals)
    timing = None
    if hardware:
        from labcli.backends.quanser import tick_statistics

        times = [s["compute_time"] for s in signals if "compute_time" in s]
        timing = tick_statistics(np.concatenate(times) if times else np.zeros(0), jobs[0].spec.rate)
        timing["late_ticks"] = sum(b.late_ticks for b in hardware)
        # the board buffers samples: none is missed unless the buffer overran, which ends
        # the run with a board error
        overran = outcome.reason is not None and "fell behind" in outcome.reason
        timing["missed_samples"] = None if overran else 0
        timing["warnings"] = [w for b in hardware for w in b.warnings]
    execution.timing = timing
    try:
        metrics, per_run = analyse(execution)
    except Exception as exc:  # noqa: BLE001 - a failed analysis must not lose the run
        metrics, per_run = {"analysis_error": f"{type(exc).__name__}: {exc}"}, [{} for _ in plans]
    if writer is not None:
        runs = [(r.status, r.reason, m) for r, m in zip(outcome.rigs, per_run, strict=False)]
        writer.finish(
            outcome.status,
            outcome.reason,
            metrics,
            runs,
            extra={"timing": timing} if timing else None,
        )
    return execution, metrics


def _load_signals(
    path: Path | None, memory: MemorySink | None, n: int, keep: Sequence[str]
) -> list[dict[str, np.ndarray]]:
    if memory is not None:
        return [memory.signals(i) for i in range(n)]
    out = []
    with open_run_file(path) as f:  # type: ignore[arg-type]
        for i in range(n):
            group = f[f"runs/{i}/signals"] if n > 1 else f["signals"]
            out.append({name: group[name][()] for name in keep if name in group})
    return out
