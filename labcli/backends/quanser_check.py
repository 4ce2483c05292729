"""``labcli hardware check``: the bring-up check of a new rig, before its first closed loop.

In order, on the board through the same backend the labs use (its watchdog armed, its
rules kept):

1. open the board and report how the watchdog is set up;
2. the encoders: a person moves the cart toward +x and tilts the pendulum's top toward
   +x; the direction each encoder counted is compared with the sign of its conversion in
   the parameters (``rig.cart_counts_per_m``, ``rig.pendulum_counts_per_rad``);
3. the motor, only with ``pulse`` (opt-in): with the cart centred, a short pulse of a
   small voltage (at most 2 V, 50 ms by default) must move the cart toward +x, by about
   the distance the linear model predicts (``rig.motor_sign`` otherwise).

A wrong sign is named with the key to change and its corrected value; ``fixes`` holds
them for a corrected parameters file. The motor sees only 0 V outside the pulse.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labcli.errors import UsageError
from labcli.params import Params

#: the largest pulse the check gives [V], and how long it lasts by default [s]
MAX_PULSE, PULSE_DURATION = 2.0, 0.05
#: the fewest counts that show an encoder moved
MIN_COUNTS = 20
#: the smallest displacement that shows the motor moved the cart [m]
MIN_MOVE = 2e-4
RATE = 500.0


@dataclass
class EncoderCheck:
    """What one encoder did while it was moved by hand."""

    name: str
    channel: int
    key: str
    expected: int  # +1: counts up as it moves toward +x (or +theta)
    first: int
    last: int
    low: int
    high: int

    @property
    def counting(self) -> bool:
        """True if the encoder counted a clear movement."""
        return self.high - self.low >= MIN_COUNTS

    @property
    def counted(self) -> int:
        """+1 or -1: the sign of the largest excursion from the first count (0: none)."""
        up, down = self.high - self.first, self.first - self.low
        if max(up, down) < MIN_COUNTS:
            return 0
        return 1 if up >= down else -1

    @property
    def direction(self) -> str:
        """``up``, ``down`` or ``none``."""
        return {1: "up", -1: "down", 0: "none"}[self.counted]

    @property
    def direction_ok(self) -> bool | None:
        """True if it counted the way the parameters say (None: it did not move)."""
        return None if self.counted == 0 else self.counted == self.expected

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "name": self.name,
            "channel": self.channel,
            "first": self.first,
            "last": self.last,
            "min": self.low,
            "max": self.high,
            "counting": self.counting,
            "direction": self.direction,
            "expected": "up" if self.expected > 0 else "down",
            "direction_ok": self.direction_ok,
            "key": self.key,
        }


@dataclass
class CheckResult:
    """The bring-up check: each part, what is wrong, and the corrected keys."""

    board: str
    board_id: str
    watchdog: dict[str, Any]
    encoders: dict[str, EncoderCheck]
    pulse: dict[str, Any] | None = None
    centre: dict[str, Any] | None = None
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    fixes: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        """``pass`` or ``fail``."""
        return "fail" if self.problems else "pass"

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document."""
        return {
            "board": self.board,
            "board_id": self.board_id,
            "watchdog": self.watchdog,
            "encoders": {k: e.to_dict() for k, e in self.encoders.items()},
            "pulse": self.pulse,
            "centre": self.centre,
            "status": self.status,
            "problems": self.problems,
            "notes": self.notes,
            "fixes": self.fixes,
        }


def predicted_move(params: Params, volts: float, duration: float, horizon: float) -> float:
    """The cart's displacement [m] on the linear model (no friction) for ``volts`` [V]
    held ``duration`` [s], ``horizon`` [s] after the pulse starts."""
    from labcli.linear import discretise
    from labcli.model import linearise

    A, B = linearise(params.plant, pendulum=False)
    dt = 1.0 / RATE
    Phi, Gamma = discretise(A, B, dt)
    x = np.zeros(2)
    for k in range(int(round(horizon * RATE))):
        u = volts if k * dt < duration else 0.0
        x = Phi @ x + Gamma[:, 0] * u
    return float(x[0])


def check_hardware(
    params: Params,
    duration: float = 2.0,
    pulse: float | None = None,
    pulse_duration: float = PULSE_DURATION,
    board_type: str | None = None,
    board_id: str | None = None,
    ask: Callable[[str], None] | None = None,
) -> CheckResult:
    """Run the bring-up check (see the module docstring).

    Parameters
    ----------
    params
        The rig's parameters (board, wiring, conversions, signs).
    duration
        How long the encoders are watched while moved by hand [s].
    pulse
        Drive the motor with this voltage [V] (at most 2 V), or None to not drive it.
    pulse_duration
        How long the pulse lasts [s] (at most 0.2 s).
    ask
        ``ask(instruction)`` waits for the person at the rig (None: do not wait).
    """
    from labcli.backends.quanser import QuanserBackend

    if pulse is not None and not 0 < abs(pulse) <= MAX_PULSE:
        raise UsageError(f"--pulse: a check pulse lies in (0, {MAX_PULSE:g}] V, got {pulse:g} V")
    if not 0 < pulse_duration <= 0.2:
        raise UsageError(
            f"--pulse-duration: a check pulse lasts (0, 200] ms, got {pulse_duration * 1000:g} ms"
        )
    ask = ask or (lambda text: None)
    ask(
        f"during the next {duration:g} s, move the cart by hand toward +x and tilt the "
        "pendulum so that its top moves toward +x"
    )

    def session() -> Any:
        backend = QuanserBackend(
            params, pose="absent", board_type=board_type, board_id=board_id, max_lag=0.1
        )
        backend.open(RATE)
        return backend

    backend = session()
    try:
        counts, _ = _watch(backend, duration, 0.0, 0.0)
        result = CheckResult(
            backend.board_type,
            backend.board_id,
            dict(backend.watchdog_setup),
            _encoders(counts, params),
        )
        result.notes.extend(backend.notes + backend.warnings)
    finally:
        backend.close()
    for enc in result.encoders.values():
        _judge_encoder(enc, params, result)
    if pulse is not None:
        # the board is closed while the person answers (a watchdog armed through a prompt
        # expires); the pulse's session opens after it, its encoders zeroed at the centre
        ask("centre the cart on the track and keep your hands off it; the motor will move it")
        result.centre = {"method": "by hand", "at": "the encoder zero of the pulse"}
        backend = session()
        try:
            result.pulse = _pulse(backend, params, pulse, pulse_duration, result)
        finally:
            backend.close()
    return result


