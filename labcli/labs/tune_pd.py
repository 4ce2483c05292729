"""Lab 4: PD (lead) position control of the cart and the other reference signals.

C(s) = Kd (s + a) / (s/p + 1) on the position error, run in discrete time (Tustin) at the
loop rate. The design work: for each controller zero, the interval of Kd meeting the
rise-time and overshoot limits on the model. The runs: a step (step metrics) or a pulse
train, sine, triangle, sawtooth or decaying sine (tracking metrics; gain and phase for the
sine), predicted and measured.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from labcli.analysis import tracking_metrics
from labcli.controllers import LeadController
from labcli.design import (
    metrics_row,
    pd_design,
    pd_loop,
    predict,
    search_grid,
    second_order_bounds,
    step_sweep,
)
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
from labcli.formatting import fmt
from labcli.labs.kit.robust import odds_items
from labcli.labs.kit.step import (
    CART_INSTRUCTION,
    STEP_ROWS,
    check_limits,
    limited_prediction,
    limited_step_sweep,
    run_meta,
    step_analysis,
)
from labcli.labs.kit.sweep import sine_point
from labcli.labs.registry import MetricRow, describe_scalars
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import ExpSine, Pulse, Reference, Sawtooth, Sine, Step, Triangle, peak
from labcli.storage import RunPlan

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.storage import Run

LAB = "tune-pd"
SIGNALS = ("t", "x", "ref", "u")
OPTIONAL_SIGNALS = ("ref", "u")
HEADLINES = ("rise_time", "gain", "rms_error")
JUDGED_BY_STEP = True
READS_IN_CHUNKS = True
#: the highest reference frequency a run accepts [Hz] (20 samples per period at 1 kHz)
MAX_FREQUENCY = 50.0
INPUTS = ("step", "pulse", "sine", "triangle", "sawtooth", "expsine")

TRACKING_ROWS = [
    MetricRow("rms_error", "RMS tracking error", "m"),
    MetricRow("peak_error", "peak tracking error", "m"),
]
SINE_ROWS = [
    MetricRow("gain", "gain x / ref", ""),
    MetricRow("phase_deg", "phase x - ref", "deg"),
]


def check_pd(Kd: float, zero: float, pole: float) -> None:
    """Kd, the zero a and the pole p must be positive."""
    if not Kd > 0:
        raise UsageError(f"--kd: the derivative gain must be positive (V*s/m), got {Kd:g}")
    if not zero > 0:
        raise UsageError(f"--zero: the zero a (at s = -a) must be positive (1/s), got {zero:g}")
    if not pole > 0:
        raise UsageError(f"--pole: the filtering pole p must be positive (1/s), got {pole:g}")


def make_reference(
    kind: str,
    amp: float | None = None,
    freq: float | None = None,
    period: float | None = None,
    duty: float | None = None,
) -> Reference:
    """The reference ``kind`` with the sheet's defaults for what is not given.

    ``amp`` [m], ``freq`` [Hz], ``period`` [s], ``duty`` a fraction in (0, 1).
    """
    if kind not in INPUTS:
        raise UsageError(f"--input: {kind!r} is not one of {', '.join(INPUTS)}")
    d = load_sheet(LAB)["inputs"][kind]
    amp = d["amp"] if amp is None else amp
    if amp == 0:
        raise UsageError("--amp: the amplitude must not be zero")
    if freq is not None and not freq > 0:
        raise UsageError(f"--freq: the frequency must be positive, got {freq:g} Hz")
    if freq is not None and freq > MAX_FREQUENCY:
        raise UsageError(
            f"--freq: {freq:g} Hz is beyond what the cart can follow or a 1 kHz loop can "
            f"sample well; use at most {MAX_FREQUENCY:g} Hz"
        )
    if period is not None and not period > 0:
        raise UsageError(f"--period: the period must be positive, got {period:g} s")
    if duty is not None and not 0 < duty < 1:
        raise UsageError(
            f"--duty: the duty cycle lies strictly between 0 and 100 %, got {duty * 100:g} %"
        )
    if kind == "step":
        return Step(amp)
    if kind == "pulse":
        return Pulse(
            amp, d["period"] if period is None else period, d["duty"] if duty is None else duty
        )
    if kind == "sine":
        return Sine(amp, 2 * math.pi * (d["freq"] if freq is None else freq))
    if kind == "triangle":
        return Triangle(amp, d["freq"] if freq is None else freq)
    if kind == "sawtooth":
        return Sawtooth(amp, d["freq"] if freq is None else freq)
    omega = d["omega"] if freq is None else 2 * math.pi * freq
    return ExpSine(amp, d["decay"], omega)


def search_pd(
    opts: RunOptions,
    zeros: list[tuple[str, float]],
    kd_grid: np.ndarray,
    pole: float,
    os_max: float,
    tr_max: float,
    step: float,
) -> LabResult:
    """For each zero, the interval of Kd meeting both limits on the model."""
    kd_range: dict[str, list[float] | None] = {}
    best: dict[str, float | None] = {}
    for text, a in zeros:
        check_pd(float(kd_grid.min()), a, pole)
        sweep = step_sweep(pd_loop(opts.params.plant, kd_grid, a, pole), step)
        found = search_grid(kd_grid, sweep, tr_max, os_max)
        kd_range[text] = found.both
        best[text] = found.best
    limited = _limited_search(opts, zeros, kd_grid, pole, os_max, tr_max, step)
    design = {
        "law": "C(s) = Kd (s + a) / (s/p + 1)",
        "pole": pole,
        "search": {
            "kd_range": [float(kd_grid[0]), float(kd_grid[-1]), len(kd_grid)],
            "os_max": os_max,
            "tr_max": tr_max,
            "zeros": [a for _, a in zeros],
        },
        "kd_range": kd_range,
        "kd_best": best,
        "feasible": any(v is not None for v in kd_range.values()),
        **second_order_bounds(os_max, tr_max),
        "limited": limited,
    }
    result = LabResult(LAB, design, None, rows=[])
    for text, interval in kd_range.items():
        on_rig = limited["kd_range"][text]
        result.notes.append(
            f"zero a = {text}: "
            + _interval_text(interval)
            + " on the linear model, "
            + _interval_text(on_rig)
            + f" on the limited model (tr <= {tr_max:g} s, Mp <= {os_max:g} %)"
        )
    return result


def _search_on_rigs(
    result: LabResult,
    opts: RunOptions,
    zeros: list[tuple[str, float]],
    kd_grid: np.ndarray,
    pole: float,
    os_max: float,
    tr_max: float,
    step: float,
    design_model: str,
    ranges: dict[str, tuple[float, float]],
    robust: int | None,
) -> None:
    """Every (zero, Kd) of the grid on the simulator's rigs (``design.robust``), and per
    zero the design most likely to meet the limits (``design.robust.per_zero``)."""
    from labcli.labs.kit.robust import robust_note, search_on_rigs, settings_text
    from labcli.robust import choose

    duration, kd, a, controller_of = _pd_grid(opts, zeros, kd_grid, pole)
    grid = [{"Kd": float(k), "zero": float(z)} for k, z in zip(kd, a, strict=True)]
    answer = search_on_rigs(
        opts, LAB, grid, controller_of, step, duration, ranges, robust, tr_max, os_max
    )
    robust_doc = answer.to_dict()
    per_zero = {}
    for text, value in zeros:
        # each zero's best as the whole search chooses (ties by margin, then volts)
        top = choose([c for c in answer.candidates if c.settings["zero"] == value])
        per_zero[text] = None if top is None else top.to_dict()
        if top is None:
            said = f"no Kd meets the limits on any of the {answer.rigs} rig(s)"
        else:
            low, high = top.interval()
            said = (
                f"{settings_text({'Kd': top.settings['Kd']})} meets the limits on "
                f"{top.p_meet:.0%} of {top.rigs} rig(s) (95 % interval [{low:.0%}, {high:.0%}])"
            )
        result.notes.append(f"zero a = {text} on the {design_model} search: {said}")
    robust_doc["per_zero"] = per_zero
    result.design["robust"] = robust_doc
    result.design["design_model"] = design_model
    result.notes.append(robust_note(answer, design_model, os_max, tr_max))


def _pd_grid(
    opts: RunOptions, zeros: list[tuple[str, float]], kd_grid: np.ndarray, pole: float
) -> tuple[float, np.ndarray, np.ndarray, Any]:
    """The searches' grid: every (zero, Kd) as one design, zero by zero: the duration of
    each design's step [s], its Kd and zero ``(designs,)``, and ``controller_of(indices)``."""
    duration = (
        opts.duration
        if opts.duration is not None
        else load_sheet(LAB)["inputs"]["step"]["duration"]
    )
    kd = np.tile(kd_grid, len(zeros))
    a = np.repeat([z for _, z in zeros], len(kd_grid))
    return duration, kd, a, lambda idx: LeadController(kd[idx], a[idx], pole)


