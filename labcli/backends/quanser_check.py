"""``labcli hardware check``: the bring-up check of a new rig, before its first closed loop.

In order, on the board through the same backend the labs use (its watchdog armed, its
rules kept):

1. open the board and report how the watchdog is set up;
2. the encoders: a person moves the cart toward +x and tilts the pendulum's top toward
   +x; the direction each encoder counted is compared with the sign of its conversion in
   the parameters (``rig.cart_counts_per_m``, ``rig.pendulum_counts_per_rad``);
3. the motor, only with ``pulse`` (opt-in): with the cart centred, short pulses of a
   small voltage (at most 2 V, 50 ms by default) must move the cart toward +x
   (``rig.motor_sign`` otherwise); pulses of two sizes both ways (+V, -V, +V/2, -V/2)
   measure the actuator's gain against the parameters' (the amplifier's gain and the
   cart's counts per metre scale the move alike): the move at each pulse's end is fitted
   as ``a V + c sign(V)``, so the cart's Coulomb friction (``c``) cancels, and ``a`` is
   compared with the simulator's on the parameters without friction.

A wrong sign is named with the key to change and its corrected value; ``fixes`` holds
them for a corrected parameters file. The motor sees only 0 V outside the pulse.
"""

from __future__ import annotations

import math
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
#: the measured over the expected actuator gain a correct rig lies within
GAIN_BAND = (0.7, 1.4)
#: how long the check's closing timing test runs [s]
TIMING_TEST = 10.0
#: a PC that acts on fewer of the test's ticks than this fails the check
TIMING_SHARE = 0.95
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
    #: what the PC achieved at the lab rate (:func:`timing_test`), None when not run
    timing: dict[str, Any] | None = None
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
            "timing": self.timing,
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
    timing: float = TIMING_TEST,
    rate: float = 1000.0,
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
    timing
        How long the closing timing test runs at ``rate`` [s] (0: not run).
    rate
        The labs' loop rate [Hz] the timing test runs at.
    """
    from labcli.backends.quanser import QuanserBackend

    if pulse is not None and not 0 < abs(pulse) <= MAX_PULSE:
        raise UsageError(f"--pulse: a check pulse lies in (0, {MAX_PULSE:g}] V, got {pulse:g} V")
    if not 0 < pulse_duration <= 0.2:
        raise UsageError(
            f"--pulse-duration: a check pulse lasts (0, 200] ms, got {pulse_duration * 1000:g} ms"
        )
    QuanserBackend.check_installed()  # before the person is asked to do anything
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
        traces: list = []
        try:
            result.pulse = _pulse(backend, params, pulse, pulse_duration, result, traces)
        finally:
            backend.close()
        if traces:  # fitted with the board closed: no watchdog waits on the search
            _judge_identified(result, traces, params, pulse_duration)
    if timing > 0:
        backend = QuanserBackend(
            params, pose="absent", board_type=board_type, board_id=board_id, max_lag=0.005
        )
        backend.open(rate)
        try:
            result.timing = timing_test(backend, timing, rate)
        finally:
            backend.close()
        if result.timing["acted_share"] < TIMING_SHARE:
            result.problems.append(
                f"the PC kept up with only {result.timing['acted_share']:.0%} of the "
                f"{rate:g} Hz ticks in {timing:g} s (worst lag "
                f"{result.timing['max_lag'] * 1000:.0f} ms): close other work, allow the "
                "real-time priority (docs/hardware.md), or run the labs at a lower --rate"
            )
    return result


def timing_test(backend: Any, seconds: float, rate: float) -> dict[str, Any]:
    """Run the loop at ``rate`` [Hz] for ``seconds`` on the open board, writing 0 V (the
    motor never moves), as a lab's loop reads and writes: what the PC achieved.

    Returns ``{rate, seconds, ticks, tick_p99, tick_max, late_ticks, stale_ticks,
    acted_share, max_lag, priority}`` (times in s): the time from a sample's read to its
    write returning, and the board's own count of how late the reads were."""
    import time

    ticks = max(1, int(round(seconds * rate)))
    spent = np.zeros(ticks)
    fresh = 0
    zero = np.zeros(1)
    for k in range(ticks):
        backend.read_counts()
        read = time.perf_counter()
        _, stale = backend.sample_age()
        fresh += not stale
        backend.write_volts(zero)
        spent[k] = time.perf_counter() - read
        backend.advance()
    report = backend.diagnostics()
    return {
        "rate": rate,
        "seconds": ticks / rate,
        "ticks": ticks,
        "tick_p99": float(np.percentile(spent, 99)),
        "tick_max": float(np.max(spent)),
        "late_ticks": int(report["late_ticks"]),
        "stale_ticks": ticks - fresh,
        "acted_share": fresh / ticks,
        "max_lag": float(report["max_lag"]),
        "priority": report["priority"],
    }


