"""A stand-in for ``quanser.hardware``: Quanser's documented HIL API over the virtual IP02.

For labcli's tests only (never installed). It implements the calls labcli uses -- HIL
(open, close), set_encoder_counts, read_encoder, write_analog, the encoder-reader task
(create, start, read, stop, delete) paced by its own clock, the watchdog (expiration
state, start, reload, stop, clear), HILError and Clock -- and checks how they are used:
buffers of the right dtypes, encoders zeroed before the task starts, the watchdog reloaded
within its timeout, 0 V written before the board is closed. It stalls, overruns and raises
HILError on request.

Configured with the environment variable QUANSER_STANDIN, a JSON object:

- ``pose``: "absent" (cart alone, default), "upright" or "hanging"; ``theta0`` [rad]
- ``params``: a labcli parameters file (default: the shipped ip02.toml)
- ``fail_open``: an error code to raise at HIL(...)
- ``no_expiration_state``: the board cannot set watchdog expiration states
- ``stall_at``, ``stall_seconds``: block that long at that sample (a stalled program)
- ``overrun_at``: raise a buffer-overflow HILError at that sample
- ``hand``: {"channel": "cart" | "pendulum", "distance": m or rad} moves it by hand
- ``log``: a file where a JSON report of the session is written at close
- ``marks``: a folder where the stand-in leaves a file as it reaches a phase ("opening"
  as the task is created, "sampling" after the 100th sample, "closing"), so that a test
  acts on a sign, not a time; ``open_delay`` / ``close_delay`` [s] hold it in that phase
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

ERRORS = {
    -1: "the board could not be found: no such card type or identifier",
    -2: "the task buffer overflowed: samples were lost because the program fell behind",
    -3: "the board does not support watchdog expiration states",
    -4: "invalid buffer: wrong data type",
}


class HILError(Exception):
    """HIL error with a numeric code, as Quanser's."""

    def __init__(self, error_code: int) -> None:
        super().__init__(error_code)
        self.error_code = error_code

    def get_error_message(self) -> str:
        return ERRORS.get(self.error_code, f"HIL error {self.error_code}")


class Clock:
    HARDWARE_CLOCK_0 = 0
    SYSTEM_CLOCK_1 = -1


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