def _interval_text(interval: list[float] | None) -> str:
    return "no Kd" if interval is None else f"Kd in [{interval[0]:g}, {interval[1]:g}]"


def _limited_search(
    opts: RunOptions,
    zeros: list[tuple[str, float]],
    kd_grid: np.ndarray,
    pole: float,
    os_max: float,
    tr_max: float,
    step: float,
) -> dict[str, Any]:
    """The search on the limited model: every (zero, Kd) of the grid as one rig of a
    batch on the ideal rig, run for the step's default duration, with the keys of the
    linear search."""
    n = len(kd_grid)
    duration, _, _, controller_of = _pd_grid(opts, zeros, kd_grid, pole)
    _, metrics = limited_step_sweep(opts, controller_of, step, duration, n * len(zeros))
    out: dict[str, Any] = {"kd_range": {}, "kd_best": {}}
    for j, (text, _) in enumerate(zeros):
        part = {name: values[j * n : (j + 1) * n] for name, values in metrics.items()}
        found = search_grid(kd_grid, part, tr_max, os_max)
        out["kd_range"][text] = found.both
        out["kd_best"][text] = found.best
    out["feasible"] = any(v is not None for v in out["kd_range"].values())
    return out


def run_tune_pd(
    opts: RunOptions,
    Kd: float | None = None,
    zero: float | None = None,
    pole: float | None = None,
    input_kind: str = "step",
    amp: float | None = None,
    freq: float | None = None,
    period: float | None = None,
    duty: float | None = None,
    search: bool = False,
    zeros: list[tuple[str, float]] | None = None,
    kd_grid: list[float] | None = None,
    os_max: float | None = None,
    tr_max: float | None = None,
    design_model: str = "linear",
    robust: int | None = None,
    scatter: list[str] | None = None,
) -> LabResult:
    """Design, predict, run and compare the PD loop on one reference signal.

    Parameters
    ----------
    Kd, zero, pole
        Controller gain [V*s/m], zero a [1/s] and filtering pole p [1/s].
    input_kind
        One of :data:`INPUTS`; ``amp`` [m], ``freq`` [Hz], ``period`` [s] and ``duty``
        (a fraction) shape it.
    search
        Instead: for each of ``zeros`` (text as given, value), the interval of ``kd_grid``
        meeting ``os_max`` [%] and ``tr_max`` [s] on the model.
    design_model, robust, scatter
        ``rig`` or ``robust``: the search also runs every (zero, Kd) on the simulator,
        on the params file's own rig or on ``robust`` rigs drawn from ``scatter``
        (``KEY=LOW:HIGH`` or ``KEY=PCT%``; default: the params file's intervals), and
        reports each zero's design most likely to meet the limits, with its odds.
    """
    from labcli.labs.kit.robust import check_robust
    from labcli.labs.step_p import check_design_model

    sheet = load_sheet(LAB)
    d = sheet["defaults"]
    pole = d["pole"] if pole is None else pole
    check_design_model(design_model)
    ranges = check_robust(design_model, robust, scatter, opts.params, search, "the design")
    if search:
        spec = sheet["specifications"]["lab4"]
        os_max = spec["os_max"] if os_max is None else os_max
        tr_max = spec["tr_max"] if tr_max is None else tr_max
        check_limits(os_max, tr_max)
        zeros = zeros or [(f"{z:g}", z) for z in d["search_zeros"]]
        start, stop, step_ = d["kd_range"]
        grid = np.asarray(
            kd_grid if kd_grid is not None else np.round(np.arange(start, stop + 1e-9, step_), 6)
        )
        if len(grid) == 0 or grid.min() <= 0:
            raise UsageError("--kd-range: the gains must be positive, e.g. 2:6:0.01")
        result = search_pd(opts, zeros, grid, pole, os_max, tr_max, amp or d["step"])
        if design_model in ("rig", "robust"):
            _search_on_rigs(
                result, opts, zeros, grid, pole, os_max, tr_max, amp or d["step"], design_model,
                ranges, robust,
            )  # fmt: skip
        return result
    Kd = d["kd"] if Kd is None else Kd
    zero = d["zero"] if zero is None else zero
    check_pd(Kd, zero, pole)
    reference = make_reference(input_kind, amp, freq, period, duty)
    duration = (
        opts.duration if opts.duration is not None else sheet["inputs"][input_kind]["duration"]
    )
    transient = min(d["transient"], duration / 3)
    loop = pd_loop(opts.params.plant, Kd, zero, pole)
    design = pd_design(opts.params.plant, Kd, zero, pole)
    design.update(
        input=reference.to_dict(),
        discretisation="Tustin (bilinear) at the loop rate",
        transient=transient,
    )
    if isinstance(reference, Step):
        design["step"] = reference.amplitude
    prediction = predict(loop, reference, opts.rate, duration)
    if isinstance(reference, Step):
        predicted = metrics_row(step_sweep(loop, reference.amplitude), 0).to_dict()
    else:
        predicted = tracking_metrics(prediction.t, prediction.ref, prediction.x)
        if isinstance(reference, Sine):
            predicted.update(loop.frequency_response([reference.omega]).points()[0])
    if os_max is not None or tr_max is not None:
        design.update(second_order_bounds(os_max, tr_max))
    result = LabResult(LAB, design, predicted, rows=rows(design))
    limited = limited_prediction(
        result, opts, analyse, LeadController(Kd, zero, pole), reference, duration
    )
    meta = run_meta(result, reference)
    if opts.no_run:
        result.preview = preview(LAB, opts, meta, prediction.signals(), limited.signals())
        return result
    check_track(peak(reference, duration), opts.params, "--amp")
    jobs = fan_out(
        opts,
        1,
        rig_request(opts, LAB),
        lambda idx: LeadController(Kd, zero, pole),
        lambda idx: reference.values,
        RunSpec(rate=opts.rate, duration=duration),
        instruction=CART_INSTRUCTION,
        centre=True,
    )
    plan = RunPlan(predicted=prediction.signals(), limited=limited.signals())
    result.record(execute(opts, LAB, jobs, meta, [plan]))
    if (result.measured or {}).get("excluded"):
        result.notes.append(
            "the run's gain and phase are left out of the comparison with the model: "
            + result.measured["excluded"]
        )
    return result


