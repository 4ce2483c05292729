"""The cart's closed-loop frequency response under P or PD control.

Design: the loop (``u = K (r - x)``, or ``C(s) = Kd (s + a) / (s/p + 1)`` on the error)
and the model's response of x to the reference, its -3 dB bandwidth and its peak. Runs:
one sine run per frequency in one file, or one chirp (a swept sine) run; the measured
gain and phase beside the model's, the measured bandwidth and peak.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from labcli.analysis import FIT_SATURATION_MAX
from labcli.controllers import LeadController, ProportionalController
from labcli.design import pd_design, pd_loop, proportional_design, proportional_loop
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
from labcli.labs.kit.runs import references, vmax_of
from labcli.labs.kit.step import CART_INSTRUCTION
from labcli.labs.kit.sweep import (
    check_omegas,
    excluded_notes,
    measured_response,
    plan_sweep,
    sine_point,
    sweep_points,
)
from labcli.labs.registry import MetricRow
from labcli.params import Plant
from labcli.responses import chirp_response, log_grid
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Chirp, sine_omega
from labcli.storage import RunPlan

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.design import Loop
    from labcli.responses import FrequencyResponse
    from labcli.storage import Run

LAB = "freq-resp"
SIGNALS = ("t", "x", "ref", "u")
OPTIONAL_SIGNALS = ("u",)
HEADLINES = ("bandwidth", "peak_db")
#: the span of the model's response for its bandwidth and peak [rad/s]
MODEL_SPAN = (0.01, 1000.0)

ROWS = [
    MetricRow("bandwidth", "-3 dB bandwidth", "rad/s"),
    MetricRow("peak_omega", "frequency of the largest gain", "rad/s"),
    MetricRow("peak_db", "largest gain", "dB"),
]
METRIC_ROWS = (*ROWS,)


def _loop(plant: Plant, design: dict[str, Any]) -> Loop:
    """The closed loop of the design on ``plant``."""
    if design["controller"] == "P":
        return proportional_loop(plant, design["K"])
    return pd_loop(plant, design["Kd"], design["zero"], design["pole"])


def _controller(design: dict[str, Any]) -> Any:
    if design["controller"] == "P":
        return ProportionalController(design["K"])
    return LeadController(design["Kd"], design["zero"], design["pole"])


def design_loop(
    opts: RunOptions,
    k: float | None = None,
    kd: float | None = None,
    zero: float | None = None,
    pole: float | None = None,
) -> dict[str, Any]:
    """The controller's design: P with ``k`` [V/m] (the sheet's default), or PD when
    ``kd`` [V*s/m] or ``zero`` [1/s] is given (``pole`` [1/s] its filter)."""
    d = load_sheet(LAB)["defaults"]
    plant = opts.params.plant
    if kd is not None or zero is not None:
        if k is not None:
            raise UsageError("--k goes with P control; give --kd and --zero for PD, not both")
        kd, zero = (d["kd"] if kd is None else kd), (d["zero"] if zero is None else zero)
        pole = d["pole"] if pole is None else pole
        for name, value in (("--kd", kd), ("--zero", zero), ("--pole", pole)):
            if not value > 0:
                raise UsageError(f"{name}: must be positive, got {value:g}")
        return {"controller": "PD", **pd_design(plant, kd, zero, pole)}
    if pole is not None:
        raise UsageError("--pole goes with PD control (--kd, --zero)")
    k = d["k"] if k is None else k
    if not k > 0:
        raise UsageError(f"--k: the gain must be positive (V/m), got {k:g}")
    return {"controller": "P", **proportional_design(plant, k)}


def run_freq_resp(
    opts: RunOptions,
    k: float | None = None,
    kd: float | None = None,
    zero: float | None = None,
    pole: float | None = None,
    omegas: list[float] | None = None,
    chirp: tuple[float, float] | None = None,
    amp: float | None = None,
) -> LabResult:
    """Design the loop, predict its frequency response, run and compare.

    Parameters
    ----------
    k, kd, zero, pole
        P gain [V/m], or the PD gain [V*s/m], zero [1/s] and pole [1/s].
    omegas
        Sine frequencies [rad/s]: one run each, in one file.
    chirp
        Instead, one swept-sine run over this band [rad/s].
    amp
        Amplitude of the reference [m].
    """
    sheet = load_sheet(LAB)
    design = design_loop(opts, k, kd, zero, pole)
    if chirp is not None and omegas is not None:
        raise UsageError("--omega and --chirp are two ways to measure: give one of them")
    amp = sheet["defaults"]["amp"] if amp is None else amp
    loop = _loop(opts.params.plant, design)
    model = loop.frequency_response(log_grid(*MODEL_SPAN, 4000))
    predicted: dict[str, Any] = model.summary()
    if chirp is not None:
        check_omegas(list(chirp), opts.rate, "--chirp")
        if amp == 0:
            raise UsageError("--amp: the amplitude must not be zero")
        c = sheet["chirp"]
        duration = opts.duration or c["sweep"] + c["hold"]
        shortest = 2.0 * math.pi / chirp[0] + c["hold"]
        if duration < shortest:
            raise UsageError(
                f"--duration: a chirp from {chirp[0]:g} rad/s sweeps for at least one period "
                f"of it ({2.0 * math.pi / chirp[0]:.4g} s), then holds {c['hold']:g} s at "
                f"{chirp[1]:g} rad/s: give at least {math.ceil(shortest * 100) / 100:g}s, got "
                f"{duration:g} s"
            )
        reference = Chirp(amp, chirp[0], chirp[1], duration - c["hold"])
        refs, plans = [reference], [RunPlan(label="chirp")]
        design.update(amp=amp, chirp=list(chirp), sweep=reference.sweep)
        at = log_grid(chirp[0], chirp[1], c["points"])
    else:
        s = sheet["sine"]
        wanted = list(s["omegas"] if omegas is None else omegas)
        transient = (
            s["transient"] if opts.duration is None else min(s["transient"], opts.duration / 3)
        )
        sweep = plan_sweep(amp, wanted, transient, s["periods"], opts.rate, opts.duration)
        refs, plans, duration = sweep.references, sweep.plans(), sweep.duration
        design.update(amp=sweep.amp, omegas=list(sweep.omegas), transient=sweep.transient)
        at = np.asarray(sweep.omegas)
    predicted["frequency_response"] = loop.frequency_response(at).points()
    result = LabResult(LAB, design, predicted, rows=ROWS)
    meta = {
        "design": design,
        "predicted_metrics": predicted,
        "reference": [r.to_dict() for r in refs],
    }
    if opts.no_run:
        result.preview = preview(LAB, opts, meta, {})
        return result
    check_track(amp * float(model.gain.max()) * 1.2, opts.params, "--amp")
    jobs = fan_out(
        opts,
        len(refs),
        rig_request(opts, LAB),
        lambda idx: _controller(design),
        references(refs),
        RunSpec(rate=opts.rate, duration=duration),
        instruction=CART_INSTRUCTION,
        centre=True,
    )
    result.record(execute(opts, LAB, jobs, meta, plans))
    result.notes.extend(excluded_notes((result.measured or {}).get("frequency_response") or []))
    return result


def analyse(run: Run, options: AnalysisOptions) -> dict[str, Any]:
    """A sine run: its gain and phase; a chirp run: its response over the band, with the
    bandwidth and the peak."""
    design = run.attrs.get("design") or {}
    s = run.signals
    if len(s.get("t", ())) < 2:
        return {}
    if design.get("chirp"):
        band = (float(design["chirp"][0]), float(design["chirp"][1]))
        count = int(load_sheet(LAB)["chirp"]["points"])
        points = chirp_response(s["t"], s["ref"], s["x"], band, 0.0, count).points()
        if "u" in s and vmax_of(run) is not None:
            _mark_saturated(points, band, float(design["sweep"]), s["t"], s["u"], vmax_of(run))
        return {**measured_response(points).summary(), "frequency_response": points}
    if sine_omega(run.attrs) is None:  # neither a sine nor a chirp: nothing to fit
        return {}
    return {"frequency_response": sine_point(run, load_sheet(LAB)["sine"]["transient"])}


def _mark_saturated(
    points: list[dict[str, Any]],
    band: tuple[float, float],
    sweep: float,
    t: np.ndarray,
    u: np.ndarray,
    vmax: float,
) -> None:
    """Exclude each chirp point whose stretch of the sweep (the ticks while the chirp's
    frequency lay within the point's band) had the voltage at its limit for more than
    :data:`~labcli.analysis.FIT_SATURATION_MAX` of its ticks: the loop was not linear."""
    omegas = np.array([p["omega"] for p in points])
    if len(omegas) < 2:
        return
    ratio = np.sqrt(omegas[1:] / omegas[:-1])
    edges = np.concatenate([[omegas[0] / ratio[0]], omegas[:-1] * ratio, [omegas[-1] * ratio[-1]]])
    # the exponential sweep passes omega at sweep * ln(omega / omega0) / ln(omega1 / omega0)
    when = sweep * np.log(np.clip(edges, band[0], band[1]) / band[0]) / np.log(band[1] / band[0])
    at_limit = np.abs(u) >= vmax * (1 - 1e-9)
    for p, start, end in zip(points, when[:-1], when[1:], strict=True):
        ticks = (t >= start) & (t <= max(end, start + (t[1] - t[0])))
        share = float(at_limit[ticks].mean()) if ticks.any() else 0.0
        p["saturated_share"] = share
        if share > FIT_SATURATION_MAX:
            why = f"{100 * share:.0f} % of its ticks at the {vmax:g} V limit"
            p["excluded"] = f"{p['excluded']}; {why}" if p.get("excluded") else why


def combine(per_run: list[dict[str, Any]], run: Run) -> dict[str, Any]:
    """The file's response: the chirp run's own, or the points of the sine runs in the
    order of their frequencies, with the bandwidth and the peak they show."""
    design = run.attrs.get("design") or {}
    if design.get("chirp"):
        return per_run[0]
    points = sweep_points(per_run, design.get("omegas") or [None] * len(per_run))
    return {**measured_response(points).summary(), "frequency_response": points}


def rows(design: dict[str, Any]) -> list[MetricRow]:
    """The bandwidth and the peak (the CLI prints the table of frequencies)."""
    return ROWS


def responses_of(run: Run) -> tuple[FrequencyResponse, list[FrequencyResponse]]:
    """The model's response of the run's design (on the plant it was designed with) and
    the measured one, if the run has it."""
    design = run.attrs.get("design") or {}
    loop = _loop(Plant(**((run.attrs.get("params") or {}).get("plant") or {})), design)
    points = (run.metrics or {}).get("frequency_response") or []
    how = "chirp" if design.get("chirp") else "sine runs"
    measured = [measured_response(points, f"measured ({how})")] if points else []
    return loop.frequency_response(log_grid(*_span(design)), "model"), measured


def _span(design: dict[str, Any]) -> tuple[float, float]:
    """The Bode figure's span [rad/s]: a decade around the measured frequencies."""
    measured = design.get("chirp") or design.get("omegas") or [1.0, 10.0]
    return min(measured) / 10.0, max(measured) * 10.0


def figure(runs: list[Run]) -> Any:
    """The Bode figure: the model's response and each run's measured points."""
    from labcli.plotting import bode_figure, design_title

    model, _ = responses_of(runs[0])
    measured = []
    for run in runs:
        _, own = responses_of(run)
        if own and len(runs) > 1 and run.path:
            own[0] = measured_response(
                (run.metrics or {}).get("frequency_response") or [], str(run.path.name)
            )
        measured += own
    return bode_figure(model, measured, title=f"{LAB}: {design_title(runs[0])}, r -> x")


def extra_figures(run: Run) -> list[Any]:
    """The recorded signals over time: the reference, x and the fits, and the voltage."""
    from labcli.plotting import sine_figure, tracking_figure

    return [
        tracking_figure([run])
        if (run.attrs.get("design") or {}).get("chirp")
        else sine_figure([run])
    ]


def preview_figure(runs: list[Run]) -> Any:
    """The pre-lab figure: the model's Bode figure."""
    return figure(runs)


def describe(design: dict[str, Any]) -> str:
    """The controller and how it is measured."""
    how = (
        "chirp {:g}:{:g} rad/s".format(*design["chirp"])
        if design.get("chirp")
        else "omega " + ",".join(f"{w:g}" for w in design.get("omegas") or [])
    )
    return f"{title(design)}; {how}"


def title(design: dict[str, Any]) -> str:
    """``K = 16.2 V/m`` or ``Kd = 5.62 V s/m, a = 12 1/s, p = 200 1/s``."""
    if design.get("controller") == "P":
        return f"K = {design['K']:g} V/m"
    return f"Kd = {design['Kd']:g} V s/m, a = {design['zero']:g} 1/s, p = {design['pole']:g} 1/s"


def design_items(design: dict[str, Any]) -> list[tuple[str, str]]:
    """The design block: the controller, the closed-loop poles and the measurement."""
    poles = ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in design.get("closed_loop_poles") or [])
    how = (
        "one chirp run, {:g} to {:g} rad/s over {:g} s".format(*design["chirp"], design["sweep"])
        if design.get("chirp")
        else f"one sine run per frequency, {len(design.get('omegas') or [])} in one file"
    )
    return [
        ("controller", title(design)),
        ("closed-loop poles", poles),
        ("amplitude", f"{design['amp']:g} m"),
        ("measured by", how),
    ]


procedure = run_freq_resp
