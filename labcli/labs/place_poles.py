"""Lab 6a: full-state feedback on the balancing pendulum, by pole placement.

Design: the open-loop eigenvalues, controllability, K by Ackermann so that A - B K has the
requested poles, and the closed-loop eigenvalues as a check. Runs: balance from upright
(with taps on the pendulum if asked), or track a sine reference of the cart at several
frequencies and compare the measured gain and phase of x with the model's frequency
response from r1 to x.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from labcli.analysis import frequency_response
from labcli.design import complex_pairs
from labcli.errors import UsageError
from labcli.labs import balance
from labcli.labs.common import Execution, LabResult, MetricRow, RunOptions, check_track, execute
from labcli.model import linearise
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Sine, Step
from labcli.state_feedback import ackermann, closed_loop_frequency_response, ctrb, obsv
from labcli.storage import RunPlan

LAB = "place-poles"

BALANCE_ROWS = [
    MetricRow("x_max", "largest |x|", "m"),
    MetricRow("theta_max", "largest |theta|", "rad"),
    MetricRow("u_max", "largest |u|", "V"),
    MetricRow("rms_x", "RMS x, last 5 s", "m"),
    MetricRow("rms_theta", "RMS theta, last 5 s", "rad"),
]


def design_place(plant: Any, poles: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """K by Ackermann and the design report (JSON-ready)."""
    from labcli.model import output_matrix

    A, B = linearise(plant)
    K = ackermann(A, B, poles)
    return K, {
        "law": "u = K (r - x)",
        "method": "Ackermann",
        "K": K[0].tolist(),
        "requested_poles": complex_pairs(poles),
        "open_loop_poles": complex_pairs(np.linalg.eigvals(A)),
        "closed_loop_poles": complex_pairs(np.linalg.eigvals(A - B @ K)),
        "ctrb_rank": int(np.linalg.matrix_rank(ctrb(A, B))),
        "obsv_rank": int(np.linalg.matrix_rank(obsv(A, output_matrix()))),
        "A": A.tolist(),
        "B": B[:, 0].tolist(),
    }


def run_place_poles(
    opts: RunOptions,
    poles: str | None = None,
    allow_unstable: bool = False,
    theta0: float | None = None,
    push: Sequence[float] | None = None,
    push_size: float | None = None,
    ref: str = "none",
    amp: float | None = None,
    omegas: Sequence[float] | None = None,
    velocity: str | None = None,
    prompt: Callable[[int, str], None] | None = None,
) -> LabResult:
    """Design K by pole placement, then balance or track sines on the backend.

    Parameters
    ----------
    poles
        Four closed-loop poles as text (``"-1.9+10j,-1.9-10j,..."``).
    theta0
        Release angle [rad]. ``push`` times [s] and ``push_size`` [rad/s] tap the
        pendulum (simulator).
    ref
        ``none`` (balance at r = 0) or ``sine`` with ``amp`` [m] at each of ``omegas``
        [rad/s], one run per frequency in one file.
    velocity
        ``derivative`` or ``observer``.
    """
    sheet = load_sheet(LAB)
    d, sine = sheet["defaults"], sheet["sine"]
    p = balance.poles_from(poles, d["poles"], "--poles", allow_unstable)
    plant = opts.params.plant
    K, design = design_place(plant, p)
    velocity = velocity or d["velocity"]
    design["velocity"] = velocity
    A, B = linearise(plant)
    if ref not in ("none", "sine"):
        raise UsageError(f"--ref: use none or sine, got {ref!r}")
    if ref == "sine":
        amp = sine["amp"] if amp is None else amp
        omegas = list(sine["omegas"] if omegas is None else omegas)
        for w in omegas:
            if not w > 0:
                raise UsageError(f"--omega: a frequency must be positive, got {w:g} rad/s")
        if amp == 0:
            raise UsageError("--amp: the amplitude must not be zero")
        predicted: dict[str, Any] = {
            "frequency_response": [closed_loop_frequency_response(A, B, K, w) for w in omegas]
        }
        rows: list[MetricRow] = []
    else:
        predicted = {}
        rows = BALANCE_ROWS
    result = LabResult(LAB, design, predicted, rows=rows)
    if opts.no_run:
        return result
    theta0 = d["theta0"] if theta0 is None else theta0
    observer_poles = balance.poles_from(
        None, load_sheet("observer")["defaults"]["poles"], "--observer-poles"
    )
    if ref == "sine":
        check_track(
            amp * max(g["gain"] for g in predicted["frequency_response"]) * 1.2,
            opts.params,
            "--amp",
        )
        refs = [Sine(amp, w) for w in omegas]
        longest = 2 * np.pi / min(omegas)
        duration = opts.duration or (sine["transient"] + sine["periods"] * longest + 0.2)
        plans = [
            RunPlan(label=f"omega={w:g} rad/s", settings={"omega": w, "amp": amp}) for w in omegas
        ]
    else:
        refs = [Step(0.0)]
        duration = opts.duration or d["duration"]
        plans = [RunPlan(label="balance")]
    spec = RunSpec(rate=opts.rate, duration=duration, balancing=True)
    size = d["push_size"] if push_size is None else push_size
    jobs = balance.fan_out(
        opts,
        lambda: balance.controller(plant, K, velocity, observer_poles),
        refs,
        spec,
        balance.start(theta0),
        balance.pushes(push, size, duration),
        before=(lambda i: prompt(i, "hold the pendulum upright")) if prompt else None,
    )

    def analyse(ex: Execution) -> tuple[dict, list[dict]]:
        per = [balance.balance_metrics(s, opts.params.rig.vmax) for s in ex.signals]
        if ref != "sine":
            return per[0], per
        fr = []
        for s, w, m in zip(ex.signals, omegas, per, strict=True):
            fit = (
                frequency_response(s["t"], s["ref"], s["x"], w, sine["transient"])
                if len(s["t"])
                else None
            )
            m["frequency_response"] = fit
            fr.append(fit or {"omega": w, "gain": None, "phase_deg": None, "residual": None})
        return {"frequency_response": fr}, per

    meta = {
        "design": design,
        "predicted_metrics": predicted,
        "reference": [r.to_dict() for r in refs],
    }
    ex, metrics = execute(
        opts, LAB, jobs, meta, plans, analyse, keep=("t", "x", "theta", "u", "u_cmd", "ref")
    )
    result.record(ex, metrics)
    return result