def _watch(
    backend: Any,
    seconds: float,
    volts: float,
    hold: float,
    limit: float | None = None,
    drive: list | None = None,
) -> tuple[np.ndarray, bool]:
    """Read both encoders for ``seconds`` [s] of the board's samples, writing ``volts``
    on every tick for ``hold`` seconds of the board's clock, counted from the sample
    period the first of them reached the motor in (a program held up before it, or
    between two of them, neither shortens nor stretches the pulse), and 0 V after; 0 V at
    once, for good, once the cart is ``limit`` [m] from the encoders' zero (the track
    limit, from where the cart was centred). Returns the counts and whether the limit
    stopped it; ``drive`` gets the voltage the motor had in each sample period (what the
    board was given, by when it arrived) and the period the pulse began in."""
    samples = []
    per_m = backend.rig.cart_counts_per_m
    stopped = False
    length = round(hold * RATE)
    first = backend.ticks
    began: int | None = None
    landed: list[tuple[int, float]] = []
    for _ in range(max(1, int(round(seconds * RATE)))):
        samples.append(backend.read_counts()[0].copy())
        if limit is not None and abs(samples[-1][0] / per_m) > limit:
            stopped = True
        on = volts != 0.0 and length > 0 and not stopped
        on = on and (began is None or backend.board_sample() - first < began + length)
        if backend.write_volts(np.array([volts if on else 0.0])) is not False:
            at = int(getattr(backend, "landed", backend.ticks)) - first
            if on and began is None:
                began = at
            landed.append((at, volts if on else 0.0))
        backend.advance()
    if drive is not None:
        u = np.zeros(len(samples))
        for at, v in landed:
            u[max(at, 0) :] = v
        drive.append((u, 0 if began is None else began))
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
    backend: Any,
    params: Params,
    volts: float,
    duration: float,
    result: CheckResult,
    traces: list | None = None,
) -> dict[str, Any]:
    """Drive pulses of ``volts`` and half of it both ways, each ``duration`` long: the
    first must move the cart toward +x; together they measure the actuator's gain.
    ``traces`` gets each pulse's counts, the count before it, its volts and the counts
    per metre, for :func:`identified_gain` (when all four ran and the cart moved)."""
    rig = params.rig
    settle = 0.6
    per_m = rig.cart_counts_per_m
    if "rig.cart_counts_per_m" in result.fixes:  # judge with the encoder's true direction
        per_m = result.fixes["rig.cart_counts_per_m"]
    start = _watch(backend, settle + 0.1, 0.0, 0.0)[0][-1, 0]  # at rest before the pulse
    pulses = []
    recorded = []
    for v in (volts, -volts, volts / 2, -volts / 2):
        before = start
        drive: list = []
        after, stopped = _watch(backend, settle, v, duration, limit=rig.track_limit, drive=drive)
        ((u, began),) = drive
        recorded.append((after, before, u))
        # the sample at the end of the pulse, on the board's clock (the step the last of
        # its volts drove shows one sample on)
        at_end = min(began + round(duration * RATE), len(after) - 1)
        pulses.append(
            {
                "volts": v,
                "at_end": float((after[at_end, 0] - start) / per_m),
                "moved": float((after[-1, 0] - start) / per_m),
            }
        )
        start = after[-1, 0]
        if stopped:
            result.problems.append(
                f"the pulse was stopped at the {rig.track_limit:g} m track limit (the cart "
                "was not centred, or the pulse is too strong for this rig)"
            )
            break
    moved = pulses[0]["moved"]
    predicted = predicted_move(params, volts, duration, settle)
    direction_ok = abs(moved) >= MIN_MOVE and np.sign(moved) == np.sign(volts)
    gain = None
    if abs(moved) < MIN_MOVE:
        result.problems.append(
            f"a {volts:g} V pulse of {duration * 1000:g} ms did not move the cart "
            f"({moved * 1000:.2f} mm; the model predicts {predicted * 1000:.1f} mm): is the "
            "amplifier on and the cable to the motor connected?"
        )
    else:
        if not direction_ok:
            result.fixes["rig.motor_sign"] = -rig.motor_sign
            result.problems.append(
                f"a positive voltage moved the cart toward -x ({moved * 1000:.1f} mm for "
                f"{volts:g} V): the motor is wired backwards; set rig.motor_sign = "
                f"{-rig.motor_sign} in the parameters file"
            )
        gain = _judge_gain(pulses, params, duration, result, -1.0 if not direction_ok else 1.0)
    if traces is not None and abs(moved) >= MIN_MOVE and len(recorded) == 4 and not stopped:
        traces.extend((counts, before, u, per_m) for counts, before, u in recorded)
    return {
        "volts": volts,
        "duration": duration,
        "moved": moved,
        "predicted": predicted,
        "direction_ok": bool(direction_ok),
        "gain_ratio": None if gain is None else gain["ratio"],
        "gain": gain,
        "identified": None,
        "pulses": pulses,
    }