class HIL:
    INFINITE = -1

    def __init__(self, card_type: str, card_identifier: str) -> None:
        cfg = self.cfg = _config()
        if cfg.get("fail_open") is not None:
            raise HILError(int(cfg["fail_open"]))
        from labcli.backends.sim import SimBackend, Start
        from labcli.params import load_params

        self.card_type, self.card_identifier = card_type, card_identifier
        params = load_params(cfg.get("params"))
        hand = None
        if cfg.get("hand"):
            from labcli.labs.calibrate_encoder import minimum_jerk

            hand = minimum_jerk(float(cfg["hand"]["distance"]), 0.3, 1.0)
        pose = cfg.get("pose", "absent")
        self.sim = SimBackend(
            params,
            start=Start(pendulum=pose, theta=cfg.get("theta0", 0.0)),
            hand=hand,
            hand_channel=(cfg.get("hand") or {}).get("channel", "cart"),
        )
        self.sim.open(1000.0)
        self.rig = params.rig
        self.offsets = np.zeros(2)
        self.zeroed = False
        self.volts = 0.0
        self.writes: list[float] = []
        self.violations: list[str] = []
        self.task = None
        self.watchdog: dict | None = None
        self.expired = False
        self.ever_expired = False
        self.reloads = 0
        self.closed = False
        self.samples = 0

    # -- checks -------------------------------------------------------------------------

    def _check(self, buffer: np.ndarray, dtype: type, what: str) -> None:
        if not isinstance(buffer, np.ndarray) or buffer.dtype != dtype:
            self.violations.append(f"{what} must be a numpy {dtype.__name__} array")
            raise HILError(-4)

    def _raw_counts(self) -> np.ndarray:
        return self.sim.read_counts()[0].astype(float)

    # -- immediate I/O ------------------------------------------------------------------

    def set_encoder_counts(self, channels, num_channels, buffer) -> None:
        self._check(channels, np.uint32, "channels")
        self._check(buffer, np.int32, "encoder counts")
        raw = self._raw_counts()
        for ch, value in zip(channels[:num_channels], buffer[:num_channels], strict=True):
            self.offsets[int(ch)] = raw[int(ch)] - value
        if list(buffer[:num_channels]) == [0] * num_channels and num_channels == 2:
            self.zeroed = True

    def read_encoder(self, channels, num_channels, buffer) -> None:
        self._check(channels, np.uint32, "channels")
        self._check(buffer, np.int32, "encoder counts")
        counts = self._raw_counts() - self.offsets
        for i, ch in enumerate(channels[:num_channels]):
            buffer[i] = int(counts[int(ch)])

    def write_analog(self, channels, num_channels, buffer) -> None:
        self._check(channels, np.uint32, "channels")
        self._check(buffer, np.float64, "analog buffer")
        if self.expired:
            return  # outputs hold the expiration state until the watchdog is cleared
        self.volts = float(buffer[0])
        self.writes.append(self.volts)
        self.sim.write_volts(np.array([self.volts * self.rig.amplifier_gain]))

    # -- hardware-timed task ------------------------------------------------------------

    def task_create_encoder_reader(self, samples_in_buffer, channels, num_channels):
        _mark(self.cfg, "opening")  # the board is open, its clock not yet set up
        self._check(channels, np.uint32, "channels")
        self.task = {
            "buffer": int(samples_in_buffer),
            "channels": channels.copy(),
            "started": False,
        }
        return self.task

    def task_start(self, task, clock, frequency, num_samples) -> None:
        if not self.zeroed:
            self.violations.append("the task started before the encoders were zeroed")
        task.update(started=True, period=1.0 / frequency, t0=None)
        self.sim.dt = 1.0 / frequency
        self.sim.substeps = max(1, int(np.ceil(self.sim.dt / 1e-3 - 1e-9)))

    def task_read_encoder(self, task, num_samples, buffer) -> int:
        self._check(buffer, np.int32, "encoder counts")
        cfg = self.cfg
        now = time.perf_counter()
        if task["t0"] is None:
            task["t0"] = now
        else:
            self.sim.advance()
        k = self.samples
        if cfg.get("overrun_at") == k:
            raise HILError(-2)
        if cfg.get("stall_at") == k:
            time.sleep(float(cfg.get("stall_seconds", 0.3)))
        due = task["t0"] + k * task["period"]
        behind = (time.perf_counter() - due) / task["period"]
        if behind > task["buffer"]:
            raise HILError(-2)
        wait = due - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        self.samples += 1
        if self.samples == 100:
            _mark(cfg, "sampling")
        counts = self._raw_counts() - self.offsets
        for i, ch in enumerate(task["channels"]):
            buffer[i] = int(counts[int(ch)])
        return 1

    def task_stop(self, task) -> None:
        task["started"] = False

    def task_delete(self, task) -> None:
        self.task = None

    # -- watchdog -----------------------------------------------------------------------

    def watchdog_set_analog_expiration_state(self, channels, num_channels, buffer) -> None:
        self._check(channels, np.uint32, "channels")
        self._check(buffer, np.float64, "expiration state")
        if self.cfg.get("no_expiration_state"):
            raise HILError(-3)
        self.expiration = float(buffer[0])

    def watchdog_start(self, timeout) -> None:
        self.watchdog = {"timeout": float(timeout), "last": time.perf_counter()}

    def watchdog_reload(self) -> bool:
        if self.watchdog is None:
            self.violations.append("watchdog reloaded before it was started")
            return True
        now = time.perf_counter()
        if self.expired or now - self.watchdog["last"] > self.watchdog["timeout"]:
            if not self.expired:
                self.expired = self.ever_expired = True
                self.volts = 0.0
                self.sim.write_volts(np.zeros(1))
            return False
        self.watchdog["last"] = now
        self.reloads += 1
        return True

    def watchdog_stop(self) -> None:
        self.watchdog = None

    def watchdog_clear(self) -> None:
        self.expired = False

    def close(self) -> None:
        _mark(self.cfg, "closing")
        if self.volts != 0.0 and not self.expired:
            self.violations.append("the board was closed with a non-zero output")
        if self.task is not None:
            self.violations.append("the board was closed with a task still alive")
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
            }
            with open(self.cfg["log"], "w") as f:
                json.dump(report, f)
