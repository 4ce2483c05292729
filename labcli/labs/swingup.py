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
from typing import Any

import numpy as np

from labcli.backends.sim import Push, Start
from labcli.controllers import BALANCE, LuenbergerObserver, SwingUpController
from labcli.errors import UsageError
from labcli.estimation import tau_for_phase_lag
from labcli.labs import balance
from labcli.labs.common import (
    Execution,
    Job,
    LabResult,
    MetricRow,
    RunOptions,
    execute,
    make_backend,
)
from labcli.labs.lqr import design_lqr, weights_from
from labcli.model import linearise, output_matrix, pendulum_energy
from labcli.params import Params
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.state_feedback import observer_gain
from labcli.storage import RunPlan

LAB = "swingup"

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
    MetricRow("catch_time_median", "median catch time", "s"),
    MetricRow("catch_time_p90", "90th percentile catch time", "s"),
    MetricRow("x_extreme", "largest |x| over all runs", "m"),
]


def swingup_metrics(
    s: dict[str, np.ndarray], balanced_for: float, status: str, last: float = 5.0
) -> dict[str, Any]:
    """Catch time, switches, cart extremes, largest |V|, balance quality, success."""
    t, mode = s["t"], s["mode"]
    if len(t) == 0:
        return {"catch_time": None, "balanced": False}
    entering = np.flatnonzero(np.diff(mode) > 0) + 1
    catch = float(t[entering[0]]) if len(entering) else None
    if mode[0] == BALANCE:
        catch = float(t[0])
    last_catch = float(t[entering[-1]]) if len(entering) else catch
    ends_balancing = bool(mode[-1] == BALANCE)
    balanced_since = last_catch if ends_balancing else None
    tail = t >= t[-1] - last
    out = {
        "catch_time": catch,
        "last_catch_time": last_catch,
        "switches": int(np.count_nonzero(np.diff(mode))),
        "x_min": float(s["x"].min()),
        "x_max": float(s["x"].max()),
        "u_max": float(np.abs(s["u"]).max()),
        "rms_x": float(np.sqrt(np.mean(s["x"][tail] ** 2))) if ends_balancing else None,
        "rms_theta": float(np.sqrt(np.mean(s["theta"][tail] ** 2))) if ends_balancing else None,
        "balanced": bool(
            status == "complete"
            and ends_balancing
            and balanced_since is not None
            and t[-1] - balanced_since >= balanced_for
        ),
    }
    return out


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
    prompt: Any = None,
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
    if monte_carlo < 0:
        raise UsageError(f"--monte-carlo: the number of runs must be positive, got {monte_carlo}")
    if monte_carlo and opts.backend != "sim":
        raise UsageError("--monte-carlo runs on the simulator only (--backend sim)")
    w = weights_from({"q1": d["q1"], "q3": d["q3"], "r": d["r"], **(weights or {})})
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
    rows = MC_ROWS if monte_carlo else ROWS
    result = LabResult(LAB, design, None, rows=rows)
    if opts.no_run:
        return result
    A, B = linearise(plant)
    C = output_matrix()
    p_obs = balance.poles_from(None, d["observer_poles"], "--observer-poles")
    L, _ = observer_gain(A, C, p_obs)

    def controller() -> SwingUpController:
        return SwingUpController(
            plant, K, LuenbergerObserver(A, B, C, L), law, vmax, threshold, release, pump
        )

    duration = opts.duration or d["duration"]
    spec = RunSpec(rate=opts.rate, duration=duration, angle_zero="hanging", velocity_tau=c)
    start = Start(pendulum="hanging", thetadot=thetadot0)
    size = d["push_size"] if push_size is None else push_size
    pushes = [Push(t, size) for t in (push or [])]
    n = monte_carlo or 1
    if monte_carlo:
        spread = mc["perturb"] if perturb is None else perturb
        if not 0 <= spread < 1:
            raise UsageError(f"--perturb: the spread lies in [0, 100) %, got {spread * 100:g} %")
        rigs = perturbed(opts.params, n, spread, mc["noise_counts"], opts.seed)
        backend = make_backend(
            opts, start, n=n, pushes=pushes, params=rigs, seeds=[opts.seed + i for i in range(n)]
        )
        design["monte_carlo"] = {
            "runs": n,
            "perturb": spread,
            "noise_counts": mc["noise_counts"],
            "perturbed": ["M", "m", "Kt", "Km", "Rm", "cart friction", "pivot damping"],
        }
        plans = [RunPlan(label=f"rig {i}", settings={"seed": opts.seed + i}) for i in range(n)]
    else:
        backend = make_backend(opts, start, pushes=pushes)
        plans = [RunPlan(label="swing-up")]
    before = (lambda: prompt(0, "let the pendulum hang still")) if prompt else None
    jobs = [Job(backend, controller(), lambda t: 0.0, spec, before=before)]

    def analyse(ex: Execution) -> tuple[dict, list[dict]]:
        per = [
            swingup_metrics(s, d["balanced_for"], r.status)
            for s, r in zip(ex.signals, ex.outcome.rigs, strict=True)
        ]
        if not monte_carlo:
            return per[0], per
        catches = np.array([m["catch_time"] for m in per if m.get("catch_time") is not None])
        ok = sum(bool(m.get("balanced")) for m in per)
        return {
            "runs": n,
            "successes": ok,
            "success_rate": ok / n,
            "catch_time_median": float(np.median(catches)) if len(catches) else None,
            "catch_time_p90": float(np.percentile(catches, 90)) if len(catches) else None,
            "catch_time_min": float(catches.min()) if len(catches) else None,
            "catch_time_max": float(catches.max()) if len(catches) else None,
            "x_extreme": float(
                max(max(abs(m["x_min"]), abs(m["x_max"])) for m in per if "x_min" in m)
            ),
        }, per

    ex, metrics = execute(
        opts,
        LAB,
        jobs,
        {"design": design},
        plans,
        analyse,
        keep=("t", "x", "theta", "u", "mode"),
        store_signals=keep_signals or not monte_carlo,
        study=bool(monte_carlo),
    )
    result.record(ex, metrics)
    return result
