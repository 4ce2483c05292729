"""The HIL boards labcli knows: one module per board type, each defining ``BOARD``.

A new board type is one file here (copy ``q4.py``); :func:`board` finds it by the name
Quanser's HIL API uses (``q4``, ``q8_usb``, ...). The facts come from the board's
user manual and QUARC's generated start-up code for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module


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
        Number of digital output channels.
    dac_range
        Full-scale range of the analog outputs [V] (±).
    """

    name: str
    analog_outputs: int
    digital_outputs: int
    dac_range: float


def board(name: str) -> Board | None:
    """The description of board type ``name``, or None for a board labcli does not know."""
    module = name.lower().replace("-", "_")
    if not module.isidentifier():
        return None
    try:
        return import_module(f"{__name__}.{module}").BOARD
    except ModuleNotFoundError:
        return None
