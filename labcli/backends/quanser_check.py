"""``labcli hardware check``: is the board there, and does each encoder count?

Opens the board, reads both encoders for a couple of seconds while a person moves the
cart and the pendulum by hand, and reports what each encoder saw and in which direction
it counted. The motor is never driven: the only voltage ever written is 0 V.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from labcli.params import Params


@dataclass
class EncoderReport:
    """What one encoder did during the check."""

    name: str
    channel: int
    first: int
    last: int
    low: int
    high: int

    @property
    def counting(self) -> bool:
        """True if the encoder changed at all."""
        return self.high != self.low

    @property
    def direction(self) -> str:
        """``up``, ``down`` or ``none``: the net change from first to last."""
        if self.last > self.first:
            return "up"
        return "down" if self.last < self.first else "none"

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
        }


def check_hardware(
    params: Params,
    duration: float = 2.0,
    rate: float = 200.0,
    board_type: str | None = None,
    board_id: str | None = None,
) -> list[EncoderReport]:
    """Read both encoders for ``duration`` seconds [s] at ``rate`` [Hz]; write only 0 V."""
    from labcli.backends.quanser import QuanserBackend

    backend = QuanserBackend(params, pose="upright", board_type=board_type, board_id=board_id)
    backend.open(rate)
    samples = []
    try:
        for _ in range(max(1, int(round(duration * rate)))):
            samples.append(backend.read_counts()[0].copy())
            backend.write_volts(np.zeros(1))
            backend.advance()
    finally:
        backend.close()
    counts = np.array(samples)
    rig = params.rig
    return [
        EncoderReport(
            name,
            ch,
            int(counts[0, i]),
            int(counts[-1, i]),
            int(counts[:, i].min()),
            int(counts[:, i].max()),
        )
        for i, (name, ch) in enumerate(
            (("cart", rig.cart_encoder_channel), ("pendulum", rig.pendulum_encoder_channel))
        )
    ]
