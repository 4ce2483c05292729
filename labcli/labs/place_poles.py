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

from labcli.analysis import frequency_response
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
from labcli.labs import balance
from labcli.labs.balance import BALANCE_ROWS
from labcli.labs.registry import MetricRow
from labcli.model import linearise
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Sine, Step
from labcli.state_feedback import closed_loop_frequency_response, design_place
from labcli.storage import RunPlan

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.storage import Run

LAB = "place-poles"
#: the highest sine frequency of a run [rad/s]
MAX_OMEGA = 300.0
SIGNALS = ("t", "x", "theta", "u", "u_cmd", "ref")
OPTIONAL_SIGNALS = ("u_cmd", "ref")
HEADLINES = ("theta_max", "runs")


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
    p = balance.poles_from(poles, d["poles"], "--poles", allow_unstable)
    plant = opts.params.plant
    K, design = design_place(plant, p)
    velocity = velocity or d["velocity"]
    design["velocity"] = velocity
    A, B = linearise(plant)
    if ref not in ("none", "sine"):
        raise UsageError(f"--ref: use none or sine, got {ref!r}")
    design["ref"] = ref
    if ref == "sine":
        amp = sine["amp"] if amp is None else amp
        omegas = list(sine["omegas"] if omegas is None else omegas)
        for w in omegas:
            if not 0 < w <= MAX_OMEGA:
                raise UsageError(
                    f"--omega: a frequency lies in (0, {MAX_OMEGA:g}] rad/s (the loop samples "
                    f"it 20 times a period at 1 kHz), got {w:g} rad/s"
                )
        if len(omegas) > 20:
            raise UsageError(f"--omega: at most 20 frequencies in one file, got {len(omegas)}")
        if amp == 0:
            raise UsageError("--amp: the amplitude must not be zero")
        design.update(amp=amp, omegas=omegas, transient=sine["transient"])
        predicted: dict[str, Any] = {
            "frequency_response": [closed_loop_frequency_response(A, B, K, w) for w in omegas]
        }
    else:
        predicted = {}
    result = LabResult(LAB, design, predicted, rows=rows(design))
    theta0 = d["theta0"] if theta0 is None else theta0
    if opts.no_run:
        meta = {"design": design, "predicted_metrics": predicted}
        signals = {}
        if ref == "none":
            duration = opts.duration or d["duration"]
            signals = balance.predict_run(plant, K, theta0, 0.0, 0.0, duration)
        result.preview = preview(LAB, opts, meta, signals)
        return result
    observer_poles = balance.poles_from(None, d["observer_poles"], "--observer-poles")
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
    size = d["push_size"] if push_size is None else push_size
    request = rig_request(
        opts,
        LAB,
        theta=balance.release(theta0),
        pushes=tuple(balance.pushes(push, size, duration)),
    )
    jobs = fan_out(
        opts,
        len(refs),
        request,
        lambda idx: balance.controller(plant, K, velocity, observer_poles),
        balance.references(refs),
        RunSpec(rate=opts.rate, duration=duration, balancing=True),
        instruction=balance.INSTRUCTION,
    )
    meta = {
        "design": design,
        "predicted_metrics": predicted,
        "reference": [r.to_dict() for r in refs],
    }
    result.record(execute(opts, LAB, jobs, meta, plans))
    for fr in (result.measured or {}).get("frequency_response") or []:
        if fr.get("excluded"):
            result.notes.append(
                f"omega = {fr['omega']:g} rad/s: left out of the comparison with the model: "
                + fr["excluded"]
            )
    return result


def _omega(run: Run) -> float | None:
    """The frequency of the run's sine reference [rad/s] (None: it balanced)."""
    settings = run.attrs.get("settings") or {}
    if "omega" in settings:
        return float(settings["omega"])
    refs = run.attrs.get("reference")
    if isinstance(refs, list) and len(refs) == 1 and refs[0].get("kind") == "sine":
        return float(refs[0]["omega"])
    return None


def analyse(run: Run, options: AnalysisOptions) -> dict[str, Any]:
    """Balance metrics; for a sine run also the fitted gain and phase of x against r."""
    s = run.signals
    if len(s.get("t", ())) == 0:
        return {}
    out = balance.balance_metrics(s, balance.vmax_of(run))
    omega = _omega(run)
    if omega is not None:
        transient = float((run.attrs.get("design") or {}).get("transient", 4.0))
        out["frequency_response"] = frequency_response(
            s["t"], s["ref"], s["x"], omega, transient, s.get("u"), balance.vmax_of(run)
        )
    return out


def combine(per_run: list[dict[str, Any]], run: Run) -> dict[str, Any]:
    """A balance run's own metrics; for sine runs the frequency response, one entry per
    frequency (gain and phase None where no fit was possible)."""
    design = run.attrs.get("design") or {}
    if design.get("ref") != "sine" and not run.runs:
        return per_run[0]
    omegas = design.get("omegas") or [None] * len(per_run)
    return {
        "frequency_response": [
            m.get("frequency_response")
            or {"omega": w, "gain": None, "phase_deg": None, "residual": None}
            for m, w in zip(per_run, omegas, strict=False)
        ]
    }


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


def bode_data(run: Run, points: int = 400) -> dict[str, Any]:
    """The closed loop's frequency response from r1 to x, as the lab book draws it: the
    model's ``omega`` [rad/s], ``gain_db`` [dB] and ``phase_deg`` [deg] over
    :data:`BODE_SPAN`, and the ``measured`` points of the sine runs (each ``omega``,
    ``gain``, ``phase_deg`` and ``excluded``) when the run has them."""
    from labcli.params import Plant

    design = run.attrs.get("design") or {}
    plant = Plant(**((run.attrs.get("params") or {}).get("plant") or {}))
    A, B = linearise(plant)
    K = np.atleast_2d(np.asarray(design["K"], dtype=float))
    omega = np.logspace(np.log10(BODE_SPAN[0]), np.log10(BODE_SPAN[1]), points)
    model = [closed_loop_frequency_response(A, B, K, w) for w in omega]
    gain = np.array([m["gain"] for m in model])
    phase = np.unwrap(np.radians([m["phase_deg"] for m in model]))
    return {
        "omega": omega,
        "gain_db": 20 * np.log10(gain),
        "phase_deg": np.degrees(phase),
        "measured": list((run.metrics or {}).get("frequency_response") or []),
    }


def extra_figures(run: Run) -> list[Any]:
    """The Bode figure of a run of sine references (for the report)."""
    from labcli.plotting import bode_figure

    return [bode_figure(run)] if (run.attrs.get("design") or {}).get("ref") == "sine" else []


def preview_figure(runs: list[Run]) -> Any:
    """The pre-lab figure: the Bode figure of a sine design, else the predicted balance."""
    from labcli.plotting import bode_figure, prediction_figure

    if (runs[0].attrs.get("design") or {}).get("ref") == "sine":
        return bode_figure(runs[0])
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