def _judge_identified(result: CheckResult, traces: list, params: Params, duration: float) -> None:
    """``pulse.identified`` from identify's cart stage; a gain outside
    :data:`GAIN_BAND` that the first fit let pass is a problem too."""
    identified = identified_gain(traces, params, duration)
    result.pulse["identified"] = identified
    gain = result.pulse.get("gain")
    if gain is not None and gain["ok"] and not identified["ok"]:
        result.problems.append(
            f"identify's cart stage fits an actuator gain {identified['ratio']:.2f} times "
            "the parameters' to the pulses: check rig.amplifier_gain against the "
            "amplifier's gain switch"
        )


def identified_gain(
    traces: list[tuple[np.ndarray, float, np.ndarray, float]], params: Params, duration: float
) -> dict[str, Any]:
    """The actuator's gain and the wiring sign from the pulses, by identify's cart stage
    (:mod:`labcli.identification`): each pulse's voltage replayed on the simulator, the
    gain, the Coulomb and the viscous friction searched, the sign by which way replays
    better. ``traces`` are each pulse's counts, the cart count before it, the voltage
    the motor had in each sample period and the counts per metre.

    Returns ``{actuator_gain, file_actuator_gain, ratio, ok, motor_sign}``: the gain
    fitted over the file's (``ratio``, :data:`GAIN_BAND` is ``ok``) and the
    ``rig.motor_sign`` the pulses say the file should have.
    """
    from labcli.identification.fit import Replayer, search
    from labcli.identification.records import Record

    records = []
    for i, (counts, before, u, per_m) in enumerate(traces):
        x = (counts[:, 0] - before) / per_m
        records.append(
            Record(f"pulse {i + 1}", "hardware-check", "absent", RATE, u, x, np.zeros_like(x),
                   params.rig.motor_sign)
        )  # fmt: skip
    replayer = Replayer(params, records)
    costs = replayer.cost({"rig.motor_sign": np.array([1.0, -1.0])}, 2)
    sign = 1.0 if costs[0] <= costs[1] else -1.0
    fixed = {"rig.motor_sign": sign, "sim.cart_static_friction": 0.0}
    keys = ["sim.actuator_gain", "sim.cart_coulomb_friction", "sim.cart_viscous_damping"]
    found = search(replayer, keys, fixed, seed=0, maxiter=40, popsize=8)
    gain = found.values["sim.actuator_gain"]
    ratio = gain / float(params.sim.actuator_gain)
    return {
        "actuator_gain": gain,
        "file_actuator_gain": float(params.sim.actuator_gain),
        "ratio": ratio,
        "ok": bool(GAIN_BAND[0] <= ratio <= GAIN_BAND[1]),
        "motor_sign": int(sign),
    }


