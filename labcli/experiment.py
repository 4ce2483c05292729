"""The pipeline around the run loop: backend, prompts, jobs, store, analyse.

Every lab's procedure designs on the model, then hands this module its runs: the
controller and reference of each run, how the rig starts, and what to store. From there
the path is the same for every lab:

    jobs (one batch on a backend that steps many rigs, one run after another otherwise)
    -> run loop -> run file (streamed) -> the lab's one analysis -> metrics in the file

The analysis is the lab's own function from the registry
(:mod:`labcli.labs.registry`), called on the run as stored, which is exactly what
``labcli analyze`` calls on the saved file.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from labcli.analysis import AnalysisOptions
from labcli.backends import DEFAULT_BACKEND, create_backend
from labcli.backends.base import BackendRequest, BackendUnavailable, merge_diagnostics
from labcli.controllers import Controller
from labcli.errors import LabcliError, UsageError
from labcli.interrupts import uninterruptible
from labcli.outputs import disk_full, release, remove_own
from labcli.params import Params
from labcli.records import ScratchSink, is_long, loaded, thinned
from labcli.runner import (
    ABORTED,
    COMPLETE,
    INTERRUPTED,
    STORAGE_FAILURES,
    Interrupted,
    MemorySink,
    RigOutcome,
    RunOutcome,
    RunSpec,
    acting,
    run_loop,
    tick_statistics,
)
from labcli.storage import Run, RunPlan, RunWriter, default_run_path, json_roundtrip, read_run

#: prompt(run index, instruction): asks a person to get the rig ready for a run
Prompt = Callable[[int, str], None]

#: limits of every run: loop rate [Hz], length [s], and the fewest samples worth recording
MIN_RATE, MAX_RATE = 10.0, 20_000.0
MAX_DURATION = 3600.0
MIN_SAMPLES = 10


def check_shared(
    rate: float,
    duration: float | None = None,
    seed: int = 0,
    max_lag: float = 0.005,
    out: Path | None = None,
    no_save: bool = False,
) -> None:
    """The ranges of the options every lab shares, for the CLI and the Python API alike.

    Raises
    ------
    UsageError
        With the CLI's message (naming the option, e.g. ``--rate``) for a loop rate
        outside [:data:`MIN_RATE`, :data:`MAX_RATE`] Hz, a run time outside
        (0, :data:`MAX_DURATION`] s, a sample age limit outside [0.5 ms, 1 s], a seed
        outside [0, 2^32), or a run file named while none is to be kept.
    """
    if not MIN_RATE <= rate <= MAX_RATE:
        raise UsageError(
            f"--rate: the loop rate lies in [{MIN_RATE:g} Hz, {MAX_RATE / 1000:g} kHz] "
            f"(e.g. 1kHz), got {rate:g} Hz"
        )
    if duration is not None and not 0 < duration <= MAX_DURATION:
        raise UsageError(
            f"--duration: the run time lies in (0, {MAX_DURATION:g}] s (e.g. 3s), "
            f"got {duration:g} s"
        )
    if not 0.0005 <= max_lag <= 1.0:
        raise UsageError(f"--max-lag: a sample may be 0.5 ms to 1 s old, got {max_lag * 1000:g} ms")
    if not 0 <= seed < 2**32:
        raise UsageError(f"--seed: a seed lies in [0, 2^32), got {seed}")
    if out is not None and no_save:
        raise UsageError("--out and --no-save contradict each other: give one")


@dataclass
class RunOptions:
    """The options every lab command shares (see ``labcli <lab> --help``).

    ``prompt`` is called before each run on a backend that needs a person at the rig
    (the CLI asks for Enter, unless ``--yes``); None runs without asking.
    """

    params: Params
    backend: str = DEFAULT_BACKEND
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
    prompt: Prompt | None = None
    force: bool = False
    watchdog: bool = True
    #: on a rig with a person at it, a lab of several runs goes on after an aborted one
    #: (``--keep-going``); by default it stops at the first
    keep_going: bool = False
    max_lag: float = 0.005
    #: centre the cart before each run on a rig that has a person at it: True
    #: (``--centre``), False (``--no-centre``), None: the lab's own choice (the cart labs
    #: do when a person answers the prompt)
    centre: bool | None = None
    #: the labs add ``predicted_rig``, the run on the params file's own realism (the
    #: CLI: when ``--params`` is given, e.g. a file ``labcli identify`` wrote)
    predict_rig: bool = False
    #: ``--no-run`` makes the pre-lab figure's signals (``LabResult.preview``) even where
    #: they cost a simulation of the whole run (the swing-up: a few seconds); the CLI
    #: sets it with ``--plot``
    prelab: bool = False
    #: a live display of the run (:class:`RunMonitor`); None shows nothing
    monitor: RunMonitor | None = None
    #: announce(meta): called once the design is done, before the first prompt and run,
    #: with the run file's root attributes (``lab``, ``design``, ...): the CLI prints the
    #: design block here, so that it is on the screen while the run goes
    announce: Callable[[dict[str, Any]], None] | None = None
    #: progress(what, done, total) of long work before a run (a robust search's rig
    #: runs); None says nothing
    progress: Callable[[str, int, int], None] | None = None


class RunMonitor(Protocol):
    """A live display of a run: what :func:`execute` tells it while the loop goes.

    ``begin`` comes before the first run with what is run (``lab``, ``duration`` [s] of
    one run, ``runs`` one after another, ``rigs`` in all, ``label``, ``modes`` (the
    names of the controller's modes), ``vmax`` [V], ``rate`` [Hz], ``paced``); the monitor is then
    called with the newest values as samples reach the run file, a few times a second
    at most and never inside a tick's arithmetic: ``elapsed`` (run time of all runs so
    far) [s], ``run`` (0-based), ``t`` [s], ``x`` [m], ``theta`` [rad], ``u`` [V] and
    what the controller records of ``mode`` and the raw ``counts``; ``recent`` holds
    every sample of t, x, theta and u since the last call (a scope). ``pause`` comes
    before a prompt at the rig, ``end`` after the last run, with its status and reason.
    """

    def begin(self, info: dict[str, Any]) -> None: ...

    def __call__(self, values: dict[str, Any]) -> None: ...

    def pause(self) -> None: ...

    def end(self, status: str, reason: str | None) -> None: ...


@dataclass
class LabResult:
    """What a lab command computed: the CLI prints it, stores it and serialises it.

    ``recording`` is the run as stored (in memory with ``--no-save``), for figures.
    """

    lab: str
    design: dict[str, Any]
    predicted: dict[str, Any] | None
    measured: dict[str, Any] | None = None
    #: the limited prediction: the loop as it runs, on the ideal rig (:mod:`labcli.limited`)
    predicted_limited: dict[str, Any] | None = None
    #: with ``--params``: the loop on the params file's own realism, without noise
    predicted_rig: dict[str, Any] | None = None
    run: str | None = None
    status: str = COMPLETE
    reason: str | None = None
    rows: list[Any] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    recording: Run | None = None
    #: with --no-run: what the model predicts, as a run with nothing measured (the
    #: pre-lab figure; :func:`preview`)
    preview: Run | None = None

    def record(self, ex: Execution) -> None:
        """Take what a run measured, where it was stored, how it ended (and its timing)."""
        self.measured = ex.metrics
        self.run = str(ex.path) if ex.path else None
        self.status, self.reason = ex.outcome.status, ex.outcome.reason
        self.recording = ex.recording
        if ex.timing is not None:
            self.extra["timing"] = ex.timing
        if ex.predicted_rig is not None:
            self.predicted_rig = ex.predicted_rig

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` document: lab, design, predicted, predicted_limited (where the
        lab makes one), predicted_rig (with ``--params``), measured, run, status, reason
        (and what a lab adds, e.g. ``sweep``, ``timing``)."""
        doc = {
            "lab": self.lab,
            "design": self.design,
            "predicted": self.predicted,
            **({"predicted_limited": self.predicted_limited} if self.predicted_limited else {}),
            **({"predicted_rig": self.predicted_rig} if self.predicted_rig else {}),
            "measured": self.measured,
            "run": self.run,
            "status": self.status,
            "reason": self.reason,
        }
        doc.update(self.extra)
        return jsonable(doc)


def jsonable(value: Any) -> Any:
    """``value`` with numpy types, tuples and complex numbers made JSON; NaN and inf
    become None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, complex):
        return [value.real, value.imag]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def preview(
    lab: str,
    opts: RunOptions,
    meta: dict[str, Any],
    predicted: dict[str, Any],
    limited: dict[str, Any] | None = None,
) -> Run:
    """The prediction of a run that was not made, as a :class:`~labcli.storage.Run` with
    nothing measured: ``meta`` are its attributes (``design``, ``predicted_metrics``,
    ...), ``predicted`` and ``limited`` the signals the run file would hold under
    ``/predicted`` and ``/predicted_limited``. Figures draw it as the pre-lab figure."""
    attrs = json_roundtrip({"lab": lab, "params": opts.params.to_dict(), **meta})
    return Run(
        None,
        attrs,
        {},
        {k: np.asarray(v) for k, v in predicted.items()},
        {},
        {},
        predicted_limited={k: np.asarray(v) for k, v in (limited or {}).items()},
    )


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
class Job:
    """One call of the run loop: ``backend.n`` rigs stored from run ``offset`` on.

    ``instruction`` is what a person at the rig is asked to do before it starts;
    ``centre`` whether the lab centres the cart first by default (on a rig a person
    answers for: :func:`run_jobs`).
    """

    backend: Any
    controller: Controller
    reference: Callable[[float], Any]
    spec: RunSpec
    offset: int = 0
    instruction: str | None = None
    centre: bool = False
    #: how the job's rigs start (the rig prediction starts its simulated rigs so)
    request: BackendRequest | None = None


#: what a person is told when labcli centres the cart after the prompt
CENTRING_NOTE = (
    "labcli then centres the cart: it creeps to the -x end stop and back (keep clear; "
    "--no-centre to centre it yourself)"
)


def centres(opts: RunOptions, job: Job) -> bool:
    """Whether the cart of ``job`` is centred before it: as ``--centre``/``--no-centre``
    say, else the lab's choice, on a rig whose prompt a person answers (never with
    ``--yes``: nobody would be there to keep clear, and :func:`fan_out` asks a script
    to say), by a backend that can (a ``centre()``: the board's)."""
    if not job.backend.attended or not callable(getattr(job.backend, "centre", None)):
        return False
    if opts.centre is not None:
        return opts.centre
    return job.centre and opts.prompt is not None


def rig_request(opts: RunOptions, lab: str, **settings: Any) -> BackendRequest:
    """How the rigs of ``lab`` start: its parameters and the pose its sheet names (where
    the pendulum encoder is zeroed), with ``settings`` of
    :class:`~labcli.backends.base.BackendRequest` (``pose`` overrides the sheet's)."""
    from labcli.labs.registry import get_lab

    settings.setdefault("pose", get_lab(lab).pose)
    return BackendRequest(params=settings.pop("params", opts.params), **settings)


def make_backend(opts: RunOptions, request: BackendRequest) -> Any:
    """The backend named by ``--backend`` for ``request`` (with the shared options)."""
    request = replace(
        request,
        realtime=opts.realtime,
        watchdog=opts.watchdog,
        max_lag=opts.max_lag,
        board_type=opts.board or request.board_type,
        board_id=opts.board_id or request.board_id,
    )
    return create_backend(opts.backend, request)


def fan_out(
    opts: RunOptions,
    runs: int,
    request: BackendRequest | Callable[[list[int]], BackendRequest],
    controller: Callable[[list[int]], Controller],
    reference: Callable[[list[int]], Callable[[float], Any]],
    spec: RunSpec,
    instruction: str | None = None,
    seed: Callable[[int], int] | None = None,
    centre: bool = False,
    batch: int | None = None,
) -> list[Job]:
    """The jobs of ``runs`` runs: one batch on a backend that steps many rigs (or batches
    of at most ``batch`` rigs), one job per run on one that does not (each preceded by
    ``instruction``).

    Parameters
    ----------
    request
        How the rigs start (its ``n`` and ``seeds`` are set here), or a function giving
        it for the runs with given indices.
    controller, reference
        Build the controller and the reference ``reference(t)`` of the runs with the
        given indices (all of them in a batch, one otherwise).
    seed
        Noise seed of run ``i`` (default: ``--seed`` for every run, so that the runs of
        a sweep differ only in what the sweep changes).
    centre
        The lab centres the cart before each run by default (:func:`centres`); with
        ``--yes`` on a rig such a lab needs ``--centre`` or ``--no-centre``
        (:class:`~labcli.errors.UsageError` otherwise).
    """
    from labcli.backends import backend_class

    if spec.samples < MIN_SAMPLES or spec.duration > MAX_DURATION:
        raise UsageError(
            f"--duration: {spec.duration:g} s at {spec.rate:g} Hz is {spec.samples} sample(s); "
            f"a run records {MIN_SAMPLES} to {int(MAX_DURATION * spec.rate):,} "
            f"(at most {MAX_DURATION:g} s)"
        )
    cls = backend_class(opts.backend)
    if centre and opts.centre is None and opts.prompt is None and cls.attended:
        # nobody answers a prompt, so nobody says where the cart is or keeps clear of a
        # centring move: a script says which (the encoder zeroes wherever the cart is)
        raise UsageError(
            "--yes on a rig: say where the cart starts, --centre (labcli centres it: "
            "keep the track clear) or --no-centre (it is centred already); a cart left "
            "off centre runs into an end stop"
        )
    seed = seed or (lambda i: opts.seed)
    request_of = request if callable(request) else (lambda idx: request)
    if cls.batch or runs == 1:
        size = runs if batch is None else max(1, batch)
        batches = []
        for first in range(0, runs, size):
            idx = list(range(first, min(runs, first + size)))
            rigs = request_of(idx)
            if not callable(request) and len(idx) < runs:
                rigs = replace(rigs, params=rigs.params.rigs(idx, runs))
            rigs = replace(rigs, n=len(idx), seeds=tuple(seed(i) for i in idx))
            batches.append(
                Job(
                    make_backend(opts, rigs),
                    controller(idx),
                    reference(idx),
                    spec,
                    first,
                    instruction if first == 0 else None,
                    centre,
                    rigs,
                )
            )
        return batches
    jobs = []
    for i in range(runs):
        one = replace(request_of([i]), n=1, seeds=(seed(i),))
        jobs.append(
            Job(
                make_backend(opts, one),
                controller([i]),
                reference([i]),
                spec,
                offset=i,
                instruction=instruction,
                centre=centre,
                request=one,
            )
        )
    return jobs


def ask(opts: RunOptions, job: Job) -> None:
    """Ask the person at the rig to get it ready for ``job`` (on a backend that needs one);
    a stop at the prompt is :class:`~labcli.runner.Interrupted` saying so."""
    if opts.prompt is not None and job.instruction and job.backend.attended:
        if opts.monitor is not None:
            opts.monitor.pause()
        instruction = job.instruction
        if centres(opts, job) and job.backend.zero_pose == "absent":
            instruction = f"{instruction}; {CENTRING_NOTE}"
        try:
            opts.prompt(job.offset, instruction)
        except KeyboardInterrupt as exc:
            why = getattr(exc, "reason", None) or "interrupted by the user (Ctrl-C)"
            raise Interrupted(f"{why}, at the prompt before run {job.offset + 1}") from None


def run_jobs(
    jobs: Sequence[Job],
    opts: RunOptions,
    sink: Any,
    asked: int = 0,
    ended: Callable[[Job, RunOutcome], None] | None = None,
) -> RunOutcome:
    """Run jobs one after another (the first ``asked`` were prompted for already); stop at
    the first interrupted one, and at a prompt that was not answered. ``ended(job,
    outcome)`` is called as each job ends (a study analyses its rigs there)."""
    rigs = []
    status, reason, error = COMPLETE, None, None
    stop_time = None
    for i, job in enumerate(jobs):
        # with the pendulum mounted the cart is centred before the prompt (the person then
        # readies the pendulum); a cart alone after it (the person keeps clear)
        after = job.backend.zero_pose == "absent"
        if centres(opts, job) and not after:
            job.backend.centre()
        if i >= asked:
            try:
                ask(opts, job)
            except Interrupted as exc:
                status, reason = INTERRUPTED, exc.reason
                break
        if centres(opts, job) and after:
            job.backend.centre()
        out = run_loop(
            job.backend,
            job.controller,
            job.reference,
            job.spec,
            opts.params.rig,
            sink,
            offset=job.offset,
        )
        rigs.extend(out.rigs)
        if ended is not None:
            ended(job, out)
        stop_time = out.stop_time if out.stop_time is not None else stop_time
        if out.status != COMPLETE and status == COMPLETE:
            status, reason, error = out.status, out.reason, out.error
        if out.status == INTERRUPTED or out.late is not None:
            return RunOutcome(status, reason, rigs, error, stop_time, out.late)
        if (
            out.status == ABORTED
            and job.backend.attended
            and not opts.keep_going
            and i + 1 < len(jobs)
        ):
            # a real rig's run that was aborted (late, or stopped): the next would meet the
            # same PC or the same rig (and identify would fit runs that say nothing)
            reason = f"{reason}; the runs after it were not made (--keep-going makes them)"
            return RunOutcome(status, reason, rigs, error, stop_time)
    return RunOutcome(status, reason, rigs, error, stop_time)


def reserve_run_file(opts: RunOptions, lab: str) -> tuple[Path, Path]:
    """Where the run is written and the name it ends under: ``--out`` reserved atomically
    (refused if it exists), or a new ``runs/<date>-<time>-<lab>[-i].h5``, written in
    place; with ``--force``, a temporary file beside ``--out`` that replaces it by a
    rename once the run is stored (:func:`~labcli.outputs.install`), so that the old file
    survives whole until a complete new one takes its name. ``--force`` never replaces
    anything but a regular file that no other run is writing."""
    from labcli.outputs import check_replaceable, create_exclusive, hold, release, temporary_beside

    if opts.out is None:
        path = default_run_path(lab, opts.runs_folder)
        return path, path
    if not opts.force or not os.path.lexists(opts.out):
        try:  # nothing to replace: the name is reserved as without --force
            create_exclusive(opts.out)
            return opts.out, opts.out
        except UsageError:
            if not opts.force:
                raise
    check_replaceable(opts.out)
    hold(opts.out)  # until the run replaces it: another run asked for it is refused
    opts.out.parent.mkdir(parents=True, exist_ok=True)
    try:
        return temporary_beside(opts.out), opts.out
    except OSError as exc:
        release(opts.out)
        raise UsageError(f"--out: cannot write {opts.out}: {exc.strerror or exc}") from None


class MonitoredSink:
    """A sink that also hands the newest values of the runs to a :class:`RunMonitor`.

    It sees the samples as the loop hands them to the file (a block every 0.25 s; on a
    paced run from the writer thread, :mod:`labcli.writer_thread`), so the display is
    drawn outside the loop's ticks, at most ``rate`` times a second. Of a batch it
    follows the first rig; of runs one after another, the one going.
    """

    NAMES = ("t", "x", "theta", "u", "mode", "counts")
    #: the signals handed on whole (``recent``: every sample since the last call)
    TRACES = ("t", "x", "theta", "u")

    def __init__(
        self,
        sink: Any,
        monitor: RunMonitor,
        firsts: Sequence[int],
        duration: float,
        rate: float = 10.0,
    ):
        self.sink, self.monitor = sink, monitor
        self.path = getattr(sink, "path", None)
        self.firsts = {offset: i for i, offset in enumerate(firsts)}
        self.duration = duration
        self.period = 1.0 / rate
        self.latest: dict[str, Any] = {}
        self.recent: dict[str, list[Any]] = {}
        self.shown = -math.inf

    def append(self, run: int, block: dict[str, Any], start: int | None = None) -> None:
        """Store the samples, and note the newest values of the run followed."""
        self.sink.append(run, block, start)
        job = self.firsts.get(run)
        if job is None:
            return
        for name, values in block.items():
            if name in self.NAMES and len(values):
                last = np.asarray(values[-1])
                self.latest[name] = last.tolist() if last.ndim else float(last)
                if name in self.TRACES:
                    self.recent.setdefault(name, []).append(np.asarray(values).reshape(-1))
        self.latest["run"] = job
        self.latest["elapsed"] = job * self.duration + self.latest.get("t", 0.0)

    def flush(self) -> None:
        """Flush the sink, then show the newest values if it is time."""
        import time

        self.sink.flush()
        now = time.monotonic()
        if self.latest and now - self.shown >= self.period:
            self.shown = now
            recent = {k: np.concatenate(v) for k, v in self.recent.items()}
            self.recent = {}
            self.monitor({**self.latest, "recent": recent})


@dataclass
class Execution:
    """The result of running, storing and analysing."""

    outcome: RunOutcome
    path: Path | None
    recording: Run
    metrics: dict[str, Any]
    per_run: list[dict[str, Any]]
    timing: dict[str, Any] | None = None  # tick timing of a paced backend
    #: the metrics of the run on the params file's own realism (``--params``), or None
    predicted_rig: dict[str, Any] | None = None


def execute(
    opts: RunOptions,
    lab: str,
    jobs: Sequence[Job],
    meta: dict[str, Any],
    plans: list[RunPlan],
    store_signals: bool = True,
    study: bool = False,
) -> Execution:
    """Run designed controllers on the backend, store the runs, analyse them.

    Parameters
    ----------
    lab
        The lab's name: its analysis is taken from the registry.
    jobs
        What to run (see :func:`fan_out`).
    meta
        Root attributes of the run file beyond the common ones (design, reference, ...).
    plans
        One entry per stored run (each rig of each job).
    store_signals
        False keeps the file to metrics and metadata (large batch studies); the signals
        are analysed from memory.
    study
        A Monte Carlo study is complete when it ran to its end: its rigs that stopped
        early are results, recorded per run, not a failure of the whole.
    """
    from labcli.labs.registry import get_lab

    spec = get_lab(lab)
    controller = jobs[0].controller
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
    if opts.predict_rig and not study:
        from labcli.limited import predict_jobs

        full_meta["predicted_rig_metrics"] = predict_jobs(opts.params, jobs, plans, spec, full_meta)
    # a long run (an hour: 3.6 million samples) is analysed from disk, a chunk at a time,
    # and held in memory afterwards at a bounded resolution (labcli.records)
    long = is_long(jobs[0].spec.samples) and not study
    if long:  # every lab's predictions are stored at the bounded resolution
        for plan in plans:
            plan.predicted, plan.limited, plan.rig = (
                thinned(p) for p in (plan.predicted, plan.limited, plan.rig)
            )
    memory: Any = None
    if opts.no_save or not store_signals:
        memory = ScratchSink() if long else MemorySink()
    try:
        return _execute(opts, spec, jobs, full_meta, plans, memory, store_signals, study, long)
    finally:
        if isinstance(memory, ScratchSink):
            memory.close()


def _execute(
    opts: RunOptions,
    spec: Any,
    jobs: Sequence[Job],
    full_meta: dict[str, Any],
    plans: list[RunPlan],
    memory: Any,
    store_signals: bool,
    study: bool,
    long: bool,
) -> Execution:
    """:func:`execute` from its sink on: ask, run, store, analyse."""
    path: Path | None = None
    writer: RunWriter | None = None
    controller = jobs[0].controller
    lab = full_meta["lab"]
    # a study analyses each batch of rigs as it ends and keeps only their metrics: its
    # memory is that of one batch (STUDY_BATCH rigs), whatever the number of runs
    # (--no-save --keep-signals keeps the samples in memory: they are not dropped)
    keep = opts.no_save and store_signals
    studied = (
        StudyAnalysis(spec, full_meta, plans, memory or MemorySink(), drop=not keep)
        if study
        else None
    )
    if opts.announce is not None:
        opts.announce(full_meta)
    # what the backend needs installed is checked before anyone is asked to ready the rig
    installed = getattr(type(jobs[0].backend), "check_installed", None)
    if installed is not None:
        installed()
    # the first prompt comes before the file: a person who does not answer leaves no file
    ask(opts, jobs[0])
    final: Path | None = None
    try:  # from the reservation to the first sample a stop leaves no file behind
        if not opts.no_save:
            path, final = reserve_run_file(opts, lab)
            writer = _open_writer(path, full_meta, plans, controller, store_signals, jobs[0])
            if memory is None:
                for plan in plans:
                    plan.predicted = {}  # written to the file: no need to hold it in the run
        sink: Any = memory if memory is not None else writer
        if studied is not None and memory is None:
            sink = TeeSink(writer, studied.memory)  # the file keeps the signals too
        if opts.monitor is not None:
            sink = MonitoredSink(
                sink, opts.monitor, [j.offset for j in jobs], jobs[0].spec.duration
            )
            opts.monitor.begin(
                {
                    "lab": lab,
                    "duration": jobs[0].spec.duration,
                    "runs": len(jobs),
                    "rigs": len(plans),
                    "label": plans[0].label if len(plans) == 1 else f"{len(plans)} runs",
                    "modes": controller.describe().get("modes") or {},
                    "vmax": opts.params.rig.vmax,
                    "paced": bool(jobs[0].backend.paced),
                    "backend": opts.backend,
                    "counts": spec.live_counts,
                    "rate": jobs[0].spec.rate,
                    "saved": writer is not None,
                }
            )
        outcome = run_jobs(jobs, opts, sink, asked=1, ended=studied.job_ended if studied else None)
    except BaseException as exc:
        if isinstance(exc, BackendUnavailable) and opts.monitor is not None:
            opts.monitor.end(INTERRUPTED, "the backend could not start")
        with uninterruptible():
            _unstarted(path, writer, exc)
            if path != final:
                release(final)
        raise
    if opts.monitor is not None:
        opts.monitor.end(outcome.status, outcome.reason)
    if outcome.status == INTERRUPTED and outcome.stop_time is None and writer is not None:
        # stopped before the first sample (during the board's start-up): nothing to keep
        writer.abandon()
        remove_own(path)
        if path != final:
            release(final)
        raise outcome.late or Interrupted(f"{outcome.reason}: nothing was recorded, no file kept")
    with uninterruptible():  # the file is finished whatever signal comes now
        ex = _finish(
            opts, spec, jobs, full_meta, plans, outcome, writer, memory, path, studied, long
        )
        if path is not None and final is not None and path != final:
            _install_run(path, final, ex)
    if outcome.late is not None:  # a second stop during the teardown: the run is stored
        raise outcome.late
    return ex


def _open_writer(
    path: Path,
    meta: dict[str, Any],
    plans: list[RunPlan],
    controller: Any,
    store_signals: bool,
    job: Job,
) -> RunWriter:
    """The run file's writer at ``path`` (reserved); a file that cannot be created is
    removed again, with one line saying why (a full disk: exit 1; else exit 2)."""
    try:
        return RunWriter(
            path,
            meta,
            plans,
            signals=controller.signals,
            store_signals=store_signals,
            counts_dtype=job.backend.counts_dtype,
        )
    except OSError as exc:
        remove_own(path)
        if disk_full(exc):
            raise LabcliError(
                f"the disk is full: no room for the run file {path}; nothing was run"
            ) from None
        raise UsageError(f"cannot create the run file {path}: {exc}") from None


def _unstarted(path: Path | None, writer: RunWriter | None, exc: BaseException) -> None:
    """A stop or failure before the loop returned: with no sample recorded, the file is
    removed (nothing ran); with samples (which the loop should have stored itself), it
    is finished as interrupted, so that nothing recorded is lost."""
    if writer is not None and any(writer.lengths):
        reason = str(exc) or type(exc).__name__
        writer.close_stream(INTERRUPTED, f"stopped before the run ended: {reason}")
        return
    if writer is not None:
        writer.abandon()
    remove_own(path)


def _install_run(path: Path, final: Path, ex: Execution) -> None:
    """The complete run file ``path`` takes its name ``final`` (``--force``); a ``final``
    that has meanwhile become what labcli does not replace keeps the run under ``path``,
    renamed to a visible free name beside it, and says so."""
    from labcli.outputs import install

    try:
        install(path, final)
    except UsageError as exc:
        kept = final.with_name(f"{final.stem}-kept{final.suffix}")
        i = 1
        while os.path.lexists(kept):
            kept = final.with_name(f"{final.stem}-kept-{i}{final.suffix}")
            i += 1
        os.replace(path, kept)  # our own file, renamed: the run is not lost
        ex.path = kept
        ex.recording.path = kept
        raise LabcliError(f"{exc}; the run is kept as {kept}") from None
    ex.path = final
    ex.recording.path = final


def _finish(
    opts: RunOptions,
    spec: Any,
    jobs: Sequence[Job],
    full_meta: dict[str, Any],
    plans: list[RunPlan],
    outcome: RunOutcome,
    writer: RunWriter | None,
    memory: MemorySink | None,
    path: Path | None,
    studied: StudyAnalysis | None,
    long: bool = False,
) -> Execution:
    """Record how the run ended, read it back, analyse it (a study: combine the metrics
    of its rigs, analysed batch by batch), store the metrics. A ``long`` run is read
    from its file (or its scratch file) by slices, and kept at a bounded resolution."""
    study = studied is not None
    while len(outcome.rigs) < len(plans):  # runs never started (after an interrupt)
        outcome.rigs.append(RigOutcome(outcome.status, "not run", 0))
    stored_failure = (outcome.reason or "").startswith(STORAGE_FAILURES)
    if study and outcome.status == ABORTED and not stored_failure:
        # a study's rigs abort on their own (a cart past the track): results, recorded
        # per run; a file that could take no more samples stops the whole study
        outcome.status, outcome.reason = COMPLETE, None
    diagnostics = [d for d in (job.backend.diagnostics() for job in jobs) if d is not None]
    runs = [(r.status, r.reason) for r in outcome.rigs[: len(plans)]]
    stop = {
        "t": outcome.stop_time,
        "volts": 0.0,
        "note": "labcli wrote 0 V to the motor after the last recorded sample",
    }
    if writer is not None:
        writer.close_stream(outcome.status, outcome.reason, runs, stop=stop)
    wanted = (*spec.signals, "compute_time", "acted") if diagnostics else spec.signals
    if memory is None:
        recording = read_run(path, load_signals=wanted, lazy=long)  # type: ignore[arg-type]
    else:
        recording = memory_run(full_meta, plans, memory, outcome, path)
    try:
        timing = _timing(recording, diagnostics, jobs[0].spec.rate) if diagnostics else None
        try:
            if studied is not None:
                per_run = studied.per_run(recording)
                metrics = spec.combine(per_run, recording)
            else:
                # an analysis that does not read in chunks takes each run of a long
                # file in memory, one at a time (a no-op for a run in memory)
                each = None if spec.reads_in_chunks else partial(loaded, names=wanted)
                metrics, per_run = spec.analyse_run(recording, AnalysisOptions(), each)
        except Exception as exc:
            metrics = {"analysis_error": f"{type(exc).__name__}: {exc}"}
            per_run = [{} for _ in plans]
    finally:
        if long:  # what the command keeps for its figures: every k-th sample
            for sub in (recording, *recording.runs):
                sub.signals = thinned(sub.signals)
            recording.close()
    if writer is not None:
        writer.write_results(
            metrics,
            per_run,
            extra={"timing": timing} if timing else None,
            table="monte_carlo" if study else None,
        )
    recording.metrics = metrics
    for sub, m in zip(recording.runs, per_run, strict=False):
        sub.metrics = m
    return Execution(
        outcome, path, recording, metrics, per_run, timing, full_meta.get("predicted_rig_metrics")
    )


#: the most rigs a study (a Monte Carlo) steps at once: its memory is one batch's
STUDY_BATCH = 100


class TeeSink:
    """Hands every block to two sinks (a study's file and the memory it is analysed from)."""

    def __init__(self, first: Any, second: Any) -> None:
        self.first, self.second = first, second
        # the file a failure names (the run loop's one line): the first sink's
        self.path = getattr(first, "path", "the run file")

    def append(self, run: int, block: dict[str, Any], start: int | None = None) -> None:
        """Append the block to both sinks."""
        self.first.append(run, block, start)
        self.second.append(run, block, start)

    def flush(self) -> None:
        """Flush both sinks."""
        self.first.flush()
        self.second.flush()


class StudyAnalysis:
    """The metrics of a study's rigs, each analysed as its batch ends (by the lab's own
    analysis of the rig's samples in ``memory``), after which its samples are dropped."""

    def __init__(
        self,
        spec: Any,
        meta: dict[str, Any],
        plans: list[RunPlan],
        memory: MemorySink,
        drop: bool = True,
    ) -> None:
        self.spec, self.meta, self.plans, self.memory = spec, meta, plans, memory
        self.drop = drop  # False: the samples stay in memory (the only place they are)
        self.metrics: dict[int, dict[str, Any]] = {}

    def job_ended(self, job: Job, outcome: RunOutcome) -> None:
        """Analyse the rigs of ``job`` (as the run file would hold them) and drop their
        samples."""
        first = job.offset
        rigs = range(first, first + len(outcome.rigs))
        run = memory_run(self.meta, self.plans, self.memory, outcome, None, first)
        for i, sub in zip(rigs, run.runs or [run], strict=True):
            try:
                self.spec.check(sub)
                self.metrics[i] = self.spec.analyse(sub, AnalysisOptions())
            except Exception as exc:
                self.metrics[i] = {"analysis_error": f"{type(exc).__name__}: {exc}"}
            if self.drop:
                self.memory.drop(i)

    def per_run(self, recording: Run) -> list[dict[str, Any]]:
        """The metrics of every stored run (a rig never run: nothing measured)."""
        return [self.metrics.get(i, {}) for i in range(len(recording.runs or [recording]))]


def memory_run(
    meta: dict[str, Any],
    plans: list[RunPlan],
    memory: MemorySink,
    outcome: RunOutcome,
    path: Path | None,
    first: int = 0,
) -> Run:
    """The run as the file would hold it, from the samples kept in memory (of the stored
    runs from ``first`` on, one per rig of ``outcome``: all of them, or one batch's)."""
    attrs = json_roundtrip(meta)
    attrs.update(status=outcome.status, reason=outcome.reason or "", n_runs=len(plans))

    def one(i: int, plan: RunPlan, group: dict[str, Any]) -> Run:
        signals = memory.signals(i)
        predicted = {k: np.asarray(v) for k, v in plan.predicted.items()}
        limited = {k: np.asarray(v) for k, v in plan.limited.items()}
        rig = {k: np.asarray(v) for k, v in plan.rig.items()}
        return Run(
            path, group, signals, predicted, {}, {}, predicted_limited=limited, predicted_rig=rig
        )

    if len(plans) == 1:
        return one(0, plans[0], attrs)
    run = Run(path, attrs, {}, {}, {}, {})
    for i, rig in enumerate(outcome.rigs[: len(plans) - first], first):
        plan = plans[i]
        group = {
            **attrs,
            **json_roundtrip({"label": plan.label, "settings": plan.settings}),
            "status": rig.status,
            "reason": rig.reason or "",
        }
        run.runs.append(one(i, plan, group))
    return run


def _timing(recording: Run, diagnostics: list[dict[str, Any]], rate: float) -> dict[str, Any]:
    """Tick timing of a paced backend: compute-time statistics and what it reported."""
    subs = recording.runs or [recording]
    times = [s.signals["compute_time"] for s in subs if "compute_time" in s.signals]
    timing: dict[str, Any] = tick_statistics(np.concatenate(times) if times else np.zeros(0), rate)
    for key, value in merge_diagnostics(diagnostics).items():
        timing.setdefault(key, value)
    acted = [s.signals["acted"] for s in subs if "acted" in s.signals]
    timing.update(acting(acted, rate, timing.get("max_acted_lag"), timing.get("max_lag_allowed")))
    return timing
