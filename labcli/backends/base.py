"""The interface every backend offers the runner."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from numpy.typing import NDArray


class Backend(Protocol):
    """A set of ``n`` rigs stepped in lock-step by the runner.

    The runner calls ``open`` once, then per tick ``read_counts`` (on hardware this waits
    for the board's clock), ``write_volts`` and ``advance``, and always ``close``.
    """

    name: str
    n: int
    #: numpy dtype of the raw counts this backend reports ("i8" or "f8").
    counts_dtype: str

    def open(self, rate: float) -> None:
        """Open the device, zero the encoders, write 0 V; ``rate`` in Hz."""

    def read_counts(self) -> NDArray:
        """Encoder counts of this tick, shape ``(n, 2)``: cart, pendulum."""

    def write_volts(self, volts: NDArray) -> None:
        """Apply motor voltages [V], shape ``(n,)``."""

    def advance(self) -> None:
        """Let one sample period pass (simulate it, or keep the watchdog alive)."""

    def safe_stop(self) -> None:
        """Write 0 V to every rig now; must not raise."""

    def close(self) -> None:
        """0 V and release the device; safe to call more than once."""