def _input_kind(run_or_design: dict[str, Any]) -> str:
    return ((run_or_design.get("input") or {}).get("kind")) or "step"


def analyse(run: Run, options: AnalysisOptions) -> dict[str, Any]:
    """Step metrics for a step; RMS and peak tracking error for the other references,
    and for a sine the gain and phase of a sinusoid fit after the transient."""
    design = run.attrs.get("design") or {}
    reference = run.attrs.get("reference")
    kind = _input_kind(design) if "input" in design else (reference or {}).get("kind", "step")
    if kind == "step":
        return step_analysis(run, options)
    from labcli.records import loaded

    run = loaded(run)  # the tracking metrics read the whole record
    s = run.signals
    if len(s.get("t", ())) < 2:
        return {}
    out: dict[str, Any] = tracking_metrics(s["t"], s["ref"], s["x"])
    if kind == "sine":
        omega = float((design.get("input") or reference)["omega"])
        fr = sine_point(run, load_sheet(LAB)["defaults"]["transient"], omega)
        out.update(fr or {"gain": None, "phase_deg": None, "residual": None})
    return out


def rows(design: dict[str, Any]) -> list[MetricRow]:
    """Step metrics for a step; tracking errors (and gain and phase for a sine) else."""
    if "search" in design:
        return []
    kind = _input_kind(design)
    if kind == "step":
        return STEP_ROWS
    return TRACKING_ROWS + (SINE_ROWS if kind == "sine" else [])


