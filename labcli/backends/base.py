"""What every backend offers the run loop: the protocol, its errors, and the one
conversion from raw encoder counts to SI units.

The loop needs to know, from the backend alone:

- how many rigs it steps at once (``n``) and whether it can step a batch (``batch``);
- whether a clock paces it (``paced``: the board's clock, or a simulator in real time);
- the pose in which the pendulum encoder was zeroed (``zero_pose``), which the
  conversion to SI units needs;
- what went on during the run (``diagnostics()``: late ticks, missed samples, warnings);
- how it failed, as exception types: :class:`BackendUnavailable` when it cannot start
  (nothing has run, no file is kept) and :class:`~labcli.errors.RunAborted` and its
  subclasses while it runs.

Counts stay inside the backend: :meth:`CountingBackend.read` hands the loop x [m] and
theta [rad] and the raw counts only for recording.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from labcli.errors import LabcliError, RunAborted

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from labcli.params import Params, Rig

#: Where the pendulum encoder is zeroed: no pendulum, hanging at rest, or held upright.
POSES = ("absent", "hanging", "upright")


class BackendUnavailable(LabcliError):
    """The backend could not start (no SDK, no board, a board that refused to open).

    Nothing has run: the run loop has not started and no run file is kept.
    """


class WatchdogExpired(RunAborted):
    """The board's watchdog expired: it wrote its expiration states (0 V)."""

    def __init__(self) -> None:
        super().__init__("watchdog expired")


class FellBehind(RunAborted):
    """The program fell behind the board's clock (samples were lost or too old)."""


@dataclass(frozen=True)
class Reading:
    """One tick's measurement of ``n`` rigs, in SI units, with the raw counts.

    Attributes
    ----------
    x
        Cart position [m], shape ``(n,)``.
    theta
        Pendulum angle from upright [rad], wrapped to (-pi, pi] when zeroed hanging.
    theta_continuous
        The same angle before wrapping [rad] (velocities are taken from it: the wrapped
        angle jumps by 2 pi each time the pendulum passes hanging).
    counts
        Raw encoder counts ``(n, 2)``: cart, pendulum (recorded, never computed on).
    age
        How long the sample waited in the board's buffer before it was read [s] (0 for
        a backend that is not paced by a board).
    stale
        The sample was older than the backend allows (``--max-lag``) when it was read:
        the loop carries it through the filters, the observer and the file, with the
        voltage the motor still has, but does not act on it (a pause ridden out).
    """

    x: NDArray
    theta: NDArray
    theta_continuous: NDArray
    counts: NDArray
    age: float = 0.0
    stale: bool = False


@dataclass(frozen=True)
class Push:
    """A tap on the pendulum at ``time`` [s] that changes its rate by ``delta`` [rad/s]
    (a simulator's stand-in for a hand)."""

    time: float
    delta: float


@dataclass(frozen=True)
class BackendRequest:
    """What a lab asks of a backend; each backend takes what applies to it.

    Attributes
    ----------
    params
        Plant, rig and realism parameters (arrays of shape ``(n,)`` for a Monte Carlo).
    n
        Number of rigs stepped at once.
    pose
        One of :data:`POSES`: where the pendulum encoder is zeroed.
    theta, thetadot
        Simulator: start this far [rad] and this fast [rad/s] away from ``pose``.
    seeds
        Simulator: one noise seed per rig.
    realtime
        Simulator: pace the ticks to the wall clock.
    pushes
        Simulator: taps on the pendulum (:class:`Push`).
    hand, hand_channel
        Simulator: a person moves the cart (or turns the pendulum) along ``hand(t)``.
    board_type, board_id
        Hardware: the HIL board (default: from ``params.rig``).
    watchdog
        Hardware: arm the watchdog (False: ``--no-watchdog``).
    max_lag
        Hardware: the loop never acts on a sample older than this [s] (by the board's
        count: see docs/hardware.md, "Timing").
    """

    params: Params
    n: int = 1
    pose: str = "absent"
    theta: float = 0.0
    thetadot: float = 0.0
    seeds: tuple[int, ...] | None = None
    realtime: bool = False
    pushes: tuple[Any, ...] = ()
    hand: Any = None
    hand_channel: str = "cart"
    board_type: str | None = None
    board_id: str | None = None
    watchdog: bool = True
    max_lag: float = 0.005


