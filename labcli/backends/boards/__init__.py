"""The HIL boards labcli supports, as one table (:data:`BOARDS`).

Each row is what the backend must know to set a board up by its documented rules: how
many analog and digital outputs it has (every one gets a watchdog expiration state, as
QUARC's generated start-up code does), whether it is of the Q8 series (whose expiration
states may only be 0 V and tristate: hil.h, ``hil_watchdog_set_analog_expiration_state``),
and the fastest sampling rate of its default update rate with the card-specific option
that lifts it. The counts come from each board's page of Quanser's HIL SDK documentation
(docs.quanser.com/hil_sdk/documentation/<name>.html). A new board is one row.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Board:
    """What the backend must know about a HIL board.

    Attributes
    ----------
    name
        Board type as HIL.open takes it, e.g. ``q4``.
    analog_outputs
        Number of analog output channels (each needs a watchdog expiration state).
    digital_outputs
        Number of digital output channels (each gets one too).
    dac_range
        Full-scale range of the analog outputs [V] (±).
    q8_series
        Expiration states may only be 0 V (analog) and tristate (digital).
    normal_rate
        The fastest sampling rate [Hz] of the board's default update rate (None: no
        such limit); above it, ``fast_option`` is set with ``set_card_specific_options``.
    fast_option
        The card-specific option for a faster update rate.
    """

    name: str
    analog_outputs: int
    digital_outputs: int
    dac_range: float = 10.0
    q8_series: bool = False
    normal_rate: float | None = None
    fast_option: str | None = None


#: the supported boards by the name Quanser's HIL API uses
BOARDS: dict[str, Board] = {
    b.name: b
    for b in (
        Board("q2_usb", analog_outputs=2, digital_outputs=8),
        Board("q4", analog_outputs=4, digital_outputs=16),
        Board("q8", analog_outputs=8, digital_outputs=32, q8_series=True),
        # "HARDWARE_CLOCK_0 may be used to generate timebases up to 1 kHz when the normal
        # update rate is selected in the board-specific options, or up to 8 kHz when the
        # fast update rate is selected" (Q8-USB page of the HIL SDK)
        Board(
            "q8_usb",
            analog_outputs=8,
            digital_outputs=8,
            q8_series=True,
            normal_rate=1000.0,
            fast_option="update_rate=fast",
        ),
        Board("qpid", analog_outputs=8, digital_outputs=56),
        Board("qpid_e", analog_outputs=8, digital_outputs=56),
    )
}


def board(name: str) -> Board | None:
    """The description of board type ``name`` (``Q8-USB`` is ``q8_usb``), or None for a
    board labcli does not support."""
    return BOARDS.get(name.lower().replace("-", "_"))


def supported() -> str:
    """The supported boards' names, for a message."""
    return ", ".join(BOARDS)
