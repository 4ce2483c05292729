"""Lab 6c: the linear-quadratic regulator on the balancing pendulum.

Design: Q = diag(q1/xs^2, q2/vs^2, q3/ts^2, q4/ws^2), R = r/us^2, K from the Riccati
equation, and the closed-loop poles. Prediction on the linear model from x(0) = (0.3 m, 0,
0.05 rad, 0) with the state known and no saturation: the largest |x|, |theta| and |u|.
Run: observer-based LQR balancing, then a step of the cart reference with the 6 V limit:
cart step metrics, the largest |theta| and |u| and the time spent saturated.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from labcli.experiment import (
    LabResult,
    RunOptions,
    check_track,
    execute,
    fan_out,
    preview,
    rig_request,
)
from labcli.formatting import pairs, vector
from labcli.labs.kit import pendulum
from labcli.labs.kit.runs import references, vmax_of
from labcli.labs.kit.step import step_analysis
from labcli.labs.registry import MetricRow, describe_scalars
from labcli.model import linearise
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Step
from labcli.state_feedback import LqrWeights, design_lqr, initial_response
from labcli.storage import RunPlan

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.storage import Run

LAB = "lqr"
SIGNALS = ("t", "x", "theta", "u", "u_cmd", "ref")
OPTIONAL_SIGNALS = ("u_cmd", "ref")
HEADLINES = ("x_max",)
JUDGED_BY_STEP = True
READS_IN_CHUNKS = True

ROWS = [
    MetricRow("x_max", "largest |x|", "m"),
    MetricRow("theta_max", "largest |theta|", "rad"),
    MetricRow("u_max", "largest |u|", "V"),
    MetricRow("rise_time", "cart step rise time", "s"),
    MetricRow("overshoot", "cart step overshoot", "%"),
    MetricRow("steady_state_error", "cart step error", "m"),
    MetricRow("saturated_time", "time at the voltage limit", "s"),
]
#: every row its tables list (the labels of its stored metrics)
METRIC_ROWS = (*ROWS,)


def weights_from(values: dict[str, float | None]) -> LqrWeights:
    """The sheet's weights with the options given replaced."""
    return LqrWeights.from_values(load_sheet(LAB)["defaults"], values)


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
) -> LabResult:
    """Design the LQR, predict the initial-offset response, run balance and a step."""
    d = load_sheet(LAB)["defaults"]
    w = weights_from(weights or {})
    plant = opts.params.plant
    K, design = design_lqr(plant, w)
    predicted = predict_lqr(plant, K, d["x0"], d["horizon"])
    result = LabResult(LAB, design, predicted, rows=ROWS)
    x0 = ", ".join(f"{v:g}" for v in d["x0"])
    result.notes.append(
        f"predicted: the linear model from x(0) = ({x0}), state known, no voltage limit; "
        "measured: the run (balance, then the cart step) with the observer and the "
        f"{opts.params.rig.vmax:g} V limit"
    )
    step = d["step"] if step is None else step
    duration = opts.duration or d["duration"]
    t_step = min(d["step_time"], duration / 3)
    design.update(step=step, step_time=t_step)
    theta0 = d["theta0"] if theta0 is None else theta0
    if opts.no_run:
        signals = pendulum.predict_run(plant, K, theta0, step, t_step, duration)
        meta = {"design": design, "predicted_metrics": predicted}
        result.preview = preview(LAB, opts, meta, signals)
        return result
    check_track(step, opts.params)
    p_obs = pendulum.poles_from(None, d["observer_poles"], "--observer-poles")
    jobs = fan_out(
        opts,
        1,
        rig_request(opts, LAB, theta=pendulum.release(theta0)),
        lambda idx: pendulum.controller(plant, K, "observer", p_obs),
        references([Step(step, start=t_step)]),
        RunSpec(rate=opts.rate, duration=duration, balancing=True),
        instruction=pendulum.INSTRUCTION,
    )
    plan = RunPlan(
        label=f"balance, then a {step:g} m step at {t_step:.3g} s",
        predicted=pendulum.predict_run(plant, K, theta0, step, t_step, duration),
    )
    result.record(
        execute(opts, LAB, jobs, {"design": design, "predicted_metrics": predicted}, [plan])
    )
    return result


def analyse(run: Run, options: AnalysisOptions) -> dict[str, Any]:
    """Balance metrics, and the step metrics of the cart after the reference step."""
    s = run.signals
    if len(s.get("t", ())) == 0:
        return {}
    m = pendulum.balance_metrics(s, vmax_of(run))
    t_step = float((run.attrs.get("design") or {}).get("step_time", 0.0))
    m.update(step_analysis(run, options, since=t_step))
    return m


def rows(design: dict[str, Any]) -> list[MetricRow]:
    """Balance and cart-step metrics."""
    return ROWS


def figure(runs: list[Run]) -> Any:
    """Cart (with the reference step), angle and voltage."""
    from labcli.plotting import balance_figure

    return balance_figure(runs)


def describe(design: dict[str, Any]) -> str:
    """The weights."""
    w = design.get("weights") or {}
    return describe_scalars(w, ("q1", "q3", "r"))


def design_items(design: dict[str, Any]) -> list[tuple[str, str]]:
    """The design block: (name, value) lines, as the terminal and the report show them."""
    d = design
    w = d["weights"]
    return [
        ("Q", vector([d["Q"][i][i] for i in range(4)]) + " (diagonal)"),
        ("R", f"{d['R'][0][0]:.6g}"),
        (
            "weights",
            f"q = {w['q1']:g}, {w['q2']:g}, {w['q3']:g}, {w['q4']:g}; r = {w['r']:g}",
        ),
        ("K", vector(d["K"])),
        ("closed-loop poles", pairs(d["closed_loop_poles"])),
    ]


procedure = run_lqr
