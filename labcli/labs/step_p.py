"""Lab 3 part B and Lab 4: proportional position control of the cart.

Design u = K (x_ref - x) on the cart-alone model, predict the step response, run it on
the backend (the cart alone, no pendulum), and compare the step metrics.
"""

from __future__ import annotations

from labcli.analysis import step_metrics
from labcli.backends.sim import Start
from labcli.controllers import ProportionalController
from labcli.design import design_proportional, predict_step
from labcli.errors import UsageError
from labcli.labs.common import (
    Execution,
    LabResult,
    MetricRow,
    RunOptions,
    check_track,
    execute,
    make_backend,
)
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Step
from labcli.storage import RunPlan

LAB = "step-p"

STEP_ROWS = [
    MetricRow("rise_time", "rise time (10-90 %)", "s"),
    MetricRow("settling_time", "settling time (2 %)", "s"),
    MetricRow("overshoot", "overshoot", "%"),
    MetricRow("peak", "peak", "m"),
    MetricRow("peak_time", "peak time", "s"),
    MetricRow("final_value", "final value", "m"),
    MetricRow("steady_state_error", "steady-state error", "m"),
]


def check_gain(K: float, option: str = "--k") -> None:
    """A proportional gain must be positive and plausible."""
    k_max = load_sheet(LAB)["limits"]["k_max"]
    if not K > 0:
        raise UsageError(f"{option}: the gain must be positive (V/m), got {K:g}")
    if K > k_max:
        raise UsageError(f"{option}: {K:g} V/m is beyond the lab's limit of {k_max:g} V/m")


def run_step_p(opts: RunOptions, K: float | None = None, step: float | None = None) -> LabResult:
    """Design, predict, run and compare the proportional step response.

    Parameters
    ----------
    opts
        Shared run options (backend, params, rate, duration, ...).
    K
        Proportional gain [V/m] (default from the lab sheet).
    step
        Step of the cart reference [m] (default from the lab sheet).
    """
    defaults = load_sheet(LAB)["defaults"]
    K = defaults["k"] if K is None else K
    step = defaults["step"] if step is None else step
    duration = opts.duration if opts.duration is not None else defaults["duration"]
    check_gain(K)
    if step == 0:
        raise UsageError("--step: the step must not be zero (e.g. 0.15m)")
    design = design_proportional(opts.params.plant, K)
    predicted, prediction = predict_step(design, step, opts.rate, duration)
    result = LabResult(LAB, design.to_dict(), predicted.to_dict(), rows=STEP_ROWS)
    result.design["step"] = step
    if opts.no_run:
        return result
    check_track(step, opts.params)
    backend = make_backend(opts, Start(pendulum="absent"))
    reference = Step(step)
    plan = RunPlan(
        predicted={"t": prediction.t, "x": prediction.x, "u": prediction.u, "ref": prediction.ref}
    )

    def analyse(ex: Execution) -> tuple[dict, list[dict]]:
        s = ex.signals[0]
        metrics = step_metrics(s["t"], s["x"], reference=step).to_dict()
        return metrics, [metrics]

    spec = RunSpec(rate=opts.rate, duration=duration)
    meta = {
        "design": result.design,
        "reference": reference.to_dict(),
        "predicted_metrics": result.predicted,
    }
    ex, metrics = execute(
        opts, LAB, backend, ProportionalController(K), reference.values, spec, meta, [plan], analyse
    )
    result.measured = metrics
    result.run = str(ex.path) if ex.path else None
    result.status, result.reason = ex.outcome.status, ex.outcome.reason
    return result
