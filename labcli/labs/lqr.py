"""Lab 6c: the linear-quadratic regulator on the balancing pendulum.

Design: Q = diag(q1/xs^2, q2/vs^2, q3/ts^2, q4/ws^2), R = r/us^2, K from the Riccati
equation, and the closed-loop poles. Prediction on the linear model from x(0) = (0.3 m, 0,
0.05 rad, 0) with the state known and no saturation: the largest |x|, |theta| and |u|.
Run: observer-based LQR balancing, then a step of the cart reference with the 6 V limit:
cart step metrics, the largest |theta| and |u| and the time spent saturated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np

from labcli.analysis import step_metrics
from labcli.design import complex_pairs
from labcli.labs import balance
from labcli.labs.common import Execution, LabResult, MetricRow, RunOptions, check_track, execute
from labcli.model import linearise
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Step
from labcli.state_feedback import LqrWeights, initial_response, lqr
from labcli.storage import RunPlan

LAB = "lqr"

ROWS = [
    MetricRow("x_max", "largest |x|", "m"),
    MetricRow("theta_max", "largest |theta|", "rad"),
    MetricRow("u_max", "largest |u|", "V"),
    MetricRow("rise_time", "cart step rise time", "s"),
    MetricRow("overshoot", "cart step overshoot", "%"),
    MetricRow("steady_state_error", "cart step error", "m"),
    MetricRow("saturated_time", "time at the 6 V limit", "s"),
]


def weights_from(values: dict[str, float | None]) -> LqrWeights:
    """The sheet's weights with the options given replaced."""
    d = load_sheet(LAB)["defaults"]
    fields = {k: (d[k] if values.get(k) is None else values[k]) for k in asdict(LqrWeights())}
    w = LqrWeights(**fields)
    w.check()
    return w


def design_lqr(plant: Any, w: LqrWeights) -> tuple[np.ndarray, dict[str, Any]]:
    """K and the design report."""
    A, B = linearise(plant)
    K = lqr(A, B, w.Q, w.R)
    return K, {
        "law": "u = K (r - x), K = R^-1 B' P",
        "weights": asdict(w),
        "Q": w.Q.tolist(),
        "R": w.R.tolist(),
        "K": K[0].tolist(),
        "closed_loop_poles": complex_pairs(np.linalg.eigvals(A - B @ K)),
    }


def predict_lqr(plant: Any, K: np.ndarray, x0: list[float], horizon: float) -> dict[str, Any]:
    """Largest |x|, |theta|, |u| of the linear loop from ``x0``, state known, no limit."""
    A, B = linearise(plant)
    _, x, u = initial_response(A - B @ K, K, x0, horizon)
    return {
        "x0": x0,
        "x_max": float(np.abs(x[:, 0]).max()),
        "theta_max": float(np.abs(x[:, 2]).max()),
        "u_max": float(np.abs(u).max()),
    }


def run_lqr(
    opts: RunOptions,
    weights: dict[str, float | None] | None = None,
    step: float | None = None,
    theta0: float | None = None,
    prompt: Callable[[int, str], None] | None = None,
) -> LabResult:
    """Design the LQR, predict the initial-offset response, run balance and a step."""
    d = load_sheet(LAB)["defaults"]
    w = weights_from(weights or {})
    plant = opts.params.plant
    K, design = design_lqr(plant, w)
    predicted = predict_lqr(plant, K, d["x0"], d["horizon"])
    result = LabResult(LAB, design, predicted, rows=ROWS)
    result.notes.append(
        "predicted: the linear model from x(0) = (0.3 m, 0, 0.05 rad, 0), "
        "state known, no voltage limit; measured: the run (balance, then the "
        "cart step) with the observer and the 6 V limit"
    )
    if opts.no_run:
        return result
    step = d["step"] if step is None else step
    check_track(step, opts.params)
    duration = opts.duration or d["duration"]
    t_step = min(d["step_time"], duration / 3)
    design.update(step=step, step_time=t_step)
    p_obs = balance.poles_from(None, d["observer_poles"], "--observer-poles")
    spec = RunSpec(rate=opts.rate, duration=duration, balancing=True)
    theta0 = d["theta0"] if theta0 is None else theta0
    jobs = balance.fan_out(
        opts,
        lambda: balance.controller(plant, K, "observer", p_obs),
        [Step(step, start=t_step)],
        spec,
        balance.start(theta0),
        before=(lambda i: prompt(i, "hold the pendulum upright")) if prompt else None,
    )

    def analyse(ex: Execution) -> tuple[dict, list[dict]]:
        s = ex.signals[0]
        m = balance.balance_metrics(s, opts.params.rig.vmax)
        after = s["t"] >= t_step
        if after.sum() > 10:
            m.update(step_metrics(s["t"][after], s["x"][after], reference=step).to_dict())
        return m, [m]

    ex, metrics = execute(
        opts,
        LAB,
        jobs,
        {"design": design, "predicted_metrics": predicted},
        [RunPlan(label=f"balance, then a {step:g} m step at {t_step:g} s")],
        analyse,
        keep=("t", "x", "theta", "u", "u_cmd", "ref", "x_hat"),
    )
    result.record(ex, metrics)
    return result
