"""What the balancing labs (6a to 6c) share: the start, pushes, the controller with its
velocity source, fanning a set of runs out over the backend, and balance metrics."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from labcli.backends.sim import Push, Start
from labcli.controllers import Controller, LuenbergerObserver, StateFeedbackController
from labcli.errors import UsageError
from labcli.labs.common import Job, RunOptions, make_backend
from labcli.model import linearise, output_matrix
from labcli.runner import RunSpec
from labcli.signals import Reference
from labcli.state_feedback import check_poles, observer_gain, parse_poles

VELOCITY_SOURCES = ("derivative", "observer")


def poles_from(
    value: str | Sequence[str] | None,
    default: Sequence[str],
    option: str,
    allow_unstable: bool = False,
) -> np.ndarray:
    """Parse and check four poles given as text (or the sheet's default list)."""
    text = value if isinstance(value, str) else ",".join(value if value else default)
    return check_poles(parse_poles(text, option), 4, option, allow_unstable)


def start(theta0: float) -> Start:
    """Zeroed upright, released at ``theta0`` [rad] (the student's hand is never exact)."""
    if abs(theta0) >= np.radians(20):
        raise UsageError(
            f"--theta0: {np.degrees(theta0):g} deg is too far from upright to "
            "catch; use less than 20 deg"
        )
    return Start(pendulum="upright", theta=theta0)


def pushes(times: Sequence[float] | None, size: float, duration: float) -> list[Push]:
    """Taps on the pendulum at ``times`` [s], each changing its rate by ``size`` [rad/s]."""
    out = []
    for t in times or []:
        if not 0 <= t < duration:
            raise UsageError(f"--push: {t:g} s is outside the run (0 to {duration:g} s)")
        out.append(Push(t, size))
    return out


def controller(
    plant: Any, K: np.ndarray, velocity: str, observer_poles: np.ndarray | None = None
) -> StateFeedbackController:
    """State feedback on filtered derivatives or on a Luenberger observer."""
    if velocity not in VELOCITY_SOURCES:
        raise UsageError(f"--velocity: use derivative or observer, got {velocity!r}")
    if velocity == "derivative":
        return StateFeedbackController(K)
    A, B = linearise(plant)
    C = output_matrix()
    L, _ = observer_gain(A, C, observer_poles)
    return StateFeedbackController(K, LuenbergerObserver(A, B, C, L))


def fan_out(
    opts: RunOptions,
    make_controller: Callable[[], Controller],
    references: Sequence[Reference],
    spec: RunSpec,
    start_state: Start,
    push_list: Sequence[Push] = (),
    before: Callable[[int], None] | None = None,
) -> list[Job]:
    """One run per reference: one batch of rigs on the simulator, one run after another
    on hardware (each with its own ``before(i)`` prompt)."""
    if opts.backend == "sim" and len(references) > 1:
        backend = make_backend(
            opts,
            start_state,
            n=len(references),
            pushes=push_list,
            seeds=[opts.seed] * len(references),
        )

        def batch(t: float) -> np.ndarray:
            return np.array([float(r.values(t)) for r in references])

        return [Job(backend, make_controller(), batch, spec)]
    return [
        Job(
            make_backend(opts, start_state, pushes=push_list),
            make_controller(),
            ref.values,
            spec,
            offset=i,
            before=(lambda i=i: before(i)) if before is not None else None,
        )
        for i, ref in enumerate(references)
    ]


def balance_metrics(
    s: dict[str, np.ndarray], vmax: float, since: float = 0.0, last: float = 5.0
) -> dict[str, Any]:
    """Largest |x|, |theta|, |u|, time saturated, and RMS of x and theta over the last
    ``last`` seconds of the run [SI]."""
    t = s["t"]
    if len(t) == 0:
        return {}
    after = t >= since
    tail = t >= t[-1] - last
    sat = np.abs(s["u_cmd"]) > vmax if "u_cmd" in s else np.abs(s["u"]) >= vmax
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    return {
        "x_max": float(np.max(np.abs(s["x"][after]))),
        "theta_max": float(np.max(np.abs(s["theta"][after]))),
        "u_max": float(np.max(np.abs(s["u"][after]))),
        "saturated_time": float(np.sum(sat) * dt),
        "rms_x": float(np.sqrt(np.mean(s["x"][tail] ** 2))),
        "rms_theta": float(np.sqrt(np.mean(s["theta"][tail] ** 2))),
        "balanced_time": float(t[-1] - t[0] + dt),
    }


def velocity_noise(s: dict[str, np.ndarray], window: float) -> dict[str, dict[str, float]]:
    """RMS of each velocity estimate around its own moving average over ``window`` [s]."""
    t = s["t"]
    n = max(3, int(round(window / (t[1] - t[0]))) | 1)
    kernel = np.ones(n) / n

    def noise(v: np.ndarray) -> float:
        smooth = np.convolve(v, kernel, mode="same")
        core = slice(n, len(v) - n)
        return float(np.sqrt(np.mean((v[core] - smooth[core]) ** 2)))

    out = {
        "xdot": {"derivative": noise(s["xdot_est"])},
        "thetadot": {"derivative": noise(s["thetadot_est"])},
    }
    if "x_hat" in s:
        out["xdot"]["observer"] = noise(s["x_hat"][:, 1])
        out["thetadot"]["observer"] = noise(s["x_hat"][:, 3])
    return out
