"""Lab 3 part B and Lab 4: proportional position control of the cart.

Design u = K (x_ref - x) on the cart-alone model, predict the step response, run it on
the backend (the cart alone, no pendulum), and compare the step metrics. The design work
of the labs: a gain search on a grid against rise-time and overshoot limits (with the
interval of gains meeting each limit alone and the second-order bounds zeta_min and
omega_n_min), and sweeps over gains, predicted and optionally run.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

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
from labcli.labs.kit.robust import (
    ON_RIGS,
    check_robust,
    odds_items,
    robust_note,
    run_verdict,
    search_on_rigs,
)
from labcli.labs.kit.step import (
    CART_INSTRUCTION,
    STEP_ROWS,
    check_limits,
    limited_prediction,
    limited_step_sweep,
    run_meta,
    step_analysis,
)
from labcli.labs.registry import MetricRow, describe_scalars, mean_of_runs
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.signals import Step
from labcli.storage import RunPlan

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.storage import Run

LAB = "step-p"
SIGNALS = ("t", "x", "ref")
OPTIONAL_SIGNALS = ("ref",)
HEADLINES = ("rise_time",)
JUDGED_BY_STEP = True
READS_IN_CHUNKS = True


def check_gain(K: float, option: str = "--k") -> None:
    """A proportional gain must be positive and plausible."""
    k_max = load_sheet(LAB)["limits"]["k_max"]
    if not K > 0:
        raise UsageError(f"{option}: the gain must be positive (V/m), got {K:g}")
    if K > k_max:
        raise UsageError(f"{option}: {K:g} V/m is beyond the lab's limit of {k_max:g} V/m")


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
    design_model: str = "linear",
    robust: int | None = None,
    scatter: list[str] | None = None,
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
    design_model
        Whose answer the search runs: ``linear`` (the course's model), ``limited``
        (the loop as it runs on the ideal rig; both are reported), ``rig`` (the params
        file's own realism, as ``predicted_rig`` predicts) or ``robust`` (the gain most
        likely to meet the limits on rigs drawn from what is not known: ``scatter``).
    robust
        Rigs the robust search draws (default :data:`labcli.robust.DEFAULT_RIGS`).
    scatter
        What is not known about the rig, ``KEY=LOW:HIGH`` or ``KEY=PCT%`` each
        (default: the ``interval`` of each key of the params file that has one).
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
    check_design_model(design_model)
    ranges = check_robust(design_model, robust, scatter, opts.params, search)
    if run_sweep and sweep is None:
        raise UsageError(
            "--run-sweep runs the gains of --sweep: give them, e.g. --sweep 10,16.2,25 --run-sweep"
        )
    if search and sweep is not None:
        raise UsageError(
            "--search and --sweep do different things (find one gain, predict a list of "
            "them): give one"
        )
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
        on_rig = search_grid(
            grid,
            limited_step_sweep(
                opts, lambda idx: ProportionalController(grid[idx]), step, duration, len(grid)
            )[1],
            tr_max,
            os_max,
        )
        design.update(
            search={
                "k_range": [float(grid[0]), float(grid[-1]), len(grid)],
                "os_max": os_max,
                "tr_max": tr_max,
            },
            feasible=found.feasible,
            bounds=found.bounds,
            design_model=design_model,
            limited=_answer(on_rig),
        )
        chosen = found if design_model == "linear" else on_rig
        notes.extend(
            _answer_note(answer, which, os_max, tr_max, duration)
            for answer, which in ((found, "linear model"), (on_rig, "limited model"))
        )
        if design_model in ON_RIGS:
            answer = search_on_rigs(
                opts,
                LAB,
                [{"K": float(k)} for k in grid],
                lambda idx: ProportionalController(grid[idx]),
                step,
                duration,
                ranges,
                robust,
                tr_max,
                os_max,
            )
            design["robust"] = answer.to_dict()
            notes.append(robust_note(answer, design_model, os_max, tr_max))
            if answer.best is None:
                design.update(K=None, **second_order_bounds(os_max, tr_max))
                return LabResult(LAB, design, None, rows=[], notes=notes)
            K = answer.best.settings["K"]
            notes.append(f"runs K = {K:g} V/m, the {design_model} search's answer (--design-model)")
            chosen = None
        if chosen is not None and not chosen.feasible:
            design.update(K=None, **second_order_bounds(os_max, tr_max))
            result = LabResult(LAB, design, None, rows=[], notes=notes)
            result.notes.append(_no_gain_note(chosen.bounds, os_max, tr_max))
            return result
        if chosen is not None:
            K = chosen.best
            notes.append(f"runs K = {K:g} V/m, the {design_model} model's answer (--design-model)")
    K = defaults["k"] if K is None else K
    check_gain(K)
    design.update(proportional_design(plant, K))
    design["step"] = step
    if os_max is not None or tr_max is not None:
        design.update(second_order_bounds(os_max, tr_max))
    loop = proportional_loop(plant, K)
    predicted = metrics_row(step_sweep(loop, step), 0)
    result = LabResult(LAB, design, predicted.to_dict(), rows=STEP_ROWS, notes=notes)
    reference = Step(step)
    limited = limited_prediction(
        result, opts, analyse, ProportionalController(K), reference, duration
    )
    prediction = predict(loop, Step(step), opts.rate, duration)
    meta = run_meta(result, reference)
    if opts.no_run:
        result.preview = preview(LAB, opts, meta, prediction.signals(), limited.signals())
        return result
    check_track(step, opts.params)
    jobs = fan_out(
        opts,
        1,
        rig_request(opts, LAB),
        lambda idx: ProportionalController(K),
        lambda idx: reference.values,
        RunSpec(rate=opts.rate, duration=duration),
        instruction=CART_INSTRUCTION,
        centre=True,
    )
    plan = RunPlan(predicted=prediction.signals(), limited=limited.signals())
    del prediction  # the plan holds it until it is written
    result.record(execute(opts, LAB, jobs, meta, [plan]))
    if design.get("robust"):
        result.notes.append(run_verdict(result.measured, os_max, tr_max))
    return result


DESIGN_MODELS = ("linear", "limited", "rig", "robust")
#: the most gains one run file holds (refused before any prediction is made)
MAX_RUN_SWEEP = 500


def check_design_model(name: str) -> None:
    """``--design-model`` is one of :data:`DESIGN_MODELS`."""
    if name not in DESIGN_MODELS:
        raise UsageError(f"--design-model: {name!r} is not one of {', '.join(DESIGN_MODELS)}")


def _answer(found: Any) -> dict[str, Any]:
    """A search's answer under the keys of the linear one (``design.limited``), and the
    gains whose run does not settle within its record (``unsettled``)."""
    return {
        "K": found.best,
        "feasible": found.feasible,
        "bounds": found.bounds,
        "unsettled": found.unsettled,
    }


def _limits_text(os_max: float | None, tr_max: float | None) -> str:
    return " and ".join(
        text
        for text, value in (
            (f"tr <= {tr_max:g} s" if tr_max is not None else "", tr_max),
            (f"Mp <= {os_max:g} %" if os_max is not None else "", os_max),
        )
        if value is not None
    )


def _answer_note(
    found: Any, which: str, os_max: float | None, tr_max: float | None, duration: float
) -> str:
    limits = _limits_text(os_max, tr_max)
    if not found.feasible:
        text = f"{which}: no gain on the grid meets {limits}"
    else:
        text = f"{which}: the largest gain meeting {limits} is K = {found.best:g} V/m"
    if found.unsettled is not None and which == "limited model":
        lo, hi = found.unsettled
        text += f"; K in [{lo:g}, {hi:g}] does not settle within its {duration:g} s run"
    return text


def _no_gain_note(bounds: dict, os_max: float | None, tr_max: float | None) -> str:
    tr, os_ = bounds["rise_time"], bounds["overshoot"]
    both = "both " if os_max is not None and tr_max is not None else ""
    parts = [f"no proportional gain on the grid meets {both}{_limits_text(os_max, tr_max)}"]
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
    if run_sweep and not opts.no_run and len(gains) > MAX_RUN_SWEEP:
        raise UsageError(
            f"--run-sweep: at most {MAX_RUN_SWEEP} gains are run in one file, got {len(gains)}"
        )
    plant = opts.params.plant
    K = np.asarray(gains, dtype=float)
    loop = proportional_loop(plant, K)
    sweep = step_sweep(loop, step)
    on_rig, judged = limited_step_sweep(
        opts, lambda idx: ProportionalController(K[idx]), step, duration, len(K)
    )
    entries = [
        {
            "K": float(k),
            "predicted": metrics_row(sweep, i).to_dict(),
            "predicted_limited": metrics_row(on_rig, i).to_dict(),
            "measured": None,
        }
        for i, k in enumerate(K)
    ]
    design = {"law": "u = K (x_ref - x)", "sweep": K.tolist(), "step": step}
    if os_max is not None or tr_max is not None:
        design.update(
            second_order_bounds(os_max, tr_max), limits={"os_max": os_max, "tr_max": tr_max}
        )
        design["bounds"] = search_grid(K, sweep, tr_max, os_max).bounds
        design["limited"] = _answer(search_grid(K, judged, tr_max, os_max))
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
    jobs = fan_out(
        opts,
        len(K),
        rig_request(opts, LAB),
        lambda idx: ProportionalController(K[idx] if len(idx) > 1 else K[idx[0]]),
        lambda idx: reference.values,
        spec,
        instruction=CART_INSTRUCTION,
        centre=True,
    )
    ex = execute(opts, LAB, jobs, {"design": design, "reference": reference.to_dict()}, plans)
    for entry, run, outcome in zip(entries, ex.per_run, ex.outcome.rigs, strict=False):
        entry["measured"] = run or None
        entry["status"] = outcome.status
    result.record(ex)
    return result


def analyse(run: Run, options: AnalysisOptions) -> dict[str, Any]:
    """Step metrics of the cart position against the step of the design."""
    return step_analysis(run, options)


def combine(per_run: list[dict[str, Any]], run: Run) -> dict[str, Any]:
    """A sweep's gains and the means of its runs' metrics, and with limits, the gain
    intervals the runs met them in."""
    design = run.attrs.get("design") or {}
    if "sweep" not in design:
        return per_run[0]
    K = np.asarray(design["sweep"], dtype=float)
    combined: dict[str, Any] = {**mean_of_runs(per_run), "K": K.tolist()}
    limits = design.get("limits") or {}
    if limits.get("tr_max") is not None or limits.get("os_max") is not None:
        measured = {
            name: np.array(
                [m.get(name) if m.get(name) is not None else np.nan for m in per_run], dtype=float
            )
            for name in ("rise_time", "overshoot")
        }
        combined["bounds"] = search_grid(K, measured, limits["tr_max"], limits["os_max"]).bounds
    return combined


def rows(design: dict[str, Any]) -> list[MetricRow]:
    """The step metrics (a sweep prints its own table)."""
    return [] if "sweep" in design else STEP_ROWS


def figure(runs: list[Run]) -> Any:
    """The step response, predicted and measured, with the voltage."""
    from labcli.plotting import step_figure

    return step_figure(runs)


preview_figure = figure  # the step figure draws a prediction alone as well


def describe(design: dict[str, Any]) -> str:
    """The gain and the step."""
    return describe_scalars(design, ("K", "step"))


def title(design: dict[str, Any]) -> str:
    """``K = 16.2 V/m, 0.15 m step``."""
    parts = [f"K = {design['K']:g} V/m"] if isinstance(design.get("K"), int | float) else []
    if isinstance(design.get("step"), int | float):
        parts.append(f"{design['step']:g} m step")
    return ", ".join(parts)


def design_items(design: dict[str, Any]) -> list[tuple[str, str]]:
    """The design block: (name, value) lines, as the terminal and the report show them."""
    d = design
    items = []
    if "search" in d:
        s = d["search"]
        items.append(
            (
                "search",
                f"K on {s['k_range'][0]:g}..{s['k_range'][1]:g} "
                f"({s['k_range'][2]} gains), Mp <= {fmt(s['os_max'], '%')}, "
                f"tr <= {fmt(s['tr_max'], 's')}",
            )
        )
        for key, label in (
            ("rise_time", "tr limit met for K in"),
            ("overshoot", "Mp limit met for K in"),
        ):
            b = d["bounds"][key]
            lim = (d.get("limited") or {}).get("bounds", {}).get(key)
            items.append(
                (
                    label,
                    ("none" if b is None else f"[{b[0]:g}, {b[1]:g}]")
                    + " (model), "
                    + ("none" if lim is None else f"[{lim[0]:g}, {lim[1]:g}]")
                    + " (limited)",
                )
            )
    items.extend(odds_items(d))
    if d.get("zeta_min") is not None or d.get("omega_n_min") is not None:
        items.append(
            (
                "second-order bounds",
                f"zeta >= {fmt(d.get('zeta_min'))}, omega_n >= "
                f"{fmt(d.get('omega_n_min'), 'rad/s')}",
            )
        )
    if d.get("K") is not None:
        items.append(("loop", f"u = K (x_ref - x), K = {fmt(d['K'], 'V/m')}"))
        tf = d["closed_loop_tf"]
        items.append(
            (
                "closed loop",
                f"{tf['num'][0]:.4g} / (s^2 + {tf['den'][1]:.4g} s + {tf['den'][2]:.4g})",
            )
        )
        items.append(("zeta, omega_n", f"{d['zeta']:.4f}, {d['omega_n']:.4f} rad/s"))
    return items


procedure = run_step_p
