"""Lab 6b: a Luenberger observer on the balancing pendulum.

Design: the ranks of the controllability and observability matrices, L (4 x 2) placing
eig(A - L C), the method (with two outputs L is not unique) and the achieved observer
eigenvalues. Prediction: from x(0) = (0.1 m, 0, 5 deg, 0) with x_hat(0) = 0, the
estimation error of each state and the time after which every error stays within 2 % of
its largest value. Run: observer-based state feedback; the run file holds the observer's
estimates beside the numerical-derivative velocities and the report compares their noise.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from labcli.design import complex_pairs
from labcli.experiment import LabResult, RunOptions, execute, fan_out, preview, rig_request
from labcli.formatting import pairs, vector
from labcli.labs.kit import pendulum
from labcli.labs.kit.runs import references, vmax_of
from labcli.labs.registry import MetricRow
from labcli.model import linearise, output_matrix
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Step
from labcli.state_feedback import (
    convergence_time,
    ctrb,
    design_place,
    initial_response,
    observer_gain,
    obsv,
)
from labcli.storage import RunPlan

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.storage import Run

LAB = "observer"
SIGNALS = ("t", "x", "theta", "u", "u_cmd", "ref", "xdot_est", "thetadot_est", "x_hat")
OPTIONAL_SIGNALS = ("u_cmd", "ref", "xdot_est", "thetadot_est", "x_hat")
HEADLINES = ("thetadot_noise_observer",)
READS_IN_CHUNKS = True

ROWS = [
    MetricRow("convergence_time", "estimation errors within 2 %", "s"),
    MetricRow("x_max", "largest |x|", "m"),
    MetricRow("theta_max", "largest |theta|", "rad"),
    MetricRow("u_max", "largest |u|", "V"),
    MetricRow("xdot_noise_derivative", "xdot noise, derivative", "m/s"),
    MetricRow("xdot_noise_observer", "xdot noise, observer", "m/s"),
    MetricRow("thetadot_noise_derivative", "thetadot noise, derivative", "rad/s"),
    MetricRow("thetadot_noise_observer", "thetadot noise, observer", "rad/s"),
]
#: every row its tables list (the labels of its stored metrics)
METRIC_ROWS = (*ROWS,)


def design_observer(plant: Any, poles: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """L and the design report."""
    A, B = linearise(plant)
    C = output_matrix()
    L, method = observer_gain(A, C, poles)
    return L, {
        "L": L.tolist(),
        "method": method,
        "requested_poles": complex_pairs(poles),
        "observer_poles": complex_pairs(np.linalg.eigvals(A - L @ C)),
        "ctrb_rank": int(np.linalg.matrix_rank(ctrb(A, B))),
        "obsv_rank": int(np.linalg.matrix_rank(obsv(A, C))),
    }


def run_observer(
    opts: RunOptions,
    poles: str | None = None,
    k_poles: str | None = None,
    allow_unstable: bool = False,
    theta0: float | None = None,
) -> LabResult:
    """Design L (and K by pole placement), predict the estimation error, run."""
    d = load_sheet(LAB)["defaults"]
    plant = opts.params.plant
    p_obs = pendulum.poles_from(poles, d["poles"], "--poles", allow_unstable)
    p_k = pendulum.poles_from(k_poles, d["k_poles"], "--k-poles", allow_unstable)
    L, design = design_observer(plant, p_obs)
    K, k_design = design_place(plant, p_k)
    design.update(
        K=k_design["K"],
        k_poles=k_design["requested_poles"],
        closed_loop_poles=k_design["closed_loop_poles"],
    )
    A, _ = linearise(plant)
    C = output_matrix()
    t, err, _ = initial_response(A - L @ C, np.zeros((1, 4)), d["x0"], d["horizon"])
    conv = convergence_time(t, err)
    predicted = {
        "convergence_time": conv,
        "x0": d["x0"],
        "error_max": np.abs(err).max(axis=0).tolist(),
    }
    result = LabResult(LAB, design, predicted, rows=ROWS)
    if opts.no_run:
        meta = {"design": design, "predicted_metrics": predicted}
        result.preview = preview(LAB, opts, meta, {"t": t, "estimation_error": err})
        return result
    duration = opts.duration or d["duration"]
    theta0 = d["theta0"] if theta0 is None else theta0
    design["smoothing"] = d["smoothing"]
    jobs = fan_out(
        opts,
        1,
        rig_request(opts, LAB, theta=pendulum.release(theta0)),
        lambda idx: pendulum.controller(plant, K, "observer", p_obs),
        references([Step(0.0)]),
        RunSpec(rate=opts.rate, duration=duration, balancing=True),
        instruction=pendulum.INSTRUCTION,
    )
    plan = RunPlan(label="observer-based balance", predicted={"t": t, "estimation_error": err})
    meta = {"design": design, "predicted_metrics": predicted}
    result.record(execute(opts, LAB, jobs, meta, [plan]))
    return result


def analyse(run: Run, options: AnalysisOptions) -> dict[str, Any]:
    """Balance metrics and the noise of each velocity estimate: the numerical derivative
    against the observer, each around its own moving average."""
    s = run.signals
    if len(s.get("t", ())) == 0:
        return {}
    m = pendulum.balance_metrics(s, vmax_of(run))
    if len(s["t"]) > 10 and "xdot_est" in s:
        window = (run.attrs.get("design") or {}).get("smoothing")
        noise = pendulum.velocity_noise(s, window or load_sheet(LAB)["defaults"]["smoothing"])
        m["velocity_noise"] = noise
        for v in ("xdot", "thetadot"):
            for src, value in noise[v].items():
                m[f"{v}_noise_{src}"] = value
    return m


def rows(design: dict[str, Any]) -> list[MetricRow]:
    """Convergence, balance and velocity noise."""
    return ROWS


def figure(runs: list[Run]) -> Any:
    """Measured states against the estimates, and the two velocity estimates."""
    from labcli.plotting import balance_figure

    return balance_figure(runs, observer=True)


def describe(design: dict[str, Any]) -> str:
    """The observer poles."""
    poles = design.get("requested_poles") or []
    return "poles " + ", ".join(f"{re:g}{im:+g}j" for re, im in poles)


def design_items(design: dict[str, Any]) -> list[tuple[str, str]]:
    """The design block: (name, value) lines, as the terminal and the report show them."""
    d = design
    rows = [
        ("ranks", f"controllability {d['ctrb_rank']}, observability {d['obsv_rank']}"),
        ("method", d["method"]),
    ]
    rows += [("L" if i == 0 else "", vector(r)) for i, r in enumerate(d["L"])]
    rows += [
        ("observer poles", pairs(d["observer_poles"])),
        ("K (Ackermann)", vector(d["K"])),
    ]
    return rows


procedure = run_observer