def expected_move_per_volt(params: Params, duration: float) -> float:
    """The cart's move [m/V] at the end of a pulse of ``duration`` [s] on the simulator
    with the parameters' actuator path (amplifier, gain, delay) and damping, without
    friction: the slope a correct rig's moves lie on."""
    import dataclasses

    from labcli.backends.sim import SimBackend

    frictionless = dataclasses.replace(
        params.sim,
        cart_coulomb_friction=0.0,
        cart_static_friction=0.0,
        cart_noise_counts=0.0,
        encoder_quantisation=False,
        end_stops=False,
    )
    sim = SimBackend(params.replace(sim=frictionless))
    sim.open(RATE)
    volts = 0.5  # small enough to stay below any amplifier limit
    for _ in range(round(duration * RATE)):
        sim.read()
        sim.write_volts(np.array([volts]))
        sim.advance()
    return float(sim.read().x[0]) / volts


def _judge_gain(
    pulses: list[dict[str, Any]],
    params: Params,
    duration: float,
    result: CheckResult,
    sign: float,
) -> dict[str, Any] | None:
    """Fit the moves at the pulses' ends as ``a V + c sign(V)`` and compare ``a`` with
    the parameters'; a ratio outside :data:`GAIN_BAND` is a problem naming the key."""
    if len(pulses) < 4:
        return None
    v = np.array([p["volts"] for p in pulses])
    d = sign * np.array([p["at_end"] for p in pulses])
    (a, c), *_ = np.linalg.lstsq(np.column_stack([v, np.sign(v)]), d, rcond=None)
    expected = expected_move_per_volt(params, duration)
    ratio = float(a / expected)
    ok = GAIN_BAND[0] <= ratio <= GAIN_BAND[1]
    rig = params.rig
    if not ok:
        factor = 2.0 ** round(math.log2(ratio)) if ratio > 0 else None
        what = (
            f"the cart moved {ratio:.2f} times as far per volt as the parameters predict "
            f"(pulses of {abs(v[0]):g} V and {abs(v[2]):g} V both ways, friction cancelled)"
        )
        if factor is not None and factor != 1 and abs(ratio / factor - 1) < 0.15:
            result.problems.append(
                f"{what}: rig.cart_counts_per_m looks off by a factor {max(factor, 1 / factor):g} "
                "(an encoder decoded in 1X or 2X, or the wrong pinion): measure it with "
                f"labcli calibrate-encoder; or rig.amplifier_gain = {rig.amplifier_gain:g} is "
                f"not the amplifier's ({rig.amplifier_gain * ratio:.2g}?)"
            )
        else:
            fix = float(f"{rig.amplifier_gain * ratio:.2g}")
            result.fixes["rig.amplifier_gain"] = fix
            result.problems.append(
                f"{what}: the amplifier's gain is not rig.amplifier_gain = "
                f"{rig.amplifier_gain:g}; set rig.amplifier_gain = {fix:g} in the parameters "
                "file (or set the amplifier's gain switch to it)"
            )
    return {
        "ratio": ratio,
        "ok": bool(ok),
        "per_volt": float(a),
        "expected_per_volt": expected,
        "friction_offset": float(c),
        "band": list(GAIN_BAND),
    }
