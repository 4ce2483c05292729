"""What the labs with a step of the cart reference share (step-p, tune-pd, lqr): the
metric table, the limits' checks, and the step analysis of a stored run."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from labcli.errors import UsageError
from labcli.labs.registry import MetricRow

if TYPE_CHECKING:
    from collections.abc import Callable

    from labcli.analysis import AnalysisOptions
    from labcli.experiment import LabResult, RunOptions
    from labcli.limited import LimitedRuns
    from labcli.signals import Reference
    from labcli.storage import Run

STEP_ROWS = [
    MetricRow("rise_time", "rise time (10-90 %)", "s"),
    MetricRow("settling_time", "settling time (2 %)", "s"),
    MetricRow("overshoot", "overshoot", "%"),
    MetricRow("peak", "peak", "m"),
    MetricRow("peak_time", "peak time", "s"),
    MetricRow("final_value", "final value", "m"),
    MetricRow("steady_state_error", "steady-state error", "m"),
    MetricRow("undershoot", "undershoot", "%"),
    MetricRow("settling_min", "settling min", "m"),
    MetricRow("settling_max", "settling max", "m"),
]


#: what the person at a real rig is asked before a run of a cart lab
CART_INSTRUCTION = (
    "centre the cart on the track, with the amplifier on and the emergency stop at hand"
)


def check_limits(os_max: float | None, tr_max: float | None) -> None:
    """Overshoot limits are percentages in [0, 100); rise-time limits are positive."""
    if os_max is not None and not 0 <= os_max < 100:
        raise UsageError(f"--os-max: an overshoot limit lies in [0, 100) %, got {os_max:g} %")
    if tr_max is not None and not tr_max > 0:
        raise UsageError(f"--tr-max: a rise-time limit must be positive, got {tr_max:g} s")


def step_of(run: Run) -> float | None:
    """The size of the run's reference step [m]: the design's, else the last reference
    sample (an imported recording), else None."""
    step = (run.attrs.get("design") or {}).get("step")
    if isinstance(step, int | float):
        return float(step)
    ref = run.signals.get("ref")
    return float(ref[-1]) if ref is not None and len(ref) else None


def step_analysis(run: Run, options: AnalysisOptions, since: float = 0.0) -> dict[str, Any]:
    """Step metrics of the cart position from ``since`` [s] on (empty for a run too short
    to have any)."""
    from labcli.analysis import step_metrics
    from labcli.records import Window, first_at_or_after, on_disk

    s = run.signals
    if len(s.get("t", ())) < 2:
        return {}
    t, x = s["t"], s["x"]
    long = on_disk(t)  # a long run, read from its file a chunk at a time
    if since > 0:
        if long:
            first = first_at_or_after(t, since)
            if len(t) - first <= 10:
                return {}
            t, x = Window(t, first), Window(x, first)
        else:
            after = t >= since
            if after.sum() <= 10:
                return {}
            t, x = t[after], x[after]
    reference = step_of(run)
    final = options.yfinal
    if final == "reference":
        final = reference
    elif final == "last":  # MATLAB's stepinfo(y, t): the last sample (a long run's too)
        final = float(x[len(x) - 1])
    if long:
        from labcli.step_long import step_metrics_long as measure
    else:
        measure = step_metrics
    return measure(
        t,
        x,
        reference=reference,
        settling_band=options.settling_band,
        final=final,
        initial=options.yinit,
    ).to_dict()


def limited_prediction(
    result: LabResult,
    opts: RunOptions,
    analyse: Callable[[Run, AnalysisOptions], dict[str, Any]],
    controller: Any,
    reference: Reference,
    duration: float,
) -> LimitedRuns:
    """Add the limited prediction of a cart lab's design to ``result`` (analysed by the
    lab's ``analyse``, as its run will be), and a note when the design saturates."""
    from labcli.limited import predict_limited, saturation_note

    attrs = {"design": result.design, "reference": reference.to_dict()}
    metrics, runs = predict_limited(
        analyse, attrs, opts.params, controller, reference.values, opts.rate, duration
    )
    result.predicted_limited = metrics
    note = saturation_note(runs)
    if note:
        result.notes.append(note)
    return runs


def run_meta(result: LabResult, reference: Reference) -> dict[str, Any]:
    """The run file's attributes of a cart lab's run: its design, reference and both
    predictions' metrics."""
    return {
        "design": result.design,
        "reference": reference.to_dict(),
        "predicted_metrics": result.predicted,
        "predicted_limited_metrics": result.predicted_limited,
    }


#: the longest record a limited search simulates to see a design's first peak [s]
PEAK_HORIZON_MAX = 64.0


def limited_step_sweep(
    opts: RunOptions, controller_of: Callable[[Any], Any], step: float, duration: float, n: int
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Step metrics ``(n,)`` of ``n`` designs on the ideal rig: the limited model's sweep,
    twice: as each design's run of ``duration`` [s] will be analysed (its tail mean the
    final value), and as a search judges it.

    ``controller_of(indices)`` is the runtime controller of those designs, one per rig.
    On the ideal rig (no friction) the cart comes to rest at the reference, so a search
    measures every metric against that known final value, on a record long enough to
    show each design's first peak: a design still on its way at the end of the run is
    simulated on, for twice as long each time, up to :data:`PEAK_HORIZON_MAX`. Its
    overshoot is the one its run would show if it ran until it settled; its ``settled``
    says whether it settles within its run, as the run's analysis will judge it.

    Returns
    -------
    tuple
        ``(as_run, judged)``: the metrics the runs will measure, and the search's.
    """
    import numpy as np

    from labcli.limited import simulate_ideal
    from labcli.signals import Step

    def simulate(idx: Any, horizon: float) -> Any:
        return simulate_ideal(
            opts.params, controller_of(idx), Step(step).values, opts.rate, horizon, n=len(idx)
        )

    everyone = np.arange(n)
    runs = simulate(everyone, duration)
    as_run = runs.step_metrics(step)
    judged = runs.step_metrics(step, final=step)
    judged["settled"] = as_run["settled"].copy()
    on_way, horizon = everyone[runs.approaching(step)], duration
    while len(on_way) and horizon < PEAK_HORIZON_MAX:
        horizon = min(2.0 * horizon, PEAK_HORIZON_MAX)
        longer = simulate(on_way, horizon)
        for name, values in longer.step_metrics(step, final=step).items():
            if name != "settled":
                judged[name][on_way] = values
        on_way = on_way[longer.approaching(step)]
    return as_run, judged
