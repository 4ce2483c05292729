"""A stand-in for ``quanser.hardware``: Quanser's documented HIL API over the virtual IP02.

For labcli's tests only (never installed). It implements the calls labcli uses and
enforces the board's documented rules, each citing where it comes from:

- [hil.h] Quanser's C header ``hil.h`` (the comments of each function), which the Python
  binding wraps one to one;
- [qerr] the error codes of ``quanser_errors.h`` (QERR_...), as HILError.error_code;
- [q4] QUARC's generated start-up code for q4 and q8 models (``HILInitialize``), which
  sets the expiration state of every analog output and the digital outputs.

A broken rule raises HILError with the documented code (and is logged as a violation
where the real board would go on silently, e.g. closing with a live task). It also
stalls, overruns, refuses optional settings, reverses the motor or an encoder, and moves
the cart and the pendulum as a hand would, on request.

Configured with the environment variable QUANSER_STANDIN, a JSON object:

- ``pose``: "absent" (cart alone, default), "upright" or "hanging"; ``theta0`` [rad]
- ``params``: a labcli parameters file (default: the shipped ip02.toml)
- ``fail_open``: an error code to raise at HIL(...)
- ``no_expiration_state``: the board cannot set analog expiration states (591)
- ``refuse``: names of optional calls the board refuses (e.g. "set_analog_output_ranges")
- ``old_binding``: no ``HIL.INFINITE`` (missing in older releases of the binding)
- ``stall_at``, ``stall_seconds``: block that long at that sample (a stalled program)
- ``slow_from``, ``slow_seconds``: from that sample on, every read takes that long (a
  program that cannot keep up)
- ``behind_from``, ``behind_seconds``: from that sample on, each sample is read that long
  after the board took it (a program that keeps the rate but runs behind)
- ``overrun_at``: raise a buffer-overflow HILError at that sample
- ``unplug_at``: the USB cable is pulled at that sample: every call from then on raises
  -1029 (the board's own watchdog then puts the outputs to their expiration states)
- ``fail_at``: {"sample": k, "code": c}: from sample k on every call raises -c (a board
  that stops answering: 1160 disconnected, 1164 an I/O error), its outputs expired
- a NaN or an infinity written to an analog output is refused with -1360
  (QERR_ANALOG_OUTPUT_IS_NAN) and the output keeps its value
- ``fail_start``: "watchdog_start" or "task_start" is refused (NOT_SUPPORTED)
- ``clock_drift``: the board's crystal is off by this fraction (0.005: 0.5 % slow, each
  period 1.005 of the nominal; negative: fast), as every board's is by 50-100 ppm
- ``first_sample_after``: the first sample is taken this many periods after
  ``task_start`` (0, the default: at once; boards differ)
- ``freeze_cart_encoder_at``: from that sample on the cart encoder counts no more (its
  cable cut), though the cart moves; the log's ``on_stop`` is how long the cart was on
  an end stop with a voltage on the motor [s], ``touching`` how long at all (the coast
  after the close too)
- ``reverse_motor``: the motor is wired backwards (a positive voltage moves toward -x)
- ``reverse_cart_encoder``, ``reverse_pendulum_encoder``: that encoder counts backwards
- ``start_x``: where the cart really is when the board opens [m from the track's centre]
  (the encoder's zero is taken there, as on a rig nobody centred)
- ``amplifier_gain``: the amplifier's true gain (default: the parameters file's; a
  VoltPAQ-X2 is often set to 3)
- ``cart_counts_scale``: the cart encoder gives this many times the counts per metre the
  file says (0.25: decoded in 1X where the file expects 4X)
- ``enable_channel``: the amplifier's enable line is wired to this digital output: the
  motor gets no voltage unless that line is high
- ``coast``: after the board closes, the cart runs on at the outputs' last voltage for
  this long [s] (default 1.5), so that an end-stop hit after a stop shows in the log
- ``hand``: {"cart": m, "pendulum": rad} moves them by hand from 0.3 s to 1.3 s after
  the board opens (sample time); the old form {"channel": ..., "distance": ...} too;
  ``hand_sessions``: the sessions of this process it does so in (0 the first open;
  default every one: a calibration's trials)
- ``log``: a file where a JSON report of the session is written at close (and appended,
  one line per session, to the file of that name with ``.all`` added)
- ``marks``: a folder where the stand-in leaves a file as it reaches a phase ("opening"
  as the task is created, "sampling" after the 100th sample, "closing"), so that a test
  acts on a sign, not a time; ``open_delay`` / ``close_delay`` [s] hold it in that phase
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

# [qerr] the codes of the errors labcli can meet
CARD_NOT_FOUND = 1  # the stand-in's own: any code the test asks for is raised at open
BUFFER_OVERFLOW = 111  # QERR_BUFFER_OVERFLOW
ANALOG_EXPIRATION_NOT_SUPPORTED = 591
ANALOG_EXPIRATION_MUST_BE_ZERO = 601
ANALOG_EXPIRATIONS_NOT_CONFIGURED = 604
DIGITAL_EXPIRATIONS_NOT_CONFIGURED = 605
Q8_SERIES_EXPIRATIONS_NOT_CONFIGURED = 614
WATCHDOG_EXPIRED = 1100  # the stand-in's code for a write refused after expiry
INVALID_BUFFER = 4  # the stand-in's code for a buffer of the wrong dtype
NOT_SUPPORTED = 1101  # the stand-in's code for an optional call a board refuses
INVALID_ARGUMENT = 1102  # the stand-in's code for an out-of-range argument
SAMPLING_TOO_FAST = 1103  # the stand-in's code for a clock beyond the board's update rate
EXPIRATION_MUST_BE_TRISTATE = 1104  # the stand-in's code: a Q8-series digital state
DEVICE_DISCONNECTED = 1029  # a USB board whose cable was pulled (the issue's -1029)
ANALOG_OUTPUT_IS_NAN = 1360  # QERR_ANALOG_OUTPUT_IS_NAN: the output keeps its value

ERRORS = {
    CARD_NOT_FOUND: "the board could not be found: no such card type or identifier",
    BUFFER_OVERFLOW: "the task buffer overflowed: samples were lost because the program "
    "fell behind",
    ANALOG_EXPIRATION_NOT_SUPPORTED: "the board does not support analog expiration states",
    ANALOG_EXPIRATION_MUST_BE_ZERO: "the analog expiration state must be zero",
    ANALOG_EXPIRATIONS_NOT_CONFIGURED: "the analog output expiration states are not configured",
    DIGITAL_EXPIRATIONS_NOT_CONFIGURED: "the digital output expiration states are not configured",
    Q8_SERIES_EXPIRATIONS_NOT_CONFIGURED: "all analog and digital outputs of a Q8-series "
    "board must be configured to reset on expiry",
    WATCHDOG_EXPIRED: "the watchdog expired: the hardware is protected until watchdog_clear",
    INVALID_BUFFER: "invalid buffer: wrong data type",
    NOT_SUPPORTED: "this board does not support that operation",
    INVALID_ARGUMENT: "an argument is out of range",
    SAMPLING_TOO_FAST: "the sampling frequency is too high for the board's update rate",
    EXPIRATION_MUST_BE_TRISTATE: "the digital expiration state of a Q8-series board must be "
    "tristate",
    DEVICE_DISCONNECTED: "the device is no longer connected",
    ANALOG_OUTPUT_IS_NAN: "an analog output value is not a number",
    108: "the board could not be found",
    109: "the board is in use by another process",
    599: "the watchdog has expired and must be cleared",
    1073: "the board is already open",
    1160: "the device has been disconnected",
    1164: "an input/output error occurred on the device",
}

# boards the stand-in plays: analog outputs, digital outputs, Q8 series [q4]; [sdk] each
# board's page of Quanser's HIL SDK documentation
BOARDS = {
    "q2_usb": (2, 8, False),
    "q4": (4, 16, False),
    "q8": (8, 32, True),
    "q8_usb": (8, 8, True),
    "qpid": (8, 56, False),
    "qpid_e": (8, 56, False),
}
#: [sdk] Q8-USB: "HARDWARE_CLOCK_0 may be used to generate timebases up to 1 kHz when the
#: normal update rate is selected in the board-specific options, or up to 8 kHz when the
#: fast update rate is selected"
NORMAL_RATE = {"q8_usb": 1000.0}


class HILError(Exception):
    """HIL error with a numeric code, as Quanser's: [hil.h] every function returns a
    negative error code (-QERR_...), and the binding raises it as it is."""

    def __init__(self, error_code: int) -> None:
        super().__init__(-abs(error_code))
        self.error_code = -abs(error_code)

    def get_error_message(self) -> str:
        return ERRORS.get(abs(self.error_code), f"HIL error {self.error_code}")


class Clock:
    HARDWARE_CLOCK_0 = 0
    SYSTEM_CLOCK_1 = -1


class DigitalState:
    LOW = 0
    HIGH = 1
    TRISTATE = 2
    NO_CHANGE = 3


class EncoderQuadratureMode:
    NONE = 0
    X1 = 1
    X2 = 2
    X4 = 4


def _config() -> dict:
    return json.loads(os.environ.get("QUANSER_STANDIN", "{}"))


def _mark(cfg: dict, phase: str) -> None:
    """Leave a sign that the session reached ``phase``, then hold there if asked."""
    if cfg.get("marks"):
        with open(os.path.join(cfg["marks"], phase), "w") as f:
            f.write(str(time.time()))
    delay = cfg.get({"opening": "open_delay", "closing": "close_delay"}.get(phase, ""))
    if delay:
        time.sleep(float(delay))


def _hand_path(distance: float, start: float = 0.3, move: float = 1.0):
    def path(t: float) -> float:
        s = min(max((t - start) / move, 0.0), 1.0)
        return distance * (10 * s**3 - 15 * s**4 + 6 * s**5)

    return path


#: the boards opened by this process so far
_SESSIONS = 0
#: where the cart really was when the last session closed [m]: a cart stays where it
#: was left, for the next session of the same process
_CART_AT: float | None = None


class _HILMeta(type):
    """``HIL.INFINITE`` exists unless the configuration asks for an older binding."""

    def __getattr__(cls, name: str):
        if name == "INFINITE" and not _config().get("old_binding"):
            return 0x7FFFFFFF  # [hil.h] INFINITE samples: 0x7fffffff
        raise AttributeError(name)


#: cards open in this process (a test asks whether a board session is under way)
OPEN_CARDS = 0


class HIL(metaclass=_HILMeta):
    def __init__(self, card_type: str, card_identifier: str) -> None:
        cfg = self.cfg = _config()
        if cfg.get("fail_open") is not None:
            raise HILError(int(cfg["fail_open"]))
        from labcli.backends.sim import SimBackend, Start
        from labcli.params import load_params

        self.card_type, self.card_identifier = card_type, card_identifier
        if card_type not in BOARDS:  # [hil.h] hil_open: no driver for that card type
            raise HILError(CARD_NOT_FOUND)
        self.analog_outputs, self.digital_outputs, self.q8 = BOARDS[card_type]
        params = load_params(cfg.get("params"))
        global _SESSIONS
        session, _SESSIONS = _SESSIONS, _SESSIONS + 1
        hand = cfg.get("hand") or {}
        if cfg.get("hand_sessions") is not None and session not in cfg["hand_sessions"]:
            hand = {}
        if "channel" in hand:  # the older form
            hand = {hand["channel"]: hand["distance"]}
        self.pendulum_hand = _hand_path(float(hand["pendulum"])) if "pendulum" in hand else None
        pose = cfg.get("pose", "absent")
        self.sim = SimBackend(
            params,
            start=Start(
                # a cart stays where the last session left it, unless a person's hand
                # readies this one (it starts where they put it)
                x=float(cfg.get("start_x", 0.0)) if _CART_AT is None or hand else _CART_AT,
                pendulum=pose,
                theta=cfg.get("theta0", 0.0),
            ),
        )
        self.sim.open(1000.0)
        # a hand that moves the cart, then lets go of it (the motor can move it after)
        self.cart_hand = _hand_path(float(hand["cart"])) if "cart" in hand else None
        self.hand_end = 1.3
        self.rig = params.rig
        self.half_track = params.plant.half_track
        self.amplifier_gain = float(cfg.get("amplifier_gain", params.rig.amplifier_gain))
        self.enable_channel = cfg.get("enable_channel")
        self.digital: dict[int, int] = {}  # the digital outputs' states
        self.digital_outputs_set: set[int] = set()
        self.card_options = ""
        self.enabled_writes = 0  # voltages written while the amplifier was enabled
        self.start_x = float(self.sim.state[0, 0])  # where the cart really was at the open
        self.max_abs_x = abs(self.start_x)  # the farthest it really went from the centre [m]
        self.end_stop_at: float | None = None  # the board's time it first hit an end stop
        self.coast_max_abs_x = 0.0
        # the pendulum encoder as wired: the rig's sign (it counts down as theta grows)
        self.counts_per_rad = np.sign(params.rig.pendulum_counts_per_rad) * (
            params.plant.nominal_counts_per_rad
        )
        self.offsets = np.zeros(2)
        self.signs = np.array(
            [
                (-1.0 if cfg.get("reverse_cart_encoder") else 1.0)
                * float(cfg.get("cart_counts_scale", 1.0)),
                -1.0 if cfg.get("reverse_pendulum_encoder") else 1.0,
            ]
        )
        self.zeroed = False
        self.volts = 0.0
        self.writes: list[float] = []
        self.violations: list[str] = []
        self.calls: list[str] = []
        self.task = None
        self.watchdog: dict | None = None
        self.analog_expiration: dict[int, float] = {}
        self.digital_expiration: dict[int, int] = {}
        self.expired = False
        self.refused = False  # an access was refused since the expiry
        self.ever_expired = False
        self.reloads = 0
        self.closed = False
        self.samples = 0
        self.max_lag = 0.0
        self.lags: list[float] = []
        self.last_due = 0.0
        self.max_acted_age = 0.0
        self.acted_ages: list[float] = []
        self.pending: list[tuple[float, float]] = []  # (arrival [s], motor volts) to come
        self.frozen_count: float | None = None  # the cart encoder's count once frozen
        self.on_stop = 0.0  # how long the cart was on an end stop, the motor pushing [s]
        self.touching = 0.0  # how long the cart was on an end stop at all [s]
        global OPEN_CARDS
        OPEN_CARDS += 1

    # -- checks -------------------------------------------------------------------------

    def _unplugged(self) -> None:
        if self.cfg.get("unplug_at") is not None and self.samples >= int(self.cfg["unplug_at"]):
            self._expire_outputs()
            raise HILError(DEVICE_DISCONNECTED)
        fail = self.cfg.get("fail_at")
        if fail is not None and self.samples >= int(fail["sample"]):
            self._expire_outputs()  # a board that stops answering: its watchdog acts
            raise HILError(int(fail["code"]))

    def _expire_outputs(self, at: float | None = None) -> None:
        """The outputs go to their expiration states, by the board's own hand (at the
        moment ``at`` the watchdog ran out, on the PC's clock)."""
        self.volts = self.analog_expiration.get(int(self.rig.motor_output_channel), 0.0)
        for line, state in self.digital_expiration.items():
            self.digital[line] = state
        self._apply(at)

    def _amplifier_on(self) -> bool:
        """Whether the amplifier passes a voltage: always, unless its enable line is wired
        (then only while that line is driven high)."""
        if self.enable_channel is None:
            return True
        return self.digital.get(int(self.enable_channel)) == DigitalState.HIGH

    def _apply(self, at: float | None = None) -> None:
        """The motor's voltage: the analog output through the amplifier as it really is.

        Once the board's clock runs, a voltage reaches the motor when it is written, on
        the wall clock, as a real converter's does: it drives the steps of the rig from the
        sample period it arrived in (before half of it) on. A program held up between a
        sample and its write moves the motor that much later, and a pulse timed by the
        program's writes is as long as the program made it."""
        sign = -1.0 if self.cfg.get("reverse_motor") else 1.0
        on = self._amplifier_on()
        motor = sign * self.volts * self.amplifier_gain if on else 0.0
        if self.task is not None and self.task.get("started") and self.samples > 0:
            self.pending.append((time.perf_counter() if at is None else at, motor))
        else:
            self._drive_until(None)  # in order: what came before, then this
            self.sim.write_volts(np.array([motor]))

    def _drive_until(self, moment: float | None) -> None:
        """The motor gets every voltage written before ``moment`` (None: all of them)."""
        while self.pending and (moment is None or self.pending[0][0] <= moment):
            self.sim.write_volts(np.array([self.pending.pop(0)[1]]))

    def _call(self, name: str) -> None:
        self.calls.append(name)
        self._unplugged()
        if self.closed:
            self.violations.append(f"{name} after close")
        if name in self.cfg.get("refuse", []):
            raise HILError(NOT_SUPPORTED)

    def _check(self, buffer: np.ndarray, dtype: type, what: str) -> None:
        if not isinstance(buffer, np.ndarray) or buffer.dtype != dtype:
            self.violations.append(f"{what} must be a numpy {dtype.__name__} array")
            raise HILError(INVALID_BUFFER)

    def _watchdog_tick(self) -> None:
        """The board's watchdog timer runs on its own: past its timeout without a reload
        it expires, and the outputs go to their expiration states."""
        w = self.watchdog
        if w is not None and not self.expired and time.perf_counter() - w["last"] > w["timeout"]:
            self.expired = self.ever_expired = True
            self._expire_outputs(w["last"] + w["timeout"])

    def watchdog_is_expired(self) -> bool:
        self._watchdog_tick()
        return self.expired

    def _hand(self) -> None:
        if self.cart_hand is None:
            return
        t, dt = self.sim.time, self.sim.dt
        if t <= self.hand_end + dt:
            state = self.sim.state
            state[:, 0] = self.start_x + self.cart_hand(t)
            state[:, 1] = (
                0.0 if t > self.hand_end else (self.cart_hand(t) - self.cart_hand(t - dt)) / dt
            )

    def _protected(self, name: str) -> None:
        self._watchdog_tick()
        # [hil.h] hil_watchdog_clear: "When the watchdog timer expires, it prevents further
        # access to the hardware after setting the outputs to the configured expiration
        # states ... the hil_watchdog_clear function must be called"
        if self.expired:
            if self.refused:  # the program was told once: touching it again is its mistake
                self.violations.append(f"{name} while the watchdog had expired")
            self.refused = True
            raise HILError(WATCHDOG_EXPIRED)

    def _raw_counts(self) -> np.ndarray:
        counts = self.sim.read_counts()[0].astype(float)
        if self.pendulum_hand is not None:
            counts[1] += self.pendulum_hand(self.sim.time) * self.counts_per_rad
        frozen = self.cfg.get("freeze_cart_encoder_at")
        if frozen is not None and self.samples >= int(frozen):
            if self.frozen_count is None:
                self.frozen_count = counts[0]
            counts[0] = self.frozen_count  # its cable cut: it counts no more
        return counts * self.signs

    # -- configuration ------------------------------------------------------------------

    def set_encoder_quadrature_mode(self, channels, num_channels, modes) -> None:
        self._call("set_encoder_quadrature_mode")
        self._check(channels, np.uint32, "channels")
        if any(int(m) != EncoderQuadratureMode.X4 for m in modes[:num_channels]):
            self.violations.append("the IP02's encoders are decoded in 4X quadrature")

    def set_analog_output_ranges(self, channels, num_channels, minimums, maximums) -> None:
        self._call("set_analog_output_ranges")
        self._check(channels, np.uint32, "channels")
        self._check(minimums, np.float64, "minimums")
        self._check(maximums, np.float64, "maximums")

    # -- immediate I/O ------------------------------------------------------------------

    def set_encoder_counts(self, channels, num_channels, buffer) -> None:
        self._call("set_encoder_counts")
        self._check(channels, np.uint32, "channels")
        self._check(buffer, np.int32, "encoder counts")
        raw = self._raw_counts()
        for ch, value in zip(channels[:num_channels], buffer[:num_channels], strict=True):
            self.offsets[int(ch)] = raw[int(ch)] - value
        if list(buffer[:num_channels]) == [0] * num_channels and num_channels == 2:
            self.zeroed = True

    def read_encoder(self, channels, num_channels, buffer) -> None:
        self._call("read_encoder")
        self._check(channels, np.uint32, "channels")
        self._check(buffer, np.int32, "encoder counts")
        self._protected("read_encoder")
        counts = self._raw_counts() - self.offsets
        for i, ch in enumerate(channels[:num_channels]):
            buffer[i] = int(counts[int(ch)])

    def write_analog(self, channels, num_channels, buffer) -> None:
        arrived = time.perf_counter()  # when the voltage reached the board
        self._unplugged()
        self._check(channels, np.uint32, "channels")
        self._check(buffer, np.float64, "analog buffer")
        self._protected("write_analog")
        volts = float(buffer[0])
        if not math.isfinite(volts):
            # [qerr] QERR_ANALOG_OUTPUT_IS_NAN: refused, the output keeps its last value
            self.violations.append(f"{volts} written to an analog output")
            raise HILError(ANALOG_OUTPUT_IS_NAN)
        if abs(volts) > 10.0:  # [q4] the converters' range is +/-10 V
            self.violations.append(f"{volts:g} V asked of a +/-10 V converter")
        self.volts = volts
        self.writes.append(volts)
        if self.task is not None and self.task.get("started") and self.samples and volts != 0.0:
            # how old the newest sample read was when this voltage went out: what the
            # motor was driven on (the board's clock is the judge); 0 V is the state the
            # watchdog itself puts the motor in, a stop (the teardown's), not an action
            age = arrived - self.last_due
            self.acted_ages.append(age)
            self.max_acted_age = max(self.max_acted_age, age)
        if self._amplifier_on():
            self.enabled_writes += 1
        self._apply()

    def set_digital_directions(
        self, input_channels, num_input_channels, output_channels, num_output_channels
    ) -> None:
        self._call("set_digital_directions")
        self._check(input_channels, np.uint32, "input channels")
        self._check(output_channels, np.uint32, "output channels")
        for ch in output_channels[:num_output_channels]:
            if not 0 <= int(ch) < self.digital_outputs:
                raise HILError(INVALID_ARGUMENT)
            self.digital_outputs_set.add(int(ch))

    def write_digital(self, channels, num_channels, buffer) -> None:
        self._call("write_digital")
        self._check(channels, np.uint32, "channels")
        self._check(buffer, np.int8, "digital buffer")
        self._protected("write_digital")
        for ch, value in zip(channels[:num_channels], buffer[:num_channels], strict=True):
            if not 0 <= int(ch) < self.digital_outputs:
                raise HILError(INVALID_ARGUMENT)
            self.digital[int(ch)] = DigitalState.HIGH if int(value) else DigitalState.LOW
        self._apply()

    def set_card_specific_options(self, options, max_length) -> None:
        """[hil.h] hil_set_card_specific_options(card, options, options_size)."""
        self._call("set_card_specific_options")
        if not isinstance(options, str) or int(max_length) <= len(options):
            raise HILError(INVALID_ARGUMENT)
        self.card_options = options

    # -- hardware-timed task ------------------------------------------------------------

    def task_create_encoder_reader(self, samples_in_buffer, channels, num_channels):
        self._call("task_create_encoder_reader")
        _mark(self.cfg, "opening")  # the board is open, its clock not yet set up
        self._check(channels, np.uint32, "channels")
        if not 0 < int(samples_in_buffer) < 2**32:
            raise HILError(INVALID_ARGUMENT)
        self.task = {
            "buffer": int(samples_in_buffer),
            "channels": channels.copy(),
            "started": False,
        }
        return self.task

    def task_start(self, task, clock, frequency, num_samples) -> None:
        self._call("task_start")
        if self.cfg.get("fail_start") == "task_start":
            raise HILError(NOT_SUPPORTED)
        # [hil.h] hil_task_start(t_task, t_clock, t_double frequency, t_uint32 num_samples):
        # the count of samples is unsigned (INFINITE is 0x7fffffff)
        if not 0 < int(num_samples) < 2**32:
            raise HILError(INVALID_ARGUMENT)
        if not self.zeroed:
            self.violations.append("the task started before the encoders were zeroed")
        normal = NORMAL_RATE.get(self.card_type)
        if (
            normal is not None
            and frequency > normal
            and "update_rate=fast" not in self.card_options
        ):
            raise HILError(SAMPLING_TOO_FAST)
        # [hil.h] a hardware-timed task samples from task_start on, whether or not the
        # program reads; a read returns the oldest unread samples
        # the board's own clock: its period is off by its crystal's error, and its first
        # sample comes when the board takes it, not when the program asks
        drift = float(self.cfg.get("clock_drift", 0.0))
        task.update(
            started=True,
            period=(1.0 + drift) / frequency,
            t0=time.perf_counter()
            + float(self.cfg.get("first_sample_after", 0)) * (1.0 + drift) / frequency,
        )
        self.sim.dt = 1.0 / frequency
        self.sim.substeps = max(1, int(np.ceil(self.sim.dt / 1e-3 - 1e-9)))

    def task_read_encoder(self, task, num_samples, buffer) -> int:
        self._unplugged()
        self._check(buffer, np.int32, "encoder counts")
        self._protected("task_read_encoder")
        cfg = self.cfg
        k = self.samples
        if k > 0:
            # the step from sample k-1 to k, driven by what reached the motor by the middle
            # of that period (every write of the program so far is known: it is here)
            self._drive_until(task["t0"] + (k - 0.5) * task["period"])
            self.sim.advance()
            self._hand()
            self._watch_track(time.perf_counter())
        if cfg.get("overrun_at") == k:
            raise HILError(BUFFER_OVERFLOW)
        if cfg.get("stall_at") == k:
            time.sleep(float(cfg.get("stall_seconds", 0.3)))
        if cfg.get("slow_from") is not None and k >= int(cfg["slow_from"]):
            time.sleep(float(cfg.get("slow_seconds", 0.002)))
        self._protected("task_read_encoder")  # a stall long enough expires the watchdog
        due = task["t0"] + k * task["period"]
        if cfg.get("behind_from") is not None and k >= int(cfg["behind_from"]):
            # a program that keeps the rate but runs this far behind the board (a busy
            # PC that deschedules it): each sample read that much after it was taken
            behind = due + float(cfg.get("behind_seconds", 0.01))
            if time.perf_counter() < behind:
                time.sleep(behind - time.perf_counter())
        now = time.perf_counter()
        # [hil.h] hil_task_set_buffer_overflow_mode: by default the next read after the
        # buffer overflows returns QERR_BUFFER_OVERFLOW
        if (now - due) / task["period"] > task["buffer"]:
            raise HILError(BUFFER_OVERFLOW)
        if now < due:
            time.sleep(due - now)
        lag = time.perf_counter() - due
        self.max_lag = max(self.max_lag, lag)
        self.lags.append(lag)
        self.last_due = due  # when the sample now read was taken, on the board's clock
        self.samples += 1
        if self.samples == 100:
            _mark(cfg, "sampling")
        counts = self._raw_counts() - self.offsets
        for i, ch in enumerate(task["channels"]):
            buffer[i] = int(counts[int(ch)])
        return 1

    def task_stop(self, task) -> None:
        self._call("task_stop")
        self._protected("task_stop")  # [hil.h] no access until hil_watchdog_clear
        task["started"] = False

    def task_delete(self, task) -> None:
        self._call("task_delete")
        self._protected("task_delete")
        self.task = None

    def task_stop_all(self) -> None:
        """[hil.h] hil_task_stop_all: stops every task of the board."""
        self._call("task_stop_all")
        self._protected("task_stop_all")
        if self.task is not None:
            self.task["started"] = False

    def task_delete_all(self) -> None:
        """[hil.h] hil_task_delete_all: deletes every task of the board."""
        self._call("task_delete_all")
        self._protected("task_delete_all")
        self.task = None

    # -- watchdog -----------------------------------------------------------------------

    def watchdog_set_analog_expiration_state(self, channels, num_channels, buffer) -> None:
        self._call("watchdog_set_analog_expiration_state")
        self._check(channels, np.uint32, "channels")
        self._check(buffer, np.float64, "expiration state")
        if self.cfg.get("no_expiration_state"):
            raise HILError(ANALOG_EXPIRATION_NOT_SUPPORTED)
        for ch, volts in zip(channels[:num_channels], buffer[:num_channels], strict=True):
            # [hil.h] "The Q8-series cards may be configured to reset the analog outputs
            # to 0V"
            if self.q8 and float(volts) != 0.0:
                raise HILError(ANALOG_EXPIRATION_MUST_BE_ZERO)
            self.analog_expiration[int(ch)] = float(volts)

    def watchdog_set_digital_expiration_state(self, channels, num_channels, states) -> None:
        self._call("watchdog_set_digital_expiration_state")
        self._check(channels, np.uint32, "channels")
        for ch, state in zip(channels[:num_channels], states[:num_channels], strict=True):
            # [hil.h] on a Q8-series card "the digital outputs must also be configured to
            # go tristate"
            if self.q8 and int(state) != DigitalState.TRISTATE:
                raise HILError(EXPIRATION_MUST_BE_TRISTATE)
            self.digital_expiration[int(ch)] = int(state)

    def watchdog_start(self, timeout) -> None:
        self._call("watchdog_start")
        if self.cfg.get("fail_start") == "watchdog_start":
            raise HILError(NOT_SUPPORTED)
        # [hil.h] hil_watchdog_start: "It should only be called after the expiration
        # states have been configured"; [q4] QUARC sets all analog outputs' states
        missing = set(range(self.analog_outputs)) - set(self.analog_expiration)
        if missing:
            self.violations.append(f"watchdog started without expiration states {missing}")
            raise HILError(
                Q8_SERIES_EXPIRATIONS_NOT_CONFIGURED
                if self.q8
                else ANALOG_EXPIRATIONS_NOT_CONFIGURED
            )
        # [hil.h] "In this case, the digital outputs must also be configured to go tristate"
        if self.q8 and set(range(self.digital_outputs)) - set(self.digital_expiration):
            raise HILError(DIGITAL_EXPIRATIONS_NOT_CONFIGURED)
        self.watchdog = {"timeout": float(timeout), "last": time.perf_counter()}

    def watchdog_reload(self) -> bool:
        self._unplugged()
        if self.watchdog is None:
            self.violations.append("watchdog reloaded before it was started")
            return True
        self._watchdog_tick()
        if self.expired:
            return False  # [hil.h] "Returns 0 if the watchdog timer had expired"
        now = time.perf_counter()
        self.watchdog["last"] = now
        self.reloads += 1
        return True

    def watchdog_stop(self) -> None:
        self._call("watchdog_stop")
        self.watchdog = None

    def watchdog_clear(self) -> None:
        self._call("watchdog_clear")
        self.expired = self.refused = False

    def _watch_track(self, now: float) -> None:
        x = abs(float(self.sim.state[0, 0]))
        if x >= self.half_track - 1e-6:
            self.touching += self.sim.dt  # on the stop, after the board closed too
            if self.volts != 0.0:
                self.on_stop += self.sim.dt  # pinned on the stop by the motor
        self.max_abs_x = max(self.max_abs_x, x)
        if x >= self.half_track - 1e-9 and self.end_stop_at is None:
            self.end_stop_at = self.sim.time

    def _coast(self) -> None:
        """The cart runs on after the program let go, at the outputs' last voltage (the
        board keeps it; a closed board's are 0 V)."""
        self._drive_until(None)
        steps = int(float(self.cfg.get("coast", 1.5)) / self.sim.dt)
        for _ in range(steps):
            self.sim.advance()
            self._watch_track(0.0)
            self.coast_max_abs_x = max(self.coast_max_abs_x, abs(float(self.sim.state[0, 0])))

    def close(self) -> None:
        global _CART_AT, OPEN_CARDS
        if not self.closed:
            OPEN_CARDS -= 1
        _mark(self.cfg, "closing")
        self._coast()
        _CART_AT = float(self.sim.state[0, 0])
        unplugged = self.cfg.get("unplug_at") is not None and self.samples >= int(
            self.cfg["unplug_at"]
        )
        if unplugged:  # a board that is gone: nothing of it can be set in order any more
            self.task = self.watchdog = None
            self.expired = False
        if self.volts != 0.0:
            self.violations.append("the board was closed with a non-zero output")
        if self.task is not None:
            self.violations.append("the board was closed with a task still alive")
        if self.watchdog is not None:
            self.violations.append("the board was closed with the watchdog running")
        if self.expired:
            self.violations.append("the board was closed with the watchdog expired, not cleared")
        self.closed = True
        if self.cfg.get("log"):
            report = {
                "violations": self.violations,
                "zeroed": self.zeroed,
                "expired": self.ever_expired,
                "reloads": self.reloads,
                "samples": self.samples,
                "last_volts": self.volts,
                "writes": len(self.writes),
                "max_abs_volts": max((abs(v) for v in self.writes), default=0.0),
                "card": [self.card_type, self.card_identifier],
                "unplugged": unplugged,
                "calls": self.calls,
                "analog_expiration": {str(k): v for k, v in self.analog_expiration.items()},
                "digital_expiration": {str(k): v for k, v in self.digital_expiration.items()},
                "max_lag": self.max_lag if math.isfinite(self.max_lag) else None,
                "lags": self.lags[:20_000],
                "max_acted_age": self.max_acted_age,
                "start_x": self.start_x,
                "max_abs_x": self.max_abs_x,
                "coast_max_abs_x": self.coast_max_abs_x,
                "end_stop_hit": self.end_stop_at is not None,
                "end_stop_at": self.end_stop_at,
                "on_stop": self.on_stop,
                "touching": self.touching,
                "rest_x": float(self.sim.state[0, 0]),
                "enabled_writes": self.enabled_writes,
                "digital": {str(k): v for k, v in self.digital.items()},
                "card_options": self.card_options,
                "acted_ages": self.acted_ages[:100_000],
            }
            with open(self.cfg["log"], "w") as f:
                json.dump(report, f)
            with open(self.cfg["log"] + ".all", "a") as f:  # every session, in order
                f.write(json.dumps(report) + "\n")
