"""The real IP02 through Quanser's HIL board (Q4, Q8-USB, ...), via Quanser's Python API.

``quanser.hardware`` (Quanser's runtime and its Python package) is imported only in
:meth:`QuanserBackend.open`; without it the backend says in one line what to install.
The loop is paced by the board's hardware clock: an encoder-reader task samples both
encoders at the loop rate and :meth:`read_counts` blocks until the next sample. A
watchdog puts 0 V on the motor if the program stops reloading it. Every way out (normal
end, supervisor stop, exception, Ctrl-C, watchdog expiry, buffer overflow) goes through
:meth:`close`: 0 V, stop and delete the task, stop and clear the watchdog, close the board.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

from labcli.backends.base import (
    BackendRequest,
    BackendUnavailable,
    CountingBackend,
    FellBehind,
    WatchdogExpired,
    check_pose,
)
from labcli.backends.boards import board
from labcli.errors import RunAborted, UsageError
from labcli.params import Params

INSTALL_HINT = (
    "--backend quanser needs Quanser's HIL SDK for Python (module quanser.hardware): install "
    "Quanser's runtime (QUARC or the Quanser SDK) and its Python package, e.g. "
    "'pip install quanser-api' from the SDK's folder, or use --backend sim"
)


class QuanserBackend(CountingBackend):
    """One IP02 on a HIL board (``n = 1``).

    Parameters
    ----------
    params
        Rig wiring and conversions; the board type and id come from ``params.rig``
        unless ``board_type`` / ``board_id`` override them.
    pose
        Where the pendulum encoder is zeroed at open: ``absent``, ``hanging`` or
        ``upright`` (both encoders are always read).
    watchdog_timeout
        Seconds without a reload after which the board writes 0 V by itself.
    samples_in_buffer
        Depth of the task's sample buffer (how far the program may fall behind).
    """

    name = "quanser"
    n = 1
    batch = False
    paced = True
    attended = True
    counts_dtype = "i8"

    @classmethod
    def from_request(cls, request: BackendRequest) -> QuanserBackend:
        """One rig on the board (see :class:`~labcli.backends.base.BackendRequest`)."""
        if request.n != 1:
            raise UsageError("--backend quanser runs one rig at a time")
        return cls(
            request.params,
            pose=request.pose,
            board_type=request.board_type,
            board_id=request.board_id,
        )

    def __init__(
        self,
        params: Params,
        pose: str = "absent",
        board_type: str | None = None,
        board_id: str | None = None,
        watchdog_timeout: float = 0.1,
        samples_in_buffer: int = 1000,
    ) -> None:
        rig = params.rig
        self.params = params
        self.rig = rig
        self.zero_pose = check_pose(pose)
        self.board_type = board_type or rig.board_type
        self.board_id = str(board_id if board_id is not None else rig.board_id)
        self.watchdog_timeout = watchdog_timeout
        self.samples_in_buffer = samples_in_buffer
        self.card: Any = None
        self.task: Any = None
        self.warnings: list[str] = []
        self._watchdog_running = False
        self._late = 0
        self._overran = False
        self.ticks = 0

    # -- Backend interface -------------------------------------------------------------

    def open(self, rate: float) -> None:
        """Open the board, zero both encoders, write 0 V, arm the watchdog, start the clock."""
        try:
            from quanser.hardware import HIL, Clock, HILError
        except ImportError:
            raise BackendUnavailable(INSTALL_HINT) from None
        self._HIL, self._HILError = HIL, HILError
        rig = self.params.rig
        self._enc = np.array(
            [rig.cart_encoder_channel, rig.pendulum_encoder_channel], dtype=np.uint32
        )
        self._ao = np.array([rig.motor_output_channel], dtype=np.uint32)
        self._counts = np.zeros(2, dtype=np.int32)
        self._volts = np.zeros(1, dtype=np.float64)
        try:
            self.card = HIL(self.board_type, self.board_id)
        except HILError as exc:
            raise BackendUnavailable(
                f"cannot open the {self.board_type} board {self.board_id}: {_message(exc)}"
            ) from None
        try:
            self.card.set_encoder_counts(self._enc, len(self._enc), np.zeros(2, dtype=np.int32))
            self._write(0.0)
            known = board(self.board_type)
            # every analog output returns to 0 V on expiry, as QUARC's start-up code does
            outputs = (
                np.arange(known.analog_outputs, dtype=np.uint32) if known is not None else self._ao
            )
            try:
                self.card.watchdog_set_analog_expiration_state(
                    outputs, len(outputs), np.zeros(len(outputs), dtype=np.float64)
                )
            except HILError as exc:
                self.warnings.append(
                    "this board cannot set a watchdog expiration state "
                    f"({_message(exc)}); 0 V on expiry is not guaranteed"
                )
                print(f"labcli: warning: {self.warnings[-1]}", file=sys.stderr)
            self.task = self.card.task_create_encoder_reader(
                self.samples_in_buffer, self._enc, len(self._enc)
            )
            self.card.task_start(self.task, Clock.HARDWARE_CLOCK_0, float(rate), HIL.INFINITE)
        except HILError as exc:
            self.close()
            raise BackendUnavailable(
                f"the {self.board_type} board {self.board_id} failed to start: {_message(exc)}"
            ) from None
        except BaseException:
            self.close()  # whatever went wrong (an old binding, Ctrl-C), release the board
            raise
        self.rate = rate
        self._t0 = None

    def read_counts(self) -> np.ndarray:
        """Wait for the board's next sample and return both encoders' counts."""
        if not self._watchdog_running:
            # the timeout counts from here, so start it just before the first tick
            self.card.watchdog_start(self.watchdog_timeout)
            self._watchdog_running = True
        try:
            self.card.task_read_encoder(self.task, 1, self._counts)
        except self._HILError as exc:
            self._overran = True
            raise FellBehind(
                f"board error while reading the encoders (the program fell "
                f"behind?): {_message(exc)}"
            ) from None
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        self._due = self._t0 + (self.ticks + 1) / self.rate
        return self._counts.astype(np.int64).reshape(1, 2)

    def write_volts(self, volts: np.ndarray) -> None:
        """Write the motor voltage through the amplifier's gain."""
        self._write(float(np.asarray(volts).reshape(-1)[0]))
        if time.perf_counter() > self._due:
            self._late += 1

    def advance(self) -> None:
        """Keep the watchdog alive; an expired watchdog ends the run."""
        self.ticks += 1
        try:
            alive = self.card.watchdog_reload()
        except self._HILError as exc:
            raise RunAborted(f"board error at the watchdog: {_message(exc)}") from None
        if not alive:
            raise WatchdogExpired()

    def safe_stop(self) -> None:
        """0 V now; never raises."""
        if self.card is not None:
            try:
                self._write(0.0)
            except Exception:  # noqa: BLE001 - the stop must not fail on a failing board
                pass

    def close(self) -> None:
        """0 V, stop and delete the task, stop and clear the watchdog, close the board."""
        if self.card is None:
            return
        card, self.card = self.card, None
        steps = [lambda: _write_zero(card, self._ao)]
        if self.task is not None:
            task, self.task = self.task, None
            steps += [lambda: card.task_stop(task), lambda: card.task_delete(task)]
        if self._watchdog_running:
            steps += [card.watchdog_stop, card.watchdog_clear]
            self._watchdog_running = False
        steps += [lambda: _write_zero(card, self._ao), card.close]
        for step in steps:
            try:
                step()
            except Exception:  # noqa: BLE001 - carry on: every later step still matters
                pass

    def diagnostics(self) -> dict[str, Any]:
        """Late writes, missed samples (unknown after a buffer overrun) and warnings."""
        # the board buffers samples: none is missed unless the buffer overran, which ends
        # the run
        missed = None if self._overran else 0
        return {
            "late_ticks": self._late,
            "missed_samples": missed,
            "warnings": list(self.warnings),
            "summary": f"missed samples {'unknown (buffer overrun)' if missed is None else 0}; "
            f"{self._late} write(s) after the next sample was due",
        }

    # -- helpers -----------------------------------------------------------------------

    def _write(self, motor_volts: float) -> None:
        self._volts[0] = motor_volts / self.params.rig.amplifier_gain
        self.card.write_analog(self._ao, len(self._ao), self._volts)


def _write_zero(card: Any, channels: np.ndarray) -> None:
    card.write_analog(channels, len(channels), np.zeros(len(channels), dtype=np.float64))


def _message(exc: Any) -> str:
    try:
        text = exc.get_error_message()
    except Exception:  # noqa: BLE001 - an odd error object still deserves a message
        text = str(exc)
    code = getattr(exc, "error_code", None)
    return f"{text} (HIL error {code})" if code is not None else str(text)
