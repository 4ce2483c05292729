"""Lab 6a: full-state feedback on the balancing pendulum, by pole placement.

Design: the open-loop eigenvalues, controllability, K by Ackermann so that A - B K has the
requested poles, and the closed-loop eigenvalues as a check. Runs: balance from upright
(with taps on the pendulum if asked), or track a sine reference of the cart at several
frequencies and compare the measured gain and phase of x with the model's frequency
response from r1 to x.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from labcli.design import state_feedback_loop
from labcli.errors import UsageError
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
from labcli.labs.kit.pendulum import BALANCE_ROWS
from labcli.labs.kit.runs import references, vmax_of
from labcli.labs.kit.sweep import (
    excluded_notes,
    measured_response,
    plan_sweep,
    sine_point,
    sweep_points,
)
from labcli.labs.registry import MetricRow
from labcli.model import linearise
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Step, sine_omega
from labcli.state_feedback import design_place
from labcli.storage import RunPlan

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.responses import FrequencyResponse
    from labcli.storage import Run

LAB = "place-poles"
SIGNALS = ("t", "x", "theta", "u", "u_cmd", "ref")
OPTIONAL_SIGNALS = ("u_cmd", "ref")
HEADLINES = ("theta_max", "runs")
READS_IN_CHUNKS = True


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
    p = pendulum.poles_from(poles, d["poles"], "--poles", allow_unstable)
    plant = opts.params.plant
    K, design = design_place(plant, p)
    velocity = velocity or d["velocity"]
    design["velocity"] = velocity
    A, B = linearise(plant)
    if ref not in ("none", "sine"):
        raise UsageError(f"--ref: use none or sine, got {ref!r}")
    design["ref"] = ref
    if ref == "sine":
        sweep = plan_sweep(
            sine["amp"] if amp is None else amp,
            list(sine["omegas"] if omegas is None else omegas),
            sine["transient"],
            sine["periods"],
            opts.rate,
            opts.duration,
        )
        design.update(amp=sweep.amp, omegas=list(sweep.omegas), transient=sweep.transient)
        model = state_feedback_loop(A, B, K).frequency_response(sweep.omegas)
        predicted: dict[str, Any] = {"frequency_response": model.points()}
    else:
        predicted = {}
    result = LabResult(LAB, design, predicted, rows=rows(design))
    theta0 = d["theta0"] if theta0 is None else theta0
    if opts.no_run:
        meta = {"design": design, "predicted_metrics": predicted}
        signals = {}
        if ref == "none":
            duration = opts.duration or d["duration"]
            signals = pendulum.predict_run(plant, K, theta0, 0.0, 0.0, duration)
        result.preview = preview(LAB, opts, meta, signals)
        return result
    observer_poles = pendulum.poles_from(None, d["observer_poles"], "--observer-poles")
    if ref == "sine":
        check_track(sweep.amp * float(model.gain.max()) * 1.2, opts.params, "--amp")
        refs = sweep.references
        duration = sweep.duration
        plans = sweep.plans()
    else:
        refs = [Step(0.0)]
        duration = opts.duration or d["duration"]
        plans = [RunPlan(label="balance")]
    size = d["push_size"] if push_size is None else push_size
    request = rig_request(
        opts,
        LAB,
        theta=pendulum.release(theta0),
        pushes=tuple(pendulum.pushes(push, size, duration)),
    )
    jobs = fan_out(
        opts,
        len(refs),
        request,
        lambda idx: pendulum.controller(plant, K, velocity, observer_poles),
        references(refs),
        RunSpec(rate=opts.rate, duration=duration, balancing=True),
        instruction=pendulum.INSTRUCTION,
    )
    meta = {
        "design": design,
        "predicted_metrics": predicted,
        "reference": [r.to_dict() for r in refs],
    }
    result.record(execute(opts, LAB, jobs, meta, plans))
    result.notes.extend(excluded_notes((result.measured or {}).get("frequency_response") or []))
    return result


def analyse(run: Run, options: AnalysisOptions) -> dict[str, Any]:
    """Balance metrics; for a sine run also the fitted gain and phase of x against r."""
    s = run.signals
    if len(s.get("t", ())) == 0:
        return {}
    out = pendulum.balance_metrics(s, vmax_of(run))
    if sine_omega(run.attrs) is not None:
        from labcli.records import loaded

        out["frequency_response"] = sine_point(loaded(run))  # the fit reads the whole run
    return out


def combine(per_run: list[dict[str, Any]], run: Run) -> dict[str, Any]:
    """A balance run's own metrics; for sine runs the frequency response, one entry per
    frequency (gain and phase None where no fit was possible)."""
    design = run.attrs.get("design") or {}
    if design.get("ref") != "sine" and not run.runs:
        return per_run[0]
    omegas = design.get("omegas") or [None] * len(per_run)
    return {"frequency_response": sweep_points(per_run, omegas)}


def rows(design: dict[str, Any]) -> list[MetricRow]:
    """Balance metrics (a sine run prints its frequency-response table)."""
    return [] if design.get("ref") == "sine" else BALANCE_ROWS


def figure(runs: list[Run]) -> Any:
    """Cart, angle and voltage; for sine runs the reference, x and the fits."""
    from labcli.plotting import balance_figure, sine_figure

    if (runs[0].attrs.get("design") or {}).get("ref") == "sine":
        return sine_figure(runs)
    return balance_figure(runs)


#: the Bode figure's span [rad/s], as the lab book's figure
BODE_SPAN = (0.1, 100.0)


def model_response(run: Run, omega: Any = None) -> FrequencyResponse:
    """The model's closed-loop response from r1 to x of the run's design (by default
    over :data:`BODE_SPAN`), on the plant the run was designed with."""
    from labcli.params import Plant
    from labcli.responses import log_grid

    design = run.attrs.get("design") or {}
    plant = Plant(**((run.attrs.get("params") or {}).get("plant") or {}))
    A, B = linearise(plant)
    loop = state_feedback_loop(A, B, np.asarray(design["K"], dtype=float))
    return loop.frequency_response(log_grid(*BODE_SPAN) if omega is None else omega)


def bode(run: Run) -> Any:
    """The closed loop's Bode figure from r1 to x: the model's response and the measured
    points of the run's sine runs (hollow where the analysis left one out)."""
    from labcli.plotting import bode_figure, design_title

    points = (run.metrics or {}).get("frequency_response") or []
    measured = [measured_response(points, "measured (sine runs)")] if points else []
    title = f"{LAB}: {design_title(run)}, r1 -> x"
    return bode_figure(model_response(run), measured, title=title, output="X/R1")


def extra_figures(run: Run) -> list[Any]:
    """The Bode figure of a run of sine references (for the report)."""
    return [bode(run)] if (run.attrs.get("design") or {}).get("ref") == "sine" else []


def preview_figure(runs: list[Run]) -> Any:
    """The pre-lab figure: the Bode figure of a sine design, else the predicted balance."""
    from labcli.plotting import prediction_figure

    if (runs[0].attrs.get("design") or {}).get("ref") == "sine":
        return bode(runs[0])
    return prediction_figure(runs)


def describe(design: dict[str, Any]) -> str:
    """The requested poles."""
    poles = design.get("requested_poles") or []
    return "poles " + ", ".join(f"{re:g}{im:+g}j" for re, im in poles)


def design_items(design: dict[str, Any]) -> list[tuple[str, str]]:
    """The design block: (name, value) lines, as the terminal and the report show them."""
    d = design
    return [
        ("open-loop poles", pairs(d["open_loop_poles"])),
        ("ranks", f"controllability {d['ctrb_rank']}, observability {d['obsv_rank']}"),
        ("K (Ackermann)", vector(d["K"])),
        ("closed-loop poles", pairs(d["closed_loop_poles"])),
        ("velocities", d["velocity"]),
    ]


procedure = run_place_poles
