"""Centring the cart on the track before a run, on a rig whose encoder has no absolute zero.

The IP02's cart encoder counts from wherever the board was opened: a cart nobody centred
runs its lab off centre, into an end stop. :func:`centre_cart` finds where the cart is by
the one place the track marks: it drives the cart gently toward -x until it stops
against the end stop (:data:`CREEP_VOLTS`, about a quarter of its top speed), then
drives it ``plant.half_track`` back, to the centre, with a clipped PD position loop, and
leaves it there at 0 V. The run that follows zeroes its encoder there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from labcli.errors import RunAborted
from labcli.params import Params

#: the voltage the cart creeps at toward the end stop, and moves back with at most [V]
CREEP_VOLTS = 1.2
#: the loop's rate [Hz]
RATE = 500.0
#: a cart that moved less than this [m] for :data:`STILL_TIME` [s] has stopped
STILL_BAND, STILL_TIME = 5e-4, 0.25
#: how close to the centre is centred [m]
TOLERANCE = 0.005
#: the position loop back to the centre: [V/m] and [V s/m]
KP, KD = 150.0, 8.0
#: the longest each stage may take [s]
STAGE_TIME = 8.0


@dataclass
class Centring:
    """Where the cart was, and where it was left.

    Attributes
    ----------
    start
        Where the cart was when the move began [m from the track's centre].
    error
        Where it was left [m from the centre].
    seconds
        How long the move took [s].
    """

    start: float
    error: float
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"start": self.start, "error": self.error, "seconds": self.seconds}


def centre_cart(backend: Any, params: Params) -> Centring:
    """Drive the cart of an opened one-rig ``backend`` to the track's centre (see the
    module docstring); 0 V on every way out. The backend stays open (its caller closes
    it).

    Raises
    ------
    RunAborted
        If the cart does not stop against an end stop, or does not reach the centre, in
        :data:`STAGE_TIME` seconds (the amplifier off, the cart blocked).
    """
    half = params.plant.half_track
    k = 0
    still = max(2, round(STILL_TIME * RATE))
    xs: list[float] = []

    def tick(volts: float) -> float:
        nonlocal k
        x = float(backend.read().x[0])
        xs.append(x)
        backend.write_volts(np.array([volts]))
        backend.advance()
        k += 1
        return x

    try:
        start = tick(0.0)
        for _ in range(round(STAGE_TIME * RATE)):
            tick(-CREEP_VOLTS)
            recent = xs[-still:]
            if len(xs) > still and max(recent) - min(recent) < STILL_BAND:
                break
        else:
            raise RunAborted(
                f"centring: the cart did not stop against the -x end stop within "
                f"{STAGE_TIME:g} s at {CREEP_VOLTS:g} V (is the amplifier on? is the motor "
                "wired as rig.motor_sign says?)"
            )
        stop = xs[-1]
        target = stop + half
        velocity = 0.0
        settled = 0
        for _ in range(round(STAGE_TIME * RATE)):
            error = target - xs[-1]
            volts = float(np.clip(KP * error - KD * velocity, -CREEP_VOLTS, CREEP_VOLTS))
            x = tick(volts)
            velocity = 0.8 * velocity + 0.2 * (x - xs[-2]) * RATE
            settled = settled + 1 if abs(target - x) < TOLERANCE and abs(velocity) < 0.01 else 0
            if settled >= still:
                break
        else:
            raise RunAborted(
                f"centring: the cart did not come to rest within {TOLERANCE * 1000:g} mm of "
                f"the centre in {STAGE_TIME:g} s (it is {(xs[-1] - target) * 1000:+.0f} mm "
                "from it)"
            )
        tick(0.0)
        return Centring(start=start - stop - half, error=xs[-1] - target, seconds=k / RATE)
    finally:
        backend.safe_stop()