class Backend(Protocol):
    """A set of ``n`` rigs stepped in lock-step by the run loop.

    The loop calls ``open`` once, then per tick ``read`` (on hardware this waits for the
    board's clock), ``write_volts`` and ``advance``, and always ``close``.
    """

    name: str
    n: int
    #: True if this backend steps many rigs in one call (a sweep is one batch).
    batch: bool
    #: True if the loop is paced by a clock (the board's, or real time).
    paced: bool
    #: True if a person must be asked before each run (a real rig).
    attended: bool
    #: numpy dtype of the raw counts this backend reports ("i8" or "f8").
    counts_dtype: str
    #: where the pendulum encoder was zeroed, one of :data:`POSES`.
    zero_pose: str

    def open(self, rate: float) -> None:
        """Open the device, zero the encoders, write 0 V; ``rate`` in Hz."""

    def read(self) -> Reading:
        """This tick's measurement in SI units (and the raw counts)."""

    def write_volts(self, volts: NDArray) -> bool | None:
        """Apply motor voltages [V], shape ``(n,)`` (not called for a stale reading);
        False if the backend withheld them (the sample grew too old before the write)."""

    def advance(self) -> None:
        """Let one sample period pass (simulate it, or keep the watchdog alive once the
        tick's voltage is written)."""

    def safe_stop(self) -> None:
        """Write 0 V to every rig now; must not raise."""

    def close(self) -> None:
        """0 V and release the device; safe to call more than once."""

    def diagnostics(self) -> dict[str, Any] | None:
        """What the device reported about the run (None: nothing to report)."""

    @classmethod
    def rig_identity(cls, params: dict[str, Any]) -> tuple[str, ...] | None:
        """Which rig a run of this backend was recorded on, from the ``params`` its file
        stores: runs with equal identities are of one rig (None: the file does not say)."""

    #: how two rigs of this backend differ, in words ("real rigs on different boards")
    rig_difference: str


class CountingBackend:
    """The conversion every backend shares: raw counts in, SI units out.

    A subclass sets ``self.rig`` and ``self.zero_pose`` and implements
    :meth:`read_counts`.
    """

    rig: Rig
    zero_pose: str

    def read_counts(self) -> NDArray:  # pragma: no cover - every backend overrides it
        """Encoder counts of this tick, shape ``(n, 2)``: cart, pendulum."""
        raise NotImplementedError

    def read(self) -> Reading:
        """This tick's counts converted to x [m] and theta [rad], with the sample's age
        (:meth:`sample_age`)."""
        counts = self.read_counts()
        x, theta, continuous = counts_to_si(counts, self.rig, self.zero_pose)
        age, stale = self.sample_age()
        return Reading(x, theta, continuous, counts, age, stale)

    def sample_age(self) -> tuple[float, bool]:
        """The age [s] of the sample just read, and whether it is too old to act on
        (a backend not paced by a board: 0 and False)."""
        return 0.0, False

    def diagnostics(self) -> dict[str, Any] | None:
        """Nothing to report by default."""
        return None


