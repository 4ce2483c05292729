"""Lab 6d: the self-erecting pendulum, from hanging to balanced, on the track.

The encoder zero is taken hanging, so theta = pi + measured angle, wrapped to (-pi, pi].
Velocities come from the filtered derivative s / (c s + 1) with c chosen so that its phase
lag at sqrt(g/Lp) is 5 deg. The pumping law is the course's bang-bang (``course``) or the
bounded, centred acceleration law of :class:`~labcli.controllers.SwingUpController`
(``track``); the catch is an LQR on an observer. ``monte_carlo`` runs many perturbed,
noisy virtual rigs as one batch.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from labcli import experiment
from labcli.backends import backend_class, batch_backends
from labcli.backends.base import Push
from labcli.controllers import BALANCE, LuenbergerObserver, SwingUpController
from labcli.errors import UsageError
from labcli.estimation import tau_for_phase_lag
from labcli.experiment import LabResult, RunOptions, execute, fan_out, preview, rig_request
from labcli.formatting import fmt
from labcli.labs.kit import pendulum
from labcli.labs.registry import MetricRow
from labcli.model import linearise, output_matrix, pendulum_energy
from labcli.params import Params
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.state_feedback import LqrWeights, design_lqr, observer_gain
from labcli.storage import RunPlan

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.storage import Run

LAB = "swingup"
SIGNALS = ("t", "x", "theta", "u", "mode")
HEADLINES = ("catch_time", "success_rate")
READS_IN_CHUNKS = True

ROWS = [
    MetricRow("catch_time", "time of the catch", "s"),
    MetricRow("switches", "mode switches", ""),
    MetricRow("x_min", "cart leftmost", "m"),
    MetricRow("x_max", "cart rightmost", "m"),
    MetricRow("u_max", "largest |V|", "V"),
    MetricRow("rms_x", "RMS x, last 5 s", "m"),
    MetricRow("rms_theta", "RMS theta, last 5 s", "rad"),
    MetricRow("balanced", "balanced at the end", ""),
]
MC_ROWS = [
    MetricRow("successes", "runs that caught and stayed balanced", ""),
    MetricRow("success_rate", "success rate", ""),
    MetricRow("success_rate_low", "success rate, 95 % interval from", ""),
    MetricRow("success_rate_high", "success rate, 95 % interval to", ""),
    MetricRow("catch_time_median", "median catch time", "s"),
    MetricRow("catch_time_p90", "90th percentile catch time", "s"),
    MetricRow("x_extreme", "largest |x| over all runs", "m"),
]
#: every row its tables list (the labels of its stored metrics)
METRIC_ROWS = (*ROWS, *MC_ROWS)


def swingup_metrics(
    s: dict[str, Any],
    balanced_for: float,
    status: str,
    last: float = 5.0,
    size: int | None = None,
) -> dict[str, Any]:
    """Catch time, switches, cart extremes, largest |V|, balance quality, success. The
    signals are arrays or a long run's records on disk, read ``size`` samples at a time
    (default :data:`labcli.step_long.CHUNK`: an hour's swing-up is not loaded whole)."""
    from labcli.records import first_at_or_after
    from labcli.step_long import CHUNK, chunks

    t, mode = s["t"], s["mode"]
    n = len(t)
    if n == 0:
        return {"catch_time": None, "balanced": False}
    first_in = last_in = None  # the first and last sample entering BALANCE
    switches = 0
    x_min, x_max, u_max = np.inf, -np.inf, 0.0
    before = None  # the mode of the sample before the chunk
    for a, b in chunks(n, size or CHUNK):
        m = np.asarray(mode[a:b])
        steps = np.diff(m) if before is None else np.diff(m, prepend=before)
        offset = a + 1 if before is None else a
        entering = np.flatnonzero(steps > 0)
        if len(entering):
            first_in = offset + int(entering[0]) if first_in is None else first_in
            last_in = offset + int(entering[-1])
        switches += int(np.count_nonzero(steps))
        before = m[-1]
        x = np.asarray(s["x"][a:b])
        x_min, x_max = min(x_min, float(x.min())), max(x_max, float(x.max()))
        u_max = max(u_max, float(np.abs(np.asarray(s["u"][a:b])).max()))
    t_end = float(t[n - 1])
    catch = float(t[first_in]) if first_in is not None else None
    if mode[0] == BALANCE:
        catch = float(t[0])
    last_catch = float(t[last_in]) if last_in is not None else catch
    ends_balancing = bool(before == BALANCE)
    balanced_since = last_catch if ends_balancing else None
    tail = first_at_or_after(t, t_end - last)

    def rms(name: str) -> float | None:
        return float(np.sqrt(np.mean(np.asarray(s[name][tail:n]) ** 2))) if ends_balancing else None

    return {
        "catch_time": catch,
        "last_catch_time": last_catch,
        "switches": switches,
        "x_min": x_min,
        "x_max": x_max,
        "u_max": u_max,
        "rms_x": rms("x"),
        "rms_theta": rms("theta"),
        "balanced": bool(
            status == "complete"
            and ends_balancing
            and balanced_since is not None
            and t_end - balanced_since >= balanced_for
        ),
    }


def perturbed(params: Params, n: int, spread: float, noise: float, seed: int) -> Params:
    """``n`` virtual rigs with masses, friction and motor constants scattered uniformly
    within +/- ``spread`` (a fraction) and encoder noise of ``noise`` counts RMS."""
    rng = np.random.default_rng(seed + 10_000)

    def scatter(value: float) -> np.ndarray:
        return value * rng.uniform(1 - spread, 1 + spread, n)

    plant = dataclasses.replace(
        params.plant, **{k: scatter(getattr(params.plant, k)) for k in ("M", "m", "Kt", "Km", "Rm")}
    )
    sim = dataclasses.replace(
        params.sim,
        **{
            k: scatter(getattr(params.sim, k))
            for k in (
                "cart_viscous_damping",
                "cart_coulomb_friction",
                "cart_static_friction",
                "pivot_damping",
            )
        },
        cart_noise_counts=noise,
        pendulum_noise_counts=noise,
    )
    return params.replace(plant=plant, sim=sim)


def run_swingup(
    opts: RunOptions,
    threshold: float | None = None,
    vmax: float | None = None,
    law: str | None = None,
    weights: dict[str, float | None] | None = None,
    monte_carlo: int = 0,
    perturb: float | None = None,
    keep_signals: bool = False,
    push: list[float] | None = None,
    push_size: float | None = None,
    thetadot0: float = 0.0,
) -> LabResult:
    """Design the swing-up and the catch, then run it once or as a Monte Carlo batch.

    Parameters
    ----------
    threshold
        Catch angle [rad] from upright; ``vmax`` the output limit [V].
    law
        ``track`` (default) or ``course``.
    weights
        LQR weights of the catch (default q1 = q3 = 3, r = 1).
    monte_carlo
        Number of perturbed simulator runs in one batch (0: one run).
    perturb
        Relative spread of the plant for the Monte Carlo (a fraction).
    push, push_size
        Knock the pendulum at these times [s] by this rate change [rad/s] (simulator).
    thetadot0
        Initial rate of the hanging pendulum [rad/s] (which way the first swing goes).
    """
    sheet = load_sheet(LAB)
    d, pump, mc = sheet["defaults"], sheet["pump"], sheet["monte_carlo"]
    threshold = d["threshold"] if threshold is None else threshold
    vmax = d["vmax"] if vmax is None else vmax
    law = d["law"] if law is None else law
    if law not in ("track", "course"):
        raise UsageError(f"--law: use track or course, got {law!r}")
    if not 0 < threshold < math.radians(45):
        raise UsageError(
            f"--threshold: the catch angle lies between 0 and 45 deg, got "
            f"{math.degrees(threshold):g} deg"
        )
    if not 0 < vmax <= opts.params.rig.vmax:
        raise UsageError(
            f"--vmax: the pumping voltage lies in (0, {opts.params.rig.vmax:g}] V, got {vmax:g} V"
        )
    if keep_signals and not monte_carlo:
        raise UsageError(
            "--keep-signals keeps the signals of a --monte-carlo batch (one run keeps them "
            "anyway): give --monte-carlo N too"
        )
    if not 0 <= monte_carlo <= 2000:
        raise UsageError(f"--monte-carlo: from 1 to 2000 runs (0: one run), got {monte_carlo}")
    if monte_carlo and not backend_class(opts.backend).batch:
        raise UsageError(
            "--monte-carlo runs many virtual rigs at once: use --backend "
            + " or ".join(batch_backends())
        )
    w = LqrWeights.from_values(d, weights)
    plant = opts.params.plant
    K, lqr_design = design_lqr(plant, w)
    omega0 = math.sqrt(plant.g / plant.Lp)
    c = tau_for_phase_lag(d["lag_deg"], omega0)
    release = max(d["release"], 1.5 * threshold)
    design = {
        "law": law,
        "vmax": vmax,
        "threshold": threshold,
        "release": release,
        "energy": "E = 1/2 J thetadot^2 + m g Lp (cos theta - 1)",
        "energy_hanging": float(pendulum_energy(math.pi, 0.0, plant)),
        "J": plant.pendulum_inertia,
        "velocity_filter": {
            "form": "s / (c s + 1)",
            "c": c,
            "lag_deg": d["lag_deg"],
            "at_omega": omega0,
            "discretisation": "Tustin",
        },
        "pump": dict(pump) if law == "track" else {"V": f"+/-{vmax:g} V bang-bang"},
        "catch": lqr_design,
        "K": lqr_design["K"],
        "closed_loop_poles": lqr_design["closed_loop_poles"],
    }
    if monte_carlo:
        design["monte_carlo"] = {"runs": monte_carlo}
    result = LabResult(LAB, design, None, rows=rows(design))
    A, B = linearise(plant)
    C = output_matrix()
    p_obs = pendulum.poles_from(None, d["observer_poles"], "--observer-poles")
    L, _ = observer_gain(A, C, p_obs)

    rig = opts.params.rig

    def controller() -> SwingUpController:
        return SwingUpController(
            plant,
            K,
            LuenbergerObserver(A, B, C, L),
            law,
            vmax,
            threshold,
            release,
            pump,
            x_limit=opts.params.rig.track_limit if law == "track" else None,
            coast=(rig.coast_limit, rig.braking_time, rig.braking_friction),
        )

    duration = opts.duration or d["duration"]
    spec = RunSpec(rate=opts.rate, duration=duration, velocity_tau=c)
    size = d["push_size"] if push_size is None else push_size
    pushes = tuple(Push(t, size) for t in (push or []))
    if opts.no_run:
        if not opts.prelab:
            return result
        # the pre-lab: the swing-up simulated on the ideal rig
        from labcli.limited import simulate_ideal_signals

        request = rig_request(opts, LAB, thetadot=thetadot0, pushes=pushes)
        ideal = simulate_ideal_signals(request, controller(), lambda t: 0.0, spec)
        result.preview = preview(LAB, opts, {"design": design}, {}, ideal)
        return result
    n = monte_carlo or 1
    params = opts.params
    if monte_carlo:
        spread = mc["perturb"] if perturb is None else perturb
        if not 0 <= spread < 1:
            raise UsageError(f"--perturb: the spread lies in [0, 100) %, got {spread * 100:g} %")
        params = perturbed(opts.params, n, spread, mc["noise_counts"], opts.seed)
        design["monte_carlo"] = {
            "runs": n,
            "perturb": spread,
            "noise_counts": mc["noise_counts"],
            "perturbed": ["M", "m", "Kt", "Km", "Rm", "cart friction", "pivot damping"],
        }
        plans = [RunPlan(label=f"rig {i}", settings={"seed": opts.seed + i}) for i in range(n)]
    else:
        plans = [RunPlan(label="swing-up")]
    design["balanced_for"] = d["balanced_for"]
    jobs = fan_out(
        opts,
        n,
        rig_request(opts, LAB, params=params, thetadot=thetadot0, pushes=pushes),
        lambda idx: controller(),
        lambda idx: lambda t: 0.0,
        spec,
        instruction="centre the cart and let the pendulum hang still (the encoders are "
        "zeroed there), with the amplifier on and the emergency stop at hand",
        seed=lambda i: opts.seed + i,
        # a study runs in batches, each analysed as it ends: its memory does not grow
        # with the number of runs
        batch=experiment.STUDY_BATCH if monte_carlo else None,
    )
    ex = execute(
        opts,
        LAB,
        jobs,
        {"design": design},
        plans,
        store_signals=keep_signals or not monte_carlo,
        study=bool(monte_carlo),
    )
    result.record(ex)
    failures = (result.measured or {}).get("failures") or {}
    if failures:
        result.notes.append(
            "failed runs: " + "; ".join(f"{n} {text}" for text, n in failures.items())
        )
    return result


def analyse(run: Run, options: AnalysisOptions) -> dict[str, Any]:
    """Catch, cart extremes and balance of one run (a Monte Carlo file stored without
    signals keeps the metrics it was made with)."""
    if len(run.signals.get("t", ())) == 0:
        return dict(run.metrics)
    balanced_for = (run.attrs.get("design") or {}).get("balanced_for")
    if balanced_for is None:
        balanced_for = load_sheet(LAB)["defaults"]["balanced_for"]
    m = swingup_metrics(run.signals, float(balanced_for), run.status)
    m["outcome"] = outcome(m, run.status, run.reason, float(balanced_for))
    return m


def outcome(m: dict[str, Any], status: str, reason: str | None, balanced_for: float) -> str:
    """How a swing-up ended, in words (the Monte Carlo table's ``outcome``)."""
    if m.get("balanced"):
        return "caught and balanced"
    if status != "complete":
        return f"{status}: {reason}" if reason else status
    if m.get("catch_time") is None:
        return "never caught"
    if m.get("rms_x") is None:  # not balancing at the end
        return "caught, then fell back to pumping"
    return f"balanced for less than {balanced_for:g} s at the end"


def combine(per_run: list[dict[str, Any]], run: Run) -> dict[str, Any]:
    """One run's metrics; for a Monte Carlo the successes and the catch times."""
    if "monte_carlo" not in (run.attrs.get("design") or {}) and not run.runs:
        return per_run[0]
    n = len(per_run)
    catches = np.array([m["catch_time"] for m in per_run if m.get("catch_time") is not None])
    ok = sum(bool(m.get("balanced")) for m in per_run)
    extremes = [max(abs(m["x_min"]), abs(m["x_max"])) for m in per_run if "x_min" in m]
    from labcli.robust import clopper_pearson

    # the rate of the perturbed rigs' population, not just of these: its exact interval
    low, high = clopper_pearson(ok, n) if n else (None, None)
    return {
        "runs": n,
        "successes": ok,
        "success_rate": ok / n if n else None,
        "success_rate_low": low,
        "success_rate_high": high,
        "catch_time_median": float(np.median(catches)) if len(catches) else None,
        "catch_time_p90": float(np.percentile(catches, 90)) if len(catches) else None,
        "catch_time_min": float(catches.min()) if len(catches) else None,
        "catch_time_max": float(catches.max()) if len(catches) else None,
        "x_extreme": float(max(extremes)) if extremes else None,
        "failures": _failures(per_run),
    }


def _failures(per_run: list[dict[str, Any]]) -> dict[str, int]:
    """The failed runs' outcomes and how many ended so (the |x| of a track-limit stop
    left out, so that they count together)."""
    import re

    counts: dict[str, int] = {}
    for m in per_run:
        text = m.get("outcome")
        if not text or m.get("balanced"):
            continue
        text = re.sub(r": \|x\| = [0-9.]+ m > [0-9.]+ m", "", text)
        counts[text] = counts.get(text, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def rows(design: dict[str, Any]) -> list[MetricRow]:
    """One run's catch and balance, or the Monte Carlo's success."""
    return MC_ROWS if "monte_carlo" in design else ROWS


def figure(runs: list[Run]) -> Any:
    """Angle, energy, mode, cart position and voltage."""
    from labcli.plotting import study_figure, swingup_figure

    subs = [sub for run in runs for sub in (run.runs or [run])]
    if not any("t" in sub.signals for sub in subs):
        return study_figure(runs)  # a Monte Carlo stored without its signals
    return swingup_figure(runs)


def preview_figure(runs: list[Run]) -> Any:
    """The pre-lab (Lab 6d): the swing-up simulated on the ideal rig, as its run's figure
    (angle, energy, mode, cart with the track limits, voltage), each mode switch marked."""
    from labcli.plotting import swingup_figure

    ideal = [dataclasses.replace(run, signals=run.predicted_limited) for run in runs]
    fig = swingup_figure(ideal)
    s = ideal[0].signals
    if "mode" in s and len(s["mode"]) > 1:
        switches = np.flatnonzero(np.diff(s["mode"]) != 0) + 1
        for i in switches:
            for ax in fig.axes[:5]:
                ax.axvline(s["t"][i], color="0.6", lw=0.7, ls=":")
        caught = [i for i in switches if s["mode"][i] == BALANCE]
        if caught:
            t_catch = float(s["t"][caught[0]])
            fig.axes[2].annotate(
                f" caught at {t_catch:.2f} s (ideal rig)",
                (t_catch, BALANCE),
                xytext=(4, -12),
                textcoords="offset points",
                fontsize=8,
            )
    return fig


def describe(design: dict[str, Any]) -> str:
    """The pumping law (and the size of a Monte Carlo)."""
    mc = design.get("monte_carlo")
    return f"law={design.get('law')}" + (f" monte-carlo={mc['runs']}" if mc else "")


def design_items(design: dict[str, Any]) -> list[tuple[str, str]]:
    """The design block: (name, value) lines, as the terminal and the report show them."""
    d = design
    vf = d["velocity_filter"]
    return [
        (
            "law",
            d["law"]
            + (
                f": a_max {d['pump']['a_max']:g} m/s^2, E_ref {d['pump']['energy_ref']:g} J"
                + (
                    f", velocity loop {d['pump']['k_velocity']:g} V/(m/s)"
                    if "k_velocity" in d["pump"]
                    else ""
                )
                if d["law"] == "track"
                else f": +/-{d['vmax']:g} V"
            ),
        ),
        ("energy", f"{d['energy']}; hanging {d['energy_hanging']:.4f} J"),
        (
            "velocity filter",
            f"s / (c s + 1), c = {vf['c']:.5f} s ({vf['lag_deg']:g} deg "
            f"lag at {vf['at_omega']:.3f} rad/s)",
        ),
        (
            "catch",
            f"LQR inside {fmt(d['threshold'] * 57.29578, 'deg')}, release "
            f"outside {fmt(d['release'] * 57.29578, 'deg')}; K = "
            + ", ".join(f"{k:.3f}" for k in d["K"]),
        ),
    ]


procedure = run_swingup