def _watch(
    backend: Any, seconds: float, volts: float, hold: float, limit: float | None = None
) -> tuple[np.ndarray, bool]:
    """Read both encoders for ``seconds`` [s], writing ``volts`` for the first ``hold``
    seconds and 0 V after; 0 V at once, for good, once the cart is ``limit`` [m] from the
    encoders' zero (the track limit, from where the cart was centred). Returns the counts
    and whether the limit stopped it."""
    samples = []
    per_m = backend.rig.cart_counts_per_m
    stopped = False
    for k in range(max(1, int(round(seconds * RATE)))):
        samples.append(backend.read_counts()[0].copy())
        if limit is not None and abs(samples[-1][0] / per_m) > limit:
            stopped = True
        backend.write_volts(np.array([volts if k / RATE < hold and not stopped else 0.0]))
        backend.advance()
    return np.array(samples), stopped


def _encoders(counts: np.ndarray, params: Params) -> dict[str, EncoderCheck]:
    rig = params.rig
    out = {}
    for i, (name, channel, key) in enumerate(
        (
            ("cart", rig.cart_encoder_channel, "cart_counts_per_m"),
            ("pendulum", rig.pendulum_encoder_channel, "pendulum_counts_per_rad"),
        )
    ):
        c = counts[:, i]
        out[name] = EncoderCheck(
            name,
            channel,
            f"rig.{key}",
            1 if getattr(rig, key) > 0 else -1,
            int(c[0]),
            int(c[-1]),
            int(c.min()),
            int(c.max()),
        )
    return out


def _judge_encoder(enc: EncoderCheck, params: Params, result: CheckResult) -> None:
    what = "cart" if enc.name == "cart" else "pendulum's top"
    if enc.direction_ok is None:
        result.problems.append(
            f"the {enc.name} encoder (channel {enc.channel}) counted nothing while the {what} "
            "was moved: is it connected, and did it move?"
        )
    elif not enc.direction_ok:
        value = -getattr(params.rig, enc.key.split(".")[1])
        result.fixes[enc.key] = value
        result.problems.append(
            f"the {enc.name} encoder counts {enc.direction} as the {what} moves toward +x, "
            f"the parameters say {'up' if enc.expected > 0 else 'down'}: set {enc.key} = "
            f"{value:.6g} in the parameters file"
        )


def _pulse(
    backend: Any, params: Params, volts: float, duration: float, result: CheckResult
) -> dict[str, Any]:
    """Drive ``volts`` for ``duration`` and judge the cart's move against the model."""
    rig = params.rig
    settle = 0.6
    counts = _watch(backend, settle + 0.1, 0.0, 0.0)[0][-1:]  # at rest before the pulse
    start = counts[0, 0]
    after, stopped = _watch(backend, settle, volts, duration, limit=rig.track_limit)
    if stopped:
        result.problems.append(
            f"the pulse was stopped at the {rig.track_limit:g} m track limit (the cart was "
            "not centred, or the pulse is too strong for this rig)"
        )
    per_m = rig.cart_counts_per_m
    if "rig.cart_counts_per_m" in result.fixes:  # judge with the encoder's true direction
        per_m = result.fixes["rig.cart_counts_per_m"]
    moved = float((after[-1, 0] - start) / per_m)
    predicted = predicted_move(params, volts, duration, settle)
    ratio = moved / predicted if predicted else None
    direction_ok = abs(moved) >= MIN_MOVE and np.sign(moved) == np.sign(volts)
    if abs(moved) < MIN_MOVE:
        result.problems.append(
            f"a {volts:g} V pulse of {duration * 1000:g} ms did not move the cart "
            f"({moved * 1000:.2f} mm; the model predicts {predicted * 1000:.1f} mm): is the "
            "amplifier on and the cable to the motor connected?"
        )
    elif not direction_ok:
        result.fixes["rig.motor_sign"] = -rig.motor_sign
        result.problems.append(
            f"a positive voltage moved the cart toward -x ({moved * 1000:.1f} mm for "
            f"{volts:g} V): the motor is wired backwards; set rig.motor_sign = "
            f"{-rig.motor_sign} in the parameters file"
        )
    elif ratio is not None and not 0.2 <= ratio <= 5.0:
        result.notes.append(
            f"the cart moved {ratio:.2f} times the model's prediction: check the amplifier's "
            "gain (rig.amplifier_gain) and the cart's friction"
        )
    return {
        "volts": volts,
        "duration": duration,
        "moved": moved,
        "predicted": predicted,
        "direction_ok": bool(direction_ok),
        "gain_ratio": ratio,
    }