def merge_diagnostics(reports: list[dict[str, Any]]) -> dict[str, Any]:
    """What the device reported over several runs of one file, key by key.

    Counts add up; a key named ``max_*`` or ``worst_*`` keeps the largest; an unknown
    count (None) stays unknown; lists join; texts gather (each once); a table (a dict,
    e.g. the watchdog's set-up) is kept once where every run reported the same, else
    the list of the distinct ones.

    Examples
    --------
    >>> merge_diagnostics([{"late_ticks": 2, "max_lag": 0.004, "watchdog": {"timeout": 0.1}},
    ...                    {"late_ticks": 1, "max_lag": 0.002, "watchdog": {"timeout": 0.1}}])
    {'late_ticks': 3, 'max_lag': 0.004, 'watchdog': {'timeout': 0.1}}
    """
    merged: dict[str, Any] = {}
    tables: dict[str, list[dict[str, Any]]] = {}
    for report in reports:
        for key, value in report.items():
            if isinstance(value, dict):
                seen = tables.setdefault(key, [])
                if value not in seen:
                    seen.append(value)
                continue
            if key not in merged:
                merged[key] = value
                continue
            old = merged[key]
            if isinstance(value, list):
                merged[key] = [*old, *value]
            elif isinstance(value, str):
                merged[key] = old if value in old.split("; ") else f"{old}; {value}"
            elif value is None or old is None:
                merged[key] = None
            elif key.startswith(("max_", "worst_")):
                merged[key] = max(old, value)
            else:
                merged[key] = old + value
    for key, seen in tables.items():  # a table every run reported alike is kept once
        merged[key] = seen[0] if len(seen) == 1 else seen
    timed = {"late_ticks", "max_lag", "stale_ticks", "max_lag_allowed"}
    if len(reports) > 1 and timed <= set(merged):  # the summary of the runs together
        merged["summary"] = timing_summary(
            merged["late_ticks"],
            merged["max_lag"],
            merged["stale_ticks"],
            merged["max_lag_allowed"],
        )
    return merged


def timing_summary(late: int, worst: float, stale: int, max_lag: float) -> str:
    """``12 late ticks, worst 9 ms; 4 not acted on (older than 5 ms)``: how the loop kept
    up with the board, for the summary.

    Examples
    --------
    >>> timing_summary(0, 0.00002, 0, 0.005)
    'every sample read as it came (worst 0.02 ms)'
    >>> timing_summary(12, 0.009, 4, 0.005)
    '12 late ticks, worst 9 ms; 4 not acted on (older than 5 ms)'
    """
    if late == 0:
        return f"every sample read as it came (worst {worst * 1000:.2g} ms)"
    text = f"{late} late tick{'s' if late != 1 else ''}, worst {worst * 1000:.3g} ms"
    if stale:
        text += f"; {stale} not acted on (older than {max_lag * 1000:g} ms)"
    return text


def counts_to_si(counts: NDArray, rig: Rig, zero_pose: str) -> tuple[NDArray, NDArray, NDArray]:
    """Convert raw counts ``(n, 2)`` to cart position [m] and pendulum angle [rad].

    With ``zero_pose="hanging"`` the encoder was zeroed with the pendulum hanging, so
    theta = pi + measured angle, wrapped to (-pi, pi].

    Returns
    -------
    x, theta, theta_continuous
        The last is the angle before wrapping.

    Examples
    --------
    >>> from labcli.params import load_params
    >>> rig = load_params().rig
    >>> x, theta, _ = counts_to_si(np.array([[4396.0, 0.0]]), rig, "hanging")
    >>> round(float(x[0]), 4), round(float(theta[0]), 4)
    (0.1, 3.1416)
    """
    x = counts[:, 0] / rig.cart_counts_per_m
    continuous = counts[:, 1] / rig.pendulum_counts_per_rad
    if zero_pose == "hanging":
        continuous = continuous + math.pi
        return x, wrap_angle(continuous), continuous
    return x, continuous, continuous


def wrap_angle(theta: NDArray) -> NDArray:
    """Wrap angles to (-pi, pi] [rad].

    Examples
    --------
    >>> float(wrap_angle(np.array([3 * math.pi / 2]))[0]) == -math.pi / 2
    True
    """
    wrapped = np.mod(np.asarray(theta) + math.pi, 2.0 * math.pi) - math.pi
    return np.where(wrapped == -math.pi, math.pi, wrapped)


def check_pose(pose: str) -> str:
    """``pose`` if it is one of :data:`POSES` (else ValueError)."""
    if pose not in POSES:
        raise ValueError(f"pose must be one of {POSES}, got {pose!r}")
    return pose
