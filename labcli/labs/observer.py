"""Lab 6b: a Luenberger observer on the balancing pendulum.

Design: the ranks of the controllability and observability matrices, L (4 x 2) placing
eig(A - L C), the method (with two outputs L is not unique) and the achieved observer
eigenvalues. Prediction: from x(0) = (0.1 m, 0, 5 deg, 0) with x_hat(0) = 0, the
estimation error of each state and the time after which every error stays within 2 % of
its largest value. Run: observer-based state feedback; the run file holds the observer's
estimates beside the numerical-derivative velocities and the report compares their noise.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from labcli.design import complex_pairs
from labcli.labs import balance
from labcli.labs.common import Execution, LabResult, MetricRow, RunOptions, execute
from labcli.labs.place_poles import design_place
from labcli.model import linearise, output_matrix
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Step
from labcli.state_feedback import convergence_time, ctrb, initial_response, observer_gain, obsv
from labcli.storage import RunPlan

LAB = "observer"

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
    prompt: Callable[[int, str], None] | None = None,
) -> LabResult:
    """Design L (and K by pole placement), predict the estimation error, run."""
    d = load_sheet(LAB)["defaults"]
    plant = opts.params.plant
    p_obs = balance.poles_from(poles, d["poles"], "--poles", allow_unstable)
    p_k = balance.poles_from(k_poles, d["k_poles"], "--k-poles", allow_unstable)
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
        return result
    duration = opts.duration or d["duration"]
    spec = RunSpec(rate=opts.rate, duration=duration, balancing=True)
    theta0 = d["theta0"] if theta0 is None else theta0
    jobs = balance.fan_out(
        opts,
        lambda: balance.controller(plant, K, "observer", p_obs),
        [Step(0.0)],
        spec,
        balance.start(theta0),
        before=(lambda i: prompt(i, "hold the pendulum upright")) if prompt else None,
    )

    def analyse(ex: Execution) -> tuple[dict, list[dict]]:
        s = ex.signals[0]
        m = balance.balance_metrics(s, opts.params.rig.vmax)
        if len(s["t"]) > 10:
            noise = balance.velocity_noise(s, d["smoothing"])
            m["velocity_noise"] = noise
            for v in ("xdot", "thetadot"):
                for src, value in noise[v].items():
                    m[f"{v}_noise_{src}"] = value
        return m, [m]

    plan = RunPlan(label="observer-based balance", predicted={"t": t, "estimation_error": err})
    ex, metrics = execute(
        opts,
        LAB,
        jobs,
        {"design": design, "predicted_metrics": predicted},
        [plan],
        analyse,
        keep=("t", "x", "theta", "u", "u_cmd", "ref", "xdot_est", "thetadot_est", "x_hat"),
    )
    result.record(ex, metrics)
    return result