def figure(runs: list[Run]) -> Any:
    """The step response, or the tracked reference with the fitted sinusoids."""
    from labcli.plotting import sine_figure, step_figure, tracking_figure

    design = runs[0].attrs.get("design") or {}
    kind = _input_kind(design)
    if kind == "step":
        return step_figure(runs)
    if kind == "sine":
        return sine_figure(runs)
    return tracking_figure(runs)


def preview_figure(runs: list[Run]) -> Any:
    """The predicted step response (with the markers), or each predicted signal."""
    from labcli.plotting import prediction_figure, step_figure

    if _input_kind(runs[0].attrs.get("design") or {}) == "step":
        return step_figure(runs)
    return prediction_figure(runs)


def describe(design: dict[str, Any]) -> str:
    """The controller and the input."""
    text = describe_scalars(design, ("Kd", "zero", "step"))
    kind = _input_kind(design)
    return text if kind == "step" else f"{text} input={kind}"


def title(design: dict[str, Any]) -> str:
    """``Kd = 5.62 V s/m, a = 12 1/s, p = 200 1/s``."""
    parts = []
    for key, name, unit in (("Kd", "Kd", "V s/m"), ("zero", "a", "1/s"), ("pole", "p", "1/s")):
        if isinstance(design.get(key), int | float):
            parts.append(f"{name} = {design[key]:g} {unit}")
    return ", ".join(parts)


def design_items(design: dict[str, Any]) -> list[tuple[str, str]]:
    """The design block: (name, value) lines, as the terminal and the report show them."""
    d = design
    if "search" in d:
        s = d["search"]
        return [
            (
                "search",
                f"Kd on {s['kd_range'][0]:g}..{s['kd_range'][1]:g} "
                f"({s['kd_range'][2]} gains), p = {d['pole']:g}, Mp <= "
                f"{fmt(s['os_max'], '%')}, tr <= {fmt(s['tr_max'], 's')}",
            ),
            *odds_items(d),
        ]
    else:
        return [
            (
                "controller",
                f"C(s) = {d['Kd']:g} (s + {d['zero']:g}) / "
                f"(s/{d['pole']:g} + 1), Kp = {d['Kp']:.4g} V/m",
            ),
            (
                "closed-loop poles",
                ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in d["closed_loop_poles"]),
            ),
            ("input", d["input"]["kind"]),
            ("discretisation", d["discretisation"]),
        ]


procedure = run_tune_pd
