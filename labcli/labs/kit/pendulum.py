"""What the balancing labs (6a to 6c) share: the release, pushes, the controller with its
velocity source, the references of a set of runs, and the balance metrics."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from labcli.backends.base import Push
from labcli.controllers import LuenbergerObserver, StateFeedbackController
from labcli.errors import UsageError
from labcli.labs.registry import MetricRow
from labcli.model import linearise, output_matrix
from labcli.state_feedback import check_poles, observer_gain, parse_poles

if TYPE_CHECKING:
    pass

#: what a person at the rig does before a balancing run
INSTRUCTION = (
    "centre the cart, hold the pendulum upright and still (the encoders are zeroed "
    "there), with the amplifier on and the emergency stop at hand"
)

BALANCE_ROWS = [
    MetricRow("x_max", "largest |x|", "m"),
    MetricRow("theta_max", "largest |theta|", "rad"),
    MetricRow("u_max", "largest |u|", "V"),
    MetricRow("rms_x", "RMS x, last 5 s", "m"),
    MetricRow("rms_theta", "RMS theta, last 5 s", "rad"),
]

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


def release(theta0: float) -> float:
    """The angle [rad] the pendulum, zeroed upright, is released at (the student's hand
    is never exact); refused beyond 20 deg."""
    if abs(theta0) >= np.radians(20):
        raise UsageError(
            f"--theta0: {np.degrees(theta0):g} deg is too far from upright to "
            "catch; use less than 20 deg"
        )
    return theta0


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


def balance_metrics(
    s: dict[str, Any], vmax: float | None, since: float = 0.0, last: float = 5.0
) -> dict[str, Any]:
    """Largest |x|, |theta|, |u|, time saturated (None without a known limit ``vmax``),
    and RMS of x and theta over the last ``last`` seconds of the run [SI]. The signals
    are arrays or a long run's records on disk, read a chunk at a time."""
    from labcli.records import first_at_or_after
    from labcli.step_long import chunks

    t = s["t"]
    n = len(t)
    if n == 0:
        return {}
    t0, t_end = float(t[0]), float(t[n - 1])
    dt = float(t[1] - t0) if n > 1 else 0.0
    after = first_at_or_after(t, since)
    tail = first_at_or_after(t, t_end - last)
    limited = "u_cmd" if "u_cmd" in s else "u"
    most = {"x": -np.inf, "theta": -np.inf, "u": -np.inf}
    at_limit = 0
    for a, b in chunks(n):
        if vmax is not None:
            v = np.abs(np.asarray(s[limited][a:b]))
            at_limit += int(np.count_nonzero(v > vmax if limited == "u_cmd" else v >= vmax))
        if b > after:
            for name in most:
                part = np.abs(np.asarray(s[name][max(a, after) : b]))
                most[name] = max(most[name], float(np.max(part)))
    rms = {
        name: float(np.sqrt(np.mean(np.asarray(s[name][tail:n]) ** 2))) for name in ("x", "theta")
    }
    return {
        "x_max": most["x"] if after < n else float("nan"),
        "theta_max": most["theta"] if after < n else float("nan"),
        "u_max": most["u"] if after < n else float("nan"),
        "saturated_time": None if vmax is None else float(at_limit * dt),
        "rms_x": rms["x"],
        "rms_theta": rms["theta"],
        "balanced_time": float(t_end - t0 + dt),
    }


def velocity_noise(s: dict[str, Any], window: float) -> dict[str, dict[str, float]]:
    """RMS of each velocity estimate around its own moving average over ``window`` [s]
    (the signals arrays, or a long run's records read a chunk at a time)."""
    from labcli.step_long import chunks

    t = s["t"]
    n = max(3, int(round(window / (t[1] - t[0]))) | 1)
    kernel = np.ones(n) / n
    h = n // 2

    def noise(v: Any, column: int | None = None) -> float:
        # over the samples a whole window away from either end, where the moving average
        # ("same") is a full window's: each chunk read with half a window either side
        m = len(v)
        total, count = 0.0, 0
        for a, b in chunks(m):
            lo, hi = max(a, n), min(b, m - n)
            if hi <= lo:
                continue
            part = np.asarray(v[lo - h : hi + h], dtype=float)
            if column is not None:
                part = part[:, column]
            smooth = np.convolve(part, kernel, mode="valid")
            total += float(np.sum((part[h : len(part) - h] - smooth) ** 2))
            count += hi - lo
        return float(np.sqrt(total / count)) if count else float("nan")

    out = {
        "xdot": {"derivative": noise(s["xdot_est"])},
        "thetadot": {"derivative": noise(s["thetadot_est"])},
    }
    if "x_hat" in s:
        out["xdot"]["observer"] = noise(s["x_hat"], 1)
        out["thetadot"]["observer"] = noise(s["x_hat"], 3)
    return out


def predict_run(
    plant: Any,
    K: np.ndarray,
    theta0: float,
    step: float,
    t_step: float,
    duration: float,
    dt: float = 1e-3,
) -> dict[str, np.ndarray]:
    """The run on the linear model, state known, no voltage limit: released at
    ``theta0`` [rad], then the cart reference steps by ``step`` [m] at ``t_step`` [s];
    u = -K (x - r e1). Returns ``t`` [s], ``x`` [m], ``theta`` [rad], ``u`` [V] and
    ``ref`` [m] (exact for a reference held over each ``dt``); of a long run
    (:func:`labcli.records.is_long`), every k-th sample and the last
    (:func:`labcli.records.stride`)."""
    from labcli.linear import expm
    from labcli.model import linearise
    from labcli.records import is_long, stride

    A, B = linearise(plant)
    n = A.shape[0]
    A_cl = A - B @ K
    # x' = A_cl x + B K e1 r: the exact discretisation of the augmented system
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A_cl
    M[:n, n] = (B @ K)[:, 0]
    E = expm(M * dt)
    Phi, Gamma = E[:n, :n], E[:n, n]
    steps = int(round(duration / dt))
    every = stride(steps) if is_long(steps) else 1
    kept = np.unique(np.append(np.arange(0, steps, every), steps - 1)) if steps else []
    t = np.asarray(kept, dtype=int) * dt
    ref = np.where(t >= t_step, step, 0.0)
    x = np.empty((len(t), n))
    state = np.array([0.0, 0.0, theta0, 0.0])
    j = 0
    for k in range(steps):
        if k:
            state = Phi @ state + Gamma * (step if (k - 1) * dt >= t_step else 0.0)
        if j < len(t) and kept[j] == k:
            x[j] = state
            j += 1
    u = -((x - np.outer(ref, np.eye(n)[0])) @ K.T)[:, 0]
    return {"t": t, "x": x[:, 0], "theta": x[:, 2], "u": u, "ref": ref}
