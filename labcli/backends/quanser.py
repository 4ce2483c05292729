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

import math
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
    timing_summary,
)
from labcli.backends.boards import board, supported
from labcli.backends.sample_age import SampleAge
from labcli.errors import RunAborted, UsageError
from labcli.params import Params

#: whether this process has said what priority its loop got (once per process)
_PRIORITY_SAID = False

#: [qerr] the codes labcli names (the binding raises them negative, -QERR_...)
BUFFER_OVERFLOW = 111  # QERR_BUFFER_OVERFLOW: the task's buffer overflowed
DEVICE_DISCONNECTED = 1029  # the board is gone (a USB cable pulled)
WATCHDOG_MUST_BE_CLEARED = 599  # the watchdog has expired and must be cleared
ANALOG_OUTPUT_IS_NAN = 1360  # QERR_ANALOG_OUTPUT_IS_NAN: the board keeps its last output
#: codes after which the board no longer answers: it is only closed
GONE = {DEVICE_DISCONNECTED, 1160, 1164}

#: [qerr] every code labcli names, with what it means and what to do (docs/hardware.md
#: has the same table)
BOARD_ERRORS: dict[int, tuple[str, str]] = {
    108: (
        "board not found",
        "check that it is plugged in and powered, and rig.board_type / rig.board_id "
        "(or --board-type / --board-id): the first board of a type is 0",
    ),
    109: (
        "board in use by another program",
        "stop the program that has it (a QUARC model, Simulink, another labcli) and run again",
    ),
    599: (
        "the watchdog has expired and must be cleared",
        "an earlier program left it expired: labcli clears it at open; unplug and replug "
        "the board if this persists",
    ),
    1029: (
        "the board is disconnected",
        "its watchdog puts 0 V on the motor; check the board's cable and power",
    ),
    1073: (
        "the board is already open",
        "another labcli (or this one's earlier run, still closing) has it: wait for it or stop it",
    ),
    1160: (
        "the device is disconnected",
        "its watchdog puts 0 V on the motor; check the USB cable and the board's power",
    ),
    1164: (
        "device input/output error",
        "the board stopped answering (a loose cable, a USB hub, power saving): plug it into "
        "the PC itself and run again",
    ),
    1360: (
        "an analog output was not a number",
        "labcli never writes one (it writes 0 V and ends the run): report it as a bug",
    ),
}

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
        Depth of the task's sample buffer (default: the watchdog's timeout, ``max_lag``
        and 20 ms of samples, at least 8): how far the program may fall behind before the
        board reports an overflow.
    max_lag
        The loop never acts on a sample older than this [s], judged by the board's
        count (:mod:`labcli.backends.sample_age`) with a margin of a quarter of it (at
        most 1 ms): after a pause the samples that waited longer are read, carried
        through the filters and recorded, not acted on.
    use_watchdog
        Arm the watchdog (refuse to run if it cannot put 0 V on the motor); False is
        ``--no-watchdog``.
    """

    name = "quanser"
    n = 1
    batch = False
    rig_difference = "real rigs on different boards"

    @classmethod
    def rig_identity(cls, params: dict[str, Any]) -> tuple[str, ...] | None:
        """A real rig is known by the board it is wired to (its type and number)."""
        rig = params.get("rig") or {}
        return (cls.name, str(rig.get("board_type")), str(rig.get("board_id")))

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
            max_lag=request.max_lag,
            use_watchdog=request.watchdog,
        )

    def __init__(
        self,
        params: Params,
        pose: str = "absent",
        board_type: str | None = None,
        board_id: str | None = None,
        watchdog_timeout: float = 0.1,
        samples_in_buffer: int | None = None,
        max_lag: float = 0.005,
        use_watchdog: bool = True,
    ) -> None:
        rig = params.rig
        self.params = params
        self.rig = rig
        self.zero_pose = check_pose(pose)
        self.board_type = board_type or rig.board_type
        self.board_id = str(board_id if board_id is not None else rig.board_id)
        known = board(self.board_type)
        if known is None:
            raise UsageError(
                f"unknown board type {self.board_type!r} (rig.board_type or --board): labcli "
                f"supports {supported()}"
            )
        self.board = known
        self.enable_line = (
            rig.amplifier_enable_channel if rig.amplifier_enable_channel >= 0 else None
        )
        if self.enable_line is not None and self.enable_line >= known.digital_outputs:
            raise UsageError(
                f"rig.amplifier_enable_channel = {self.enable_line}: the {known.name} board has "
                f"digital outputs 0 to {known.digital_outputs - 1}"
            )
        self.watchdog_timeout = watchdog_timeout
        self._buffer = samples_in_buffer
        self.max_lag = max_lag
        # what the age's judgment may miss: the latency of the freshest read it is judged
        # against (a loaded PC answers late for tens of samples) and the clocks' drift
        # over the window
        self.margin = min(0.001, max_lag / 4)
        self.use_watchdog = use_watchdog
        self.lag = 0.0  # the largest seen [s]
        self.notes: list[str] = []
        self.watchdog_setup: dict[str, Any] = {}
        self.card: Any = None
        self.task: Any = None
        self.warnings: list[str] = []
        self._watchdog_running = False
        self._late = 0  # samples that waited more than a period
        self._stale = 0  # samples older than max_lag: not acted on
        self._worst_acted = 0.0  # the oldest sample a voltage was written for [s]
        self._withheld = 0  # writes not made: the sample had grown too old
        self._acted_ages: list[float] = []  # each acted sample's age after its write [s]
        self._age = 0.0
        self._read_at = 0.0
        self._written = False
        self._safe_at = 0.0  # when a safe voltage last went out (a fresh sample's, or 0 V)
        self._reloaded_at = 0.0  # when the watchdog was last reloaded (or started)
        self._held_up = 0.0  # the longest stretch without a fresh sample acted on [s]
        self._overran = False
        self._gone = False  # the board was disconnected
        self._gc_was_on: bool | None = None  # the collector's state before the open
        self.ticks = 0
        self.centring: dict[str, Any] | None = None  # the move before the run, if made
        self._unraise: Any = None  # gives the raised priority back
        self.priority: dict[str, Any] = {"raised": False}

    @staticmethod
    def check_installed() -> None:
        """Refuse at once, before anyone is asked to ready the rig, when Quanser's SDK is
        not installed (:class:`BackendUnavailable`, with what to install)."""
        try:
            import quanser.hardware  # noqa: F401
        except ImportError:
            raise BackendUnavailable(INSTALL_HINT) from None

    # -- Backend interface -------------------------------------------------------------

    def open(self, rate: float) -> None:
        """Open the board and set it up by its documented rules (docs/hardware.md).

        In order: clear a watchdog left expired by an earlier program; decode both encoders
        in 4X quadrature and set the analog outputs' range to +/-10 V (optional: a board
        that refuses gets one line of note); zero both encoders; write 0 V; set the
        watchdog's expiration states (every analog output 0 V, every digital output
        tristate), which must be done before the watchdog starts; create the sampling task
        with a buffer of a few ticks. The task and the watchdog start immediately before
        the first read, so that the first sample is fresh.
        """
        try:
            from quanser.hardware import HIL, Clock, HILError
        except ImportError:
            raise BackendUnavailable(INSTALL_HINT) from None
        self._HIL, self._HILError, self._Clock = HIL, HILError, Clock
        import gc

        # every board session (a lab's, the centring's, the check's) runs with the cyclic
        # collector off: a full collection of a large heap (189 ms measured) outlasts the
        # watchdog. Collected now, before the watchdog runs; on again at close
        if self._gc_was_on is None:
            self._gc_was_on = gc.isenabled()
            gc.collect()
            gc.disable()
        rig = self.params.rig
        self._enc = np.array(
            [rig.cart_encoder_channel, rig.pendulum_encoder_channel], dtype=np.uint32
        )
        self._ao = np.array([rig.motor_output_channel], dtype=np.uint32)
        self._counts = np.zeros(2, dtype=np.int32)
        self._volts = np.zeros(1, dtype=np.float64)
        self.rate = float(rate)
        try:
            self.card = HIL(self.board_type, self.board_id)
        except HILError as exc:
            raise BackendUnavailable(
                f"cannot open the {self.board_type} board {self.board_id}: {_message(exc)}"
            ) from None
        try:
            self._set_up()
        except HILError as exc:
            self.close()
            raise BackendUnavailable(
                f"the {self.board_type} board {self.board_id} failed to start: {_message(exc)}"
            ) from None
        except BaseException:
            self.close()  # whatever went wrong (an old binding, Ctrl-C), release the board
            raise
        self._started = False

    def centre(self) -> dict[str, Any]:
        """Centre the cart before the run, in a session of its own (the run's open then
        zeroes the encoder at the centre): :func:`labcli.backends.centring.centre_cart`.
        Returns where the cart was and was left; a cart that cannot be centred is a
        run that cannot start (:class:`BackendUnavailable`, its one line)."""
        from labcli.backends.centring import RATE, centre_cart

        session = QuanserBackend(
            self.params,
            pose="absent",
            board_type=self.board_type,
            board_id=self.board_id,
            max_lag=0.1,
            use_watchdog=self.use_watchdog,
        )
        session.open(RATE)
        try:
            self.centring = centre_cart(session, self.params).to_dict()
        except RunAborted as exc:
            raise BackendUnavailable(exc.reason) from None
        finally:
            session.close()
        return self.centring

    def _optional(self, what: str, call: Any) -> None:
        """A setting the board may not support: a note, not a failure."""
        try:
            call()
        except (self._HILError, AttributeError) as exc:
            text = _message(exc) if isinstance(exc, self._HILError) else "not in this binding"
            self.notes.append(f"the board did not take {what} ({text})")

    def _set_up(self) -> None:
        from quanser import hardware

        card = self.card
        known = self.board
        self.watchdog_setup = {"analog": [], "digital": [], "armed": False}
        if not self.use_watchdog:
            self.warnings.append(
                "--no-watchdog: the watchdog is not armed; if labcli stops responding, the "
                "motor keeps its last voltage until the amplifier is switched off"
            )
            print(f"labcli: warning: {self.warnings[-1]}", file=sys.stderr)
        self._optional("a watchdog clear", card.watchdog_clear)  # left expired by another run
        if known.normal_rate is not None and self.rate > known.normal_rate:
            # the board's clock goes no faster than normal_rate unless told (its page in
            # the HIL SDK): a refusal is a failure to start, not a note
            option = known.fast_option or ""
            card.set_card_specific_options(option, len(option) + 1)
            self.watchdog_setup["card_options"] = option
        modes = getattr(hardware, "EncoderQuadratureMode", None)
        if modes is not None:
            self._optional(
                "4X quadrature decoding",
                lambda: card.set_encoder_quadrature_mode(
                    self._enc, len(self._enc), np.full(2, modes.X4, dtype=np.int32)
                ),
            )
        outputs = np.arange(known.analog_outputs, dtype=np.uint32)
        self._optional(
            f"the +/-{known.dac_range:g} V analog output range",
            lambda: card.set_analog_output_ranges(
                outputs,
                len(outputs),
                np.full(len(outputs), -known.dac_range),
                np.full(len(outputs), known.dac_range),
            ),
        )
        card.set_encoder_counts(self._enc, len(self._enc), np.zeros(2, dtype=np.int32))
        self._write(0.0)
        if self.enable_line is not None:  # an output, and low (the amplifier off) until the run
            line = np.array([self.enable_line], dtype=np.uint32)
            self._optional(
                "the amplifier's enable line as an output",
                lambda: card.set_digital_directions(np.zeros(0, dtype=np.uint32), 0, line, 1),
            )
            self._enable(False)
        try:  # every analog output returns to 0 V on expiry, as QUARC's start-up code does
            card.watchdog_set_analog_expiration_state(
                outputs, len(outputs), np.zeros(len(outputs), dtype=np.float64)
            )
            self.watchdog_setup["analog"] = [int(c) for c in outputs]
        except self._HILError as exc:
            self._cannot_arm(
                f"it cannot set the analog outputs' expiration state ({_message(exc)})"
            )
        states = getattr(hardware, "DigitalState", None)
        if known.digital_outputs and states is not None:
            lines = np.arange(known.digital_outputs, dtype=np.uint32)
            expiry = np.full(len(lines), states.TRISTATE, dtype=np.int32)
            if self.enable_line is not None and not known.q8_series:
                # the amplifier is switched off on expiry (a Q8-series board allows only
                # tristate: the amplifier's own pull-down then disables it)
                expiry[self.enable_line] = states.LOW
            try:
                card.watchdog_set_digital_expiration_state(lines, len(lines), expiry)
                self.watchdog_setup["digital"] = [int(c) for c in lines]
            except (self._HILError, AttributeError) as exc:
                text = _message(exc) if isinstance(exc, self._HILError) else "not in this binding"
                if known.q8_series or self.enable_line is not None:
                    self._cannot_arm(
                        f"it cannot set the digital outputs' expiration state ({text})"
                    )
                self.notes.append(f"the digital outputs' expiration state was not set ({text})")
        # room for a pause as long as the watchdog allows (and a little): a pause is ridden
        # out, the samples it left waiting read and not acted on; the watchdog, not the
        # buffer, ends a loop that stops
        self._depth = self._buffer or max(
            8, math.ceil((self.watchdog_timeout + self.max_lag + 0.02) * self.rate)
        )
        self.task = card.task_create_encoder_reader(self._depth, self._enc, len(self._enc))
        self._ages = SampleAge(self.rate)

    def _expired(self) -> bool:
        """Whether the watchdog has expired (the board then refuses every access)."""
        try:
            return self._watchdog_running and bool(self.card.watchdog_is_expired())
        except Exception:
            return False

    def _cannot_arm(self, why: str) -> None:
        if not self.use_watchdog:
            return
        raise BackendUnavailable(
            f"the {self.board_type} board cannot arm its watchdog to put 0 V on the motor if "
            f"labcli stops: {why}; refusing to run (--no-watchdog runs without that "
            "protection)"
        )

    def _start(self) -> None:
        """Start the watchdog and the board's clock, just before the first read. A board
        that refuses either has not run: its message, and no run file (BackendUnavailable
        before the first sample)."""
        # before the watchdog runs: locking the memory faults every page in
        self._raise_priority()
        what = "watchdog"
        try:
            if self.use_watchdog:
                self.card.watchdog_start(self.watchdog_timeout)
                self._watchdog_running = True
                self.watchdog_setup["armed"] = True
                self._reloaded_at = self._safe_at = time.perf_counter()
            what = "amplifier's enable line"
            if self.enable_line is not None:
                self._enable(True)
            what = "sampling clock"
            # HIL.INFINITE is missing in older releases of the Python binding
            infinite = getattr(self._HIL, "INFINITE", 0x7FFFFFFF)
            self.card.task_start(self.task, self._Clock.HARDWARE_CLOCK_0, self.rate, infinite)
        except self._HILError as exc:
            raise BackendUnavailable(
                f"the {self.board_type} board {self.board_id} refused to start its {what}: "
                f"{_message(exc)}"
            ) from None
        self._started = True

    def _raise_priority(self) -> None:
        """The loop's thread at a real-time priority, or raised, and its memory locked,
        as the system allows (:mod:`labcli.backends.priority`; restored at
        :meth:`close`); said once per process, and kept in the run's timing."""
        from labcli.backends.priority import raise_priority, summary

        self.priority, self._unraise = raise_priority()
        global _PRIORITY_SAID
        if not _PRIORITY_SAID:
            _PRIORITY_SAID = True
            print(f"labcli: {summary(self.priority)}", file=sys.stderr)
        if not self.priority["raised"]:
            self.notes.append(
                f"the loop ran at the normal priority ({self.priority.get('why')}): a busy "
                "PC may delay it; run labcli with the right to raise it, or close other work"
            )

    def _restore_priority(self) -> None:
        if self._unraise is not None:
            self._unraise()
            self._unraise = None

    def read_counts(self) -> np.ndarray:
        """Wait for the board's next sample and return both encoders' counts; its age is
        judged by the board's count (:mod:`labcli.backends.sample_age`)."""
        if not self._started:
            self._start()
        try:
            got = self.card.task_read_encoder(self.task, 1, self._counts)
        except self._HILError as exc:
            raise self._failure(exc, "reading the encoders") from None
        if got is not None and got < 1:
            raise RunAborted(
                f"the board returned no sample at t = {self.ticks / self.rate:.3f} s "
                f"(task_read_encoder read {got})"
            )
        self._read_at = time.perf_counter()
        self._age = self._ages.read(self.ticks, self._read_at)
        self.lag = self._ages.worst
        self._written = False
        if self._age > 1.0 / self.rate:
            self._late += 1
        return self._counts.astype(np.int64).reshape(1, 2)

    def _expiry(self) -> RunAborted:
        """How an expired watchdog ended the run: the loop held up past its timeout
        (labcli's own clock says no reload came in time) fell behind; a watchdog that
        expired though it was reloaded in time is the board's."""
        gap = time.perf_counter() - self._reloaded_at
        if self._reloaded_at and gap > self.watchdog_timeout:
            return FellBehind(
                f"fell behind: no fresh sample for {gap * 1000:.0f} ms at t = "
                f"{self.ticks / self.rate:.3f} s (the loop was held up longer than the "
                f"{self.watchdog_timeout * 1000:.0f} ms watchdog allows): the board's "
                "watchdog put 0 V on the motor"
            )
        return WatchdogExpired()

    def _failure(self, exc: Any, doing: str) -> RunAborted:
        """The run's end for a board error met while ``doing``: each its own line."""
        if self._expired():
            return self._expiry()
        code = abs(int(getattr(exc, "error_code", 0) or 0))
        t = self.ticks / self.rate
        if code == BUFFER_OVERFLOW:
            self._overran = True
            depth = self._depth
            return FellBehind(
                f"fell behind: more than {depth} samples ({depth / self.rate * 1000:.0f} ms) "
                f"waited in the board's buffer at t = {t:.3f} s ({_message(exc)})"
            )
        if code == WATCHDOG_MUST_BE_CLEARED:
            return self._expiry()
        if code in GONE:
            self._gone = True
            return RunAborted(f"board disconnected at t = {t:.3f} s: {_message(exc)}")
        return RunAborted(f"board error {doing} at t = {t:.3f} s: {_message(exc)}")

    def sample_age(self) -> tuple[float, bool]:
        """The age of the sample just read [s], and whether it is too old to act on:
        older than ``max_lag`` less :attr:`margin` (the loop then does not act on it)."""
        stale = self._age + self.margin > self.max_lag
        if stale:
            self._stale += 1
        return self._age, stale

    def write_volts(self, volts: np.ndarray) -> bool:
        """Write the motor voltage through the amplifier's gain, unless the sample it was
        computed from has grown older than ``max_lag`` since it was read (the program
        was held up between the two: the motor keeps its voltage). Returns whether it
        was written."""
        now = time.perf_counter()
        age = self._age_at(now)
        value = float(np.asarray(volts).reshape(-1)[0])
        fresh = not (age + self.margin > self.max_lag and self._started)
        if not fresh and value != 0.0:  # 0 V is safe whatever the sample's age
            self._withheld += 1
            return False
        try:
            self._write(value)
        except self._HILError as exc:
            raise self._failure(exc, "writing the motor voltage") from None
        self._written = True
        self._safe_at = now
        #: the board's sample period the voltage reached the motor in
        self.landed = self.ticks + round(age * self.rate)
        if fresh:
            # the age the board saw acted on: measured once the write has returned (the
            # process may be preempted between the last check and the write)
            after = self._age_at(time.perf_counter())
            self._acted_ages.append(after)
            if after > self._worst_acted:
                self._worst_acted = after
        return True

    def board_sample(self) -> int:
        """The index of the board's sample period now (the sample just read is
        ``ticks``; a program held up since its read is that many periods on), judged by
        the board's count."""
        return self.ticks + round(self._age_at(time.perf_counter()) * self.rate)

    def _age_at(self, now: float) -> float:
        """The age [s] at ``now`` (the PC's clock) of the sample last read."""
        return self._age + now - self._read_at

    def advance(self) -> None:
        """Keep the watchdog alive once a voltage is written: on a tick not acted on it
        runs on, so that a loop that stops acting for longer than its timeout ends at 0 V
        by the board's hand; an expired watchdog ends the run."""
        self.ticks += 1
        now = time.perf_counter()
        gap = now - self._safe_at if self._started else 0.0
        self._held_up = max(self._held_up, gap)
        if not self._written and self.use_watchdog and gap > self.watchdog_timeout:
            # no fresh sample acted on for the watchdog's time: labcli ends the
            # run itself, at 0 V, and names why (the watchdog would end it blaming the
            # board)
            try:
                self._write(0.0)
            except Exception:  # the teardown writes 0 V again
                pass
            raise FellBehind(
                f"fell behind: no fresh sample for {gap * 1000:.0f} ms at t = "
                f"{self.ticks / self.rate:.3f} s (every sample was older than --max-lag "
                f"{self.max_lag * 1000:g} ms; the loop was up to {self.lag * 1000:.0f} ms "
                "late): 0 V written"
            )
        try:
            # a tick that wrote a safe voltage, or one that keeps what the motor has while
            # the loop catches up (for less than the watchdog's time: above)
            alive = self.card.watchdog_reload()
        except self._HILError as exc:
            raise self._failure(exc, "reloading the watchdog") from None
        if not alive:
            raise self._expiry()
        self._reloaded_at = now

    def safe_stop(self) -> None:
        """0 V now; never raises. After an expiry the board has put 0 V itself and refuses
        access until the watchdog is cleared (in :meth:`close`)."""
        if self.card is not None and not self._expired():
            try:
                self._write(0.0)
            except Exception:
                pass
            try:
                self._enable(False)
            except Exception:
                pass

    def close(self) -> None:
        """0 V, stop and delete the task, stop and clear the watchdog, close the board.

        After an expiry the board refuses every access until the watchdog is cleared
        (hil.h, ``hil_watchdog_clear``): the clear comes first then. A task that cannot
        be stopped or deleted by its handle is stopped and deleted with every task of the
        board (``task_stop_all``, ``task_delete_all``). A board that is gone (a pulled
        cable) is only closed."""
        try:
            self._close_board()
        finally:
            # once the watchdog is stopped: unlocking a large process's memory can take
            # longer than the watchdog allows
            self._restore_priority()
            if self._gc_was_on is not None:  # the board is closed: the collector may run
                import gc

                if self._gc_was_on:
                    gc.enable()
                self._gc_was_on = None

    def _close_board(self) -> None:
        if self.card is None:
            return
        expired = self._expired()
        card, self.card = self.card, None
        steps: list[Any] = []
        if expired and self._watchdog_running:  # access again, before anything else
            steps += [card.watchdog_stop, card.watchdog_clear]
            self._watchdog_running = False
        if not expired:
            steps.append(lambda: _write_zero(card, self._ao))
        if self.task is not None:
            task, self.task = self.task, None
            steps.append(lambda: _stop_task(card, task))
        if self._watchdog_running:
            steps += [card.watchdog_stop, card.watchdog_clear]
            self._watchdog_running = False
        steps.append(lambda: _write_zero(card, self._ao))
        if self.enable_line is not None:
            steps.append(lambda: _write_line(card, self.enable_line, False))
        steps.append(card.close)
        if self._gone:
            steps = [card.close]
        from labcli.interrupts import uninterruptible

        # every step runs whatever signal comes: a Ctrl-C during the close is acted on
        # once the board is closed, never between 0 V and the watchdog's stop
        with uninterruptible():
            for step in steps:
                try:
                    step()
                except Exception:
                    pass

    def diagnostics(self) -> dict[str, Any]:
        """Late and stale samples, missed samples (unknown after a buffer overrun), the
        largest age of a sample and of one acted on, the watchdog's set-up and the
        board's notes."""
        # the board buffers samples: none is missed unless the buffer overran, which ends
        # the run
        missed = None if self._overran else 0
        return {
            "late_ticks": self._late,
            "stale_ticks": self._stale + self._withheld,
            "withheld_writes": self._withheld,
            "missed_samples": missed,
            "max_lag": self.lag,
            "max_acted_lag": self._worst_acted,
            "acted_lag_p99": (
                float(np.percentile(self._acted_ages, 99)) if self._acted_ages else None
            ),
            "max_lag_allowed": self.max_lag,
            "watchdog": dict(self.watchdog_setup),
            "centring": self.centring,
            "priority": dict(self.priority),
            "warnings": list(self.warnings) + list(self.notes),
            "summary": timing_summary(self._late, self.lag, self._stale, self.max_lag),
        }

    # -- helpers -----------------------------------------------------------------------

    def _enable(self, on: bool) -> None:
        if self.enable_line is not None and self.card is not None:
            _write_line(self.card, self.enable_line, on)

    def _write(self, motor_volts: float) -> None:
        rig = self.params.rig
        if not math.isfinite(motor_volts):
            # a clip passes a NaN: the board would refuse it (1360) and keep its last
            # output, so 0 V goes out instead and the run ends naming the value
            self._volts[0] = 0.0
            self.card.write_analog(self._ao, len(self._ao), self._volts)
            raise RunAborted(
                f"the motor voltage was {motor_volts} (not a finite number) at "
                f"t = {self.ticks / self.rate:.3f} s: 0 V written, the run stopped"
            )
        # the converter is never asked for more than it has
        dac = rig.motor_sign * motor_volts / rig.amplifier_gain
        self._volts[0] = min(max(dac, -rig.dac_range), rig.dac_range)
        self.card.write_analog(self._ao, len(self._ao), self._volts)


def _stop_task(card: Any, task: Any) -> None:
    """Stop and delete ``task``; by every task of the board if its handle is refused."""
    try:
        card.task_stop(task)
        card.task_delete(task)
    except Exception:
        card.task_stop_all()
        card.task_delete_all()


def _write_line(card: Any, line: int, high: bool) -> None:
    card.write_digital(np.array([line], dtype=np.uint32), 1, np.array([int(high)], dtype=np.int8))


def _write_zero(card: Any, channels: np.ndarray) -> None:
    card.write_analog(channels, len(channels), np.zeros(len(channels), dtype=np.float64))


def _message(exc: Any) -> str:
    try:
        text = exc.get_error_message()
    except Exception:
        text = str(exc)
    code = getattr(exc, "error_code", None)
    if code is None:
        return str(text)
    known = BOARD_ERRORS.get(abs(int(code)))
    if known is None:
        return f"{text} (HIL error {code})"
    return f"{text} (HIL error {code}: {known[0]}): {known[1]}"
