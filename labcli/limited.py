"""What the ideal rig will do: the limited prediction.

The course's prediction (``predicted``) is the linear model with a continuous controller
and no voltage limit; it reproduces the lab book. The loop that runs differs: the
controller is discrete at the loop rate (Tustin for the PD), the voltage is clipped to
+/- vmax, and the plant is nonlinear. The limited prediction is that loop: the lab's own
runtime controller in the one run loop, on the simulator with every realism term off
(no friction, noise, quantisation, delay or end stops: the shipped ``ip02-ideal`` realism
on the user's plant and rig). It is what a run on ``--params ideal`` records, and a search
on it is a batch of such runs, one rig per design.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labcli.params import Params

#: the signals a limited prediction keeps, per rig
KEPT = ("x", "u", "u_cmd", "ref", "theta")


def ideal_params(params: Params) -> Params:
    """``params`` with the realism of the shipped ideal rig (every term off)."""
    from labcli.params import load_params

    return params.replace(sim=load_params("ideal").sim)


def own_realism(params: Params) -> Params:
    """``params`` with their own realism (friction, gain, delay, limits: a fitted rig's)
    and no encoder noise: the rig prediction (``predicted_rig``)."""
    import dataclasses

    return params.replace(
        sim=dataclasses.replace(params.sim, cart_noise_counts=0.0, pendulum_noise_counts=0.0)
    )


class _ArraySink:
    """Keeps :data:`KEPT` of every rig in preallocated arrays ``(n, steps)``; it takes
    all rigs' samples at once (``takes_rigs``)."""

    takes_rigs = True

    def __init__(self, n: int, steps: int) -> None:
        self.t = np.zeros(steps)
        self.arrays = {name: np.full((n, steps), np.nan) for name in KEPT}

    def append(self, run: int, block: dict[str, NDArray], start: int | None = None) -> None:
        """Copy the block's kept signals ``(samples, rigs)`` into place (``start`` is
        always given)."""
        at = 0 if start is None else start
        for name, values in block.items():
            if name == "t":
                self.t[at : at + len(values)] = values
            elif name in self.arrays:
                self.arrays[name][:, at : at + len(values)] = values.T

    def flush(self) -> None:
        """Nothing to make durable."""


@dataclass(frozen=True)
class LimitedRuns:
    """Limited predictions of ``n`` designs on one time grid.

    Attributes
    ----------
    t
        Sample times ``(steps,)`` [s].
    x, u, u_cmd, ref, theta
        ``(n, steps)``: cart position [m], applied and commanded voltage [V], reference
        [m], pendulum angle [rad]; NaN after a rig's run ended early.
    ends
        Samples each rig recorded.
    reasons
        Why a rig stopped early (None: it ran to the end).
    vmax
        The voltage limit [V].
    """

    t: NDArray
    x: NDArray
    u: NDArray
    u_cmd: NDArray
    ref: NDArray
    theta: NDArray
    ends: list[int]
    reasons: list[str | None]
    vmax: float
    #: design 0's :meth:`saturation`, taken from the whole record where the arrays hold
    #: a long run at a bounded resolution (:func:`predict_limited`)
    saturated: dict[str, float] | None = None

    def signals(self, i: int = 0) -> dict[str, NDArray]:
        """Design ``i``'s samples as stored in ``/predicted_limited`` (t, x, u, u_cmd, ref)."""
        m = self.ends[i]
        return {
            "t": self.t[:m].copy(),
            **{name: getattr(self, name)[i, :m].copy() for name in ("x", "u", "u_cmd", "ref")},
        }

    def approaching(self, final: float) -> NDArray:
        """``(n,)`` True for the designs still on their way to ``final`` [m] at the end
        of the record: their furthest point toward it is their last sample, which is
        short of it by more than a millionth of a millionth. Their first peak, if any, is
        still to come."""
        x = np.nan_to_num(self.x)
        start = x[:, :1]
        toward = (x - start) * np.sign(final - start)
        gap = np.abs(final - x[:, -1]) > 1e-12 * np.abs(final - start[:, 0])
        ran = np.array([r is None for r in self.reasons])
        return ran & gap & (np.argmax(toward, axis=-1) == x.shape[-1] - 1)

    def saturation(self, i: int = 0) -> dict[str, float]:
        """How hard design ``i`` drives the motor: the largest voltage asked for [V], the
        time the voltage sat at the limit [s] and that time's share of the run, and the
        limit itself [V]."""
        if self.saturated is not None and i == 0:
            return dict(self.saturated)
        m = self.ends[i]
        dt = float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0
        return saturation_of(self.u_cmd[i, :m], dt, self.vmax)

    def as_run(self, attrs: dict[str, Any], i: int = 0) -> Any:
        """Design ``i`` as a stored run with ``attrs`` (the run's design and reference),
        for the lab's own analysis."""
        from labcli.storage import Run

        return Run(None, attrs, self.signals(i), {}, {}, {})

    def step_metrics(
        self, step: float, settling_band: float = 0.02, final: float | None = None
    ) -> dict[str, NDArray]:
        """Step metrics of every design's cart position (arrays ``(n,)``; NaN for a design
        whose run ended early): as the run's analysis takes them, or measured against a
        known ``final`` value [m]."""
        from labcli.analysis import step_metrics_batch

        # the ideal rig has no noise: its records are never smoothed, so skip the check
        out = step_metrics_batch(
            self.t,
            np.nan_to_num(self.x),
            reference=step,
            settling_band=settling_band,
            smooth=False,
            final=final,
        )
        failed = np.array([r is not None for r in self.reasons])
        for values in out.values():
            values[failed] = np.nan
        return out


def saturation_of(u_cmd: Any, dt: float, vmax: float) -> dict[str, float]:
    """:meth:`LimitedRuns.saturation` of the commanded voltage ``u_cmd`` [V] sampled
    every ``dt`` [s] (an array, or a record read a chunk at a time)."""
    from labcli.step_long import chunks

    m = len(u_cmd)
    at_limit, most = 0, 0.0
    for a, b in chunks(m):
        asked = np.abs(np.asarray(u_cmd[a:b]))
        at_limit += int(np.count_nonzero(asked >= vmax * (1 - 1e-9)))
        most = max(most, float(asked.max()))
    return {
        "vmax": vmax,
        "u_cmd_max": most,
        "saturated_time": at_limit * dt,
        "saturated_share": at_limit / m if m else 0.0,
    }


def _run_ideal(
    params: Params,
    controller: Any,
    reference: Callable[[float], Any],
    spec: Any,
    sink: Any,
    n: int,
    pose: str,
    theta: float,
) -> Any:
    """Run ``controller`` on ``n`` ideal rigs into ``sink``; the outcome (a failure of
    the simulation raised)."""
    from labcli.backends import model_backend
    from labcli.backends.base import BackendRequest
    from labcli.runner import run_loop

    ideal = ideal_params(params)
    backend = model_backend(BackendRequest(params=ideal, n=n, pose=pose, theta=theta))
    outcome = run_loop(backend, controller, reference, spec, ideal.rig, sink)
    if outcome.late is not None:
        raise outcome.late
    if outcome.error is not None:
        raise RuntimeError(f"the limited prediction failed: {outcome.reason}")
    return outcome


def simulate_ideal(
    params: Params,
    controller: Any,
    reference: Callable[[float], Any],
    rate: float,
    duration: float,
    n: int = 1,
    pose: str = "absent",
    theta: float = 0.0,
    balancing: bool = False,
) -> LimitedRuns:
    """Run ``controller`` on ``n`` ideal virtual rigs (one per design) at ``rate`` [Hz].

    Parameters
    ----------
    params
        The user's parameters; their realism is replaced by the ideal rig's.
    controller
        The runtime controller, its gains scalars or one per rig.
    reference
        ``reference(t)`` [m], a scalar or one per rig.
    rate, duration
        Loop rate [Hz] and run time [s], as the run will use.
    pose, theta
        Where the pendulum encoder is zeroed, and the start's angle from it [rad].
    balancing
        The supervisor ends a rig whose pendulum fell.
    """
    from labcli.runner import RunSpec

    spec = RunSpec(rate=rate, duration=duration, balancing=balancing)
    sink = _ArraySink(n, spec.samples)
    outcome = _run_ideal(params, controller, reference, spec, sink, n, pose, theta)
    for i, rig in enumerate(outcome.rigs):  # the samples after a rig's end are not its own
        for values in sink.arrays.values():
            values[i, rig.samples :] = np.nan
    return LimitedRuns(
        sink.t,
        *(sink.arrays[name] for name in ("x", "u", "u_cmd", "ref", "theta")),
        ends=[r.samples for r in outcome.rigs],
        reasons=[r.reason for r in outcome.rigs],
        vmax=float(ideal_params(params).rig.vmax),
    )


def _predict_long(
    analyse: Callable[[Any, Any], dict[str, Any]],
    attrs: dict[str, Any],
    params: Params,
    controller: Any,
    reference: Callable[[float], Any],
    spec: Any,
    pose: str = "absent",
    theta: float = 0.0,
) -> tuple[dict[str, Any], LimitedRuns]:
    """:func:`predict_limited` of a long run: simulated into a scratch file, analysed
    from it a chunk at a time, kept at a bounded resolution (:mod:`labcli.records`)."""
    from labcli.analysis import AnalysisOptions
    from labcli.records import ScratchSink, thinned
    from labcli.storage import Run

    vmax = float(ideal_params(params).rig.vmax)
    scratch = ScratchSink()
    try:
        outcome = _run_ideal(params, controller, reference, spec, scratch, 1, pose, theta)
        recorded = scratch.signals(0)
        kept = {k: recorded[k] for k in ("t", *KEPT) if k in recorded}
        m = len(kept.get("t", ()))
        run = Run(None, {**attrs, "params": {"rig": {"vmax": vmax}}}, kept, {}, {}, {})
        metrics = analyse(run, AnalysisOptions()) if m > 1 else {}
        dt = 1.0 / spec.rate
        saturated = saturation_of(recorded["u_cmd"], dt, vmax) if m else saturation_of([], dt, vmax)
        view = thinned(kept)
    finally:
        scratch.close()
    samples = len(view.get("t", ()))
    runs = LimitedRuns(
        view.get("t", np.zeros(0)),
        *(
            view.get(name, np.full(samples, np.nan))[None]
            for name in ("x", "u", "u_cmd", "ref", "theta")
        ),
        ends=[samples],
        reasons=[outcome.rigs[0].reason],
        vmax=vmax,
        saturated=saturated,
    )
    metrics.update(runs.saturation())
    if runs.reasons[0] is not None:
        metrics["stopped"] = runs.reasons[0]
    return metrics, runs


def simulate_ideal_signals(
    request: Any, controller: Any, reference: Callable[[float], Any], spec: Any
) -> dict[str, NDArray]:
    """Every signal one run of ``controller`` records on the ideal rig (its mode, energy
    and estimates too), its rig started as ``request`` (a
    :class:`~labcli.backends.base.BackendRequest`) says, run as ``spec`` (a
    :class:`~labcli.runner.RunSpec`): the pre-lab of a lab whose model is the nonlinear
    loop itself (the swing-up)."""
    from dataclasses import replace

    from labcli.backends import model_backend
    from labcli.runner import MemorySink, run_loop

    ideal = ideal_params(request.params)
    request = replace(request, params=ideal, n=1, realtime=False, watchdog=False)
    sink = MemorySink()
    outcome = run_loop(model_backend(request), controller, reference, spec, ideal.rig, sink)
    if outcome.late is not None:
        raise outcome.late
    if outcome.error is not None:
        raise RuntimeError(f"the ideal rig's simulation failed: {outcome.reason}")
    return sink.signals(0)


def saturation_note(runs: LimitedRuns, i: int = 0) -> str | None:
    """One line when design ``i`` saturates: the voltage asked for and the time at the
    limit (None when it never reaches the limit)."""
    sat = runs.saturation(i)
    if sat["saturated_time"] <= 0:
        return None
    return (
        f"the design saturates: it asks for up to {sat['u_cmd_max']:.3g} V and sits at the "
        f"{runs.vmax:g} V limit for {sat['saturated_time']:.3g} s "
        f"({100 * sat['saturated_share']:.1f} % of the run); the limited prediction "
        "includes the limit, the model's does not"
    )


def predict_limited(
    analyse: Callable[[Any, Any], dict[str, Any]],
    attrs: dict[str, Any],
    params: Params,
    controller: Any,
    reference: Callable[[float], Any],
    rate: float,
    duration: float,
    **start: Any,
) -> tuple[dict[str, Any], LimitedRuns]:
    """The limited prediction of one design, analysed by the lab's own ``analyse``.

    Returns the metrics the run will be judged by (plus ``u_cmd_max`` [V],
    ``saturated_time`` [s] and ``saturated_share``) and the predicted run.
    ``start`` passes ``pose``, ``theta`` and ``balancing`` to :func:`simulate_ideal`.
    """
    from labcli.analysis import AnalysisOptions
    from labcli.records import is_long
    from labcli.runner import RunSpec

    spec = RunSpec(rate=rate, duration=duration, balancing=start.get("balancing", False))
    if is_long(spec.samples):
        start.pop("balancing", None)
        return _predict_long(analyse, attrs, params, controller, reference, spec, **start)
    runs = simulate_ideal(params, controller, reference, rate, duration, **start)
    attrs = {**attrs, "params": {"rig": {"vmax": runs.vmax}}}
    metrics = analyse(runs.as_run(attrs), AnalysisOptions()) if runs.ends[0] > 1 else {}
    metrics.update(runs.saturation())
    if runs.reasons[0] is not None:
        metrics["stopped"] = runs.reasons[0]
    return metrics, runs


def predict_jobs(
    params: Params, jobs: Sequence[Any], plans: list[Any], lab: Any, meta: dict[str, Any]
) -> dict[str, Any] | None:
    """The rig prediction of every lab: each job's controller and reference run on the
    params file's own realism without noise (:func:`own_realism`), its rigs started as the
    job's are (:class:`~labcli.experiment.Job` ``request``). Each plan gets its run's
    signals (``/predicted_rig``: t and :data:`KEPT`); returns the metrics the lab's
    analysis gives them (a multi-run file: the lab's combination), or None when no job
    says how its rigs start.
    """
    from dataclasses import replace

    from labcli.analysis import AnalysisOptions
    from labcli.backends import model_backend
    from labcli.records import ScratchSink, is_long, loaded, thinned
    from labcli.runner import MemorySink, run_loop
    from labcli.storage import Run, json_roundtrip

    if any(job.request is None for job in jobs):
        return None
    own = own_realism(params)
    attrs = json_roundtrip({**meta, "params": own.to_dict()})
    subs: list[Run] = []
    per_run: list[dict[str, Any]] = []
    for job in jobs:
        request = replace(job.request, params=own, realtime=False, watchdog=False)
        # a long run's rig prediction is kept on disk, as its run is (labcli.records)
        long = is_long(job.spec.samples) and job.request.n == 1
        sink = ScratchSink() if long else MemorySink()
        try:
            run_loop(model_backend(request), job.controller, job.reference, job.spec, own.rig, sink)
            for i in range(job.request.n):
                plan = plans[job.offset + i]
                signals = sink.signals(i)
                plan.rig = {k: signals[k] for k in ("t", *KEPT) if k in signals}
                sub = {**attrs, **json_roundtrip({"label": plan.label, "settings": plan.settings})}
                run = Run(None, sub, signals, {}, {}, {})
                read = run if lab.reads_in_chunks else loaded(run)
                ran = len(signals.get("t", ())) > 1
                per_run.append(lab.analyse(read, AnalysisOptions()) if ran else {})
                if long:
                    plan.rig, run.signals = thinned(plan.rig), thinned(signals)
                subs.append(run)
        finally:
            if long:
                sink.close()
    if len(subs) == 1:
        return per_run[0]
    return lab.combine(per_run, Run(None, attrs, {}, {}, {}, {}, runs=subs))
