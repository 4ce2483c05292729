"""Lab 3 part B and Lab 4: proportional position control of the cart.

Design u = K (x_ref - x) on the cart-alone model, predict the step response, run it on
the backend (the cart alone, no pendulum), and compare the step metrics. The design work
of the labs: a gain search on a grid against rise-time and overshoot limits (with the
interval of gains meeting each limit alone and the second-order bounds zeta_min and
omega_n_min), and sweeps over gains, predicted and optionally run.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from labcli.analysis import step_metrics
from labcli.backends.sim import Start
from labcli.controllers import ProportionalController
from labcli.design import (
    metrics_row,
    predict,
    proportional_design,
    proportional_loop,
    search_grid,
    second_order_bounds,
    step_sweep,
)
from labcli.errors import UsageError
from labcli.labs.common import (
    Execution,
    Job,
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


def check_limits(os_max: float | None, tr_max: float | None) -> None:
    """Overshoot limits are percentages in [0, 100); rise-time limits are positive."""
    if os_max is not None and not 0 <= os_max < 100:
        raise UsageError(f"--os-max: an overshoot limit lies in [0, 100) %, got {os_max:g} %")
    if tr_max is not None and not tr_max > 0:
        raise UsageError(f"--tr-max: a rise-time limit must be positive, got {tr_max:g} s")


def run_step_p(
    opts: RunOptions,
    K: float | None = None,
    step: float | None = None,
    search: bool = False,
    os_max: float | None = None,
    tr_max: float | None = None,
    k_range: list[float] | None = None,
    sweep: list[float] | None = None,
    run_sweep: bool = False,
) -> LabResult:
    """Design, predict, run and compare the proportional step response.

    Parameters
    ----------
    opts
        Shared run options (backend, params, rate, duration, ...).
    K
        Proportional gain [V/m] (default from the lab sheet; the search's result with
        ``search``).
    step
        Step of the cart reference [m] (default from the lab sheet).
    search
        Find the largest gain of ``k_range`` meeting ``os_max`` [%] and ``tr_max`` [s] on
        the model (defaults: the Lab 3 specification of the sheet).
    k_range
        Grid of gains for the search [V/m].
    sweep
        Gains to predict (and with ``run_sweep`` to run, all in one file) [V/m].
    """
    sheet = load_sheet(LAB)
    defaults = sheet["defaults"]
    step = defaults["step"] if step is None else step
    duration = opts.duration if opts.duration is not None else defaults["duration"]
    if step == 0:
        raise UsageError("--step: the step must not be zero (e.g. 0.15m)")
    plant = opts.params.plant
    if search and os_max is None and tr_max is None:
        spec = sheet["specifications"]["lab3"]
        os_max, tr_max = spec["os_max"], spec["tr_max"]
    check_limits(os_max, tr_max)
    if sweep is not None:
        return _sweep(opts, sweep, step, duration, run_sweep, os_max, tr_max)
    design: dict[str, Any] = {}
    notes = []
    if search:
        grid = np.asarray(
            k_range if k_range is not None else np.round(np.arange(1.0, 20.0 + 1e-9, 0.1), 6)
        )
        for k in (grid.min(), grid.max()):
            check_gain(float(k), "--k-range")
        found = search_grid(grid, step_sweep(proportional_loop(plant, grid), step), tr_max, os_max)
        design.update(
            search={
                "k_range": [float(grid[0]), float(grid[-1]), len(grid)],
                "os_max": os_max,
                "tr_max": tr_max,
            },
            feasible=found.feasible,
            bounds=found.bounds,
        )
        if not found.feasible:
            design.update(K=None, **second_order_bounds(os_max, tr_max))
            result = LabResult(LAB, design, None, rows=[])
            result.notes.append(_no_gain_note(found.bounds, os_max, tr_max))
            return result
        K = found.best
        notes.append(f"largest gain on the grid meeting both limits: K = {K:g} V/m")
    K = defaults["k"] if K is None else K
    check_gain(K)
    design.update(proportional_design(plant, K))
    design["step"] = step
    if os_max is not None or tr_max is not None:
        design.update(second_order_bounds(os_max, tr_max))
    loop = proportional_loop(plant, K)
    predicted = metrics_row(step_sweep(loop, step), 0)
    result = LabResult(LAB, design, predicted.to_dict(), rows=STEP_ROWS, notes=notes)
    if opts.no_run:
        return result
    check_track(step, opts.params)
    prediction = predict(loop, Step(step), opts.rate, duration)
    reference = Step(step)

    def analyse(ex: Execution) -> tuple[dict, list[dict]]:
        s = ex.signals[0]
        metrics = step_metrics(s["t"], s["x"], reference=step).to_dict()
        return metrics, [metrics]

    job = Job(
        make_backend(opts, Start(pendulum="absent")),
        ProportionalController(K),
        reference.values,
        RunSpec(rate=opts.rate, duration=duration),
    )
    meta = {
        "design": design,
        "reference": reference.to_dict(),
        "predicted_metrics": result.predicted,
    }
    plan = RunPlan(predicted=prediction.signals())
    del prediction  # the plan holds it until it is written
    ex, metrics = execute(opts, LAB, [job], meta, [plan], analyse, keep=("t", "x"))
    result.record(ex, metrics)
    return result


def _no_gain_note(bounds: dict, os_max: float | None, tr_max: float | None) -> str:
    tr, os_ = bounds["rise_time"], bounds["overshoot"]
    parts = [
        f"no proportional gain on the grid meets both tr <= {tr_max:g} s and Mp <= {os_max:g} %"
    ]
    if tr is not None:
        parts.append(f"rise time met for K in [{tr[0]:g}, {tr[1]:g}]")
    if os_ is not None:
        parts.append(f"overshoot met for K in [{os_[0]:g}, {os_[1]:g}]")
    return "; ".join(parts) + ": nothing was run."


def _sweep(
    opts: RunOptions,
    gains: list[float],
    step: float,
    duration: float,
    run_sweep: bool,
    os_max: float | None,
    tr_max: float | None,
) -> LabResult:
    """Predict (and optionally run) a list of gains."""
    for k in gains:
        check_gain(k, "--sweep")
    plant = opts.params.plant
    K = np.asarray(gains, dtype=float)
    loop = proportional_loop(plant, K)
    sweep = step_sweep(loop, step)
    entries = [
        {"K": float(k), "predicted": metrics_row(sweep, i).to_dict(), "measured": None}
        for i, k in enumerate(K)
    ]
    design = {"law": "u = K (x_ref - x)", "sweep": K.tolist(), "step": step}
    if os_max is not None or tr_max is not None:
        design.update(second_order_bounds(os_max, tr_max))
        design["bounds"] = search_grid(K, sweep, tr_max, os_max).bounds
    result = LabResult(LAB, design, None, rows=[], extra={"sweep": entries})
    if not (run_sweep and not opts.no_run):
        return result
    check_track(step, opts.params)
    reference = Step(step)
    spec = RunSpec(rate=opts.rate, duration=duration)
    plans = []
    for k in K:
        pred = predict(proportional_loop(plant, k), reference, opts.rate, duration)
        plans.append(RunPlan(label=f"K={k:g}", settings={"K": float(k)}, predicted=pred.signals()))
    if opts.backend == "sim":  # one batch of rigs: every gain at once
        jobs = [
            Job(
                make_backend(opts, Start(pendulum="absent"), n=len(K), seeds=[opts.seed] * len(K)),
                ProportionalController(K),
                reference.values,
                spec,
            )
        ]
    else:
        jobs = [
            Job(
                make_backend(opts, Start(pendulum="absent")),
                ProportionalController(k),
                reference.values,
                spec,
                offset=i,
            )
            for i, k in enumerate(K)
        ]

    per: list[dict[str, Any]] = []

    def analyse(ex: Execution) -> tuple[dict, list[dict]]:
        per.extend(
            step_metrics(s["t"], s["x"], reference=step).to_dict() if len(s.get("t", [])) else {}
            for s in ex.signals
        )
        combined: dict[str, Any] = {"K": K.tolist()}
        if tr_max is not None or os_max is not None:
            measured = {
                name: np.array(
                    [m.get(name) if m.get(name) is not None else np.nan for m in per], dtype=float
                )
                for name in ("rise_time", "overshoot")
            }
            combined["bounds"] = search_grid(K, measured, tr_max, os_max).bounds
        return combined, per

    ex, metrics = execute(
        opts, LAB, jobs, {"design": design, "reference": reference.to_dict()}, plans, analyse
    )
    for entry, run, outcome in zip(entries, per, ex.outcome.rigs, strict=False):
        entry["measured"] = run or None
        entry["status"] = outcome.status
    result.record(ex, metrics)
    return result
