"""How far a balancing cart may still coast once stopped: the pendulum's push.

The supervisor stops a cart at 0 V where its rest point, by the cart's own braking
(:func:`~labcli.params.coast_distance`), would pass ``rig.coast_limit``. A pendulum on the
cart pushes it on as it falls: after a stop of lqr at three times the amplifier's gain with
a hand on the pendulum, the cart hit the end stop. The balancing labs' supervisor therefore
stops that much sooner: :func:`pendulum_push` is the farthest the model's cart coasts at
0 V beyond its own braking, from the worst swing the supervisor lets a balancing run have
(the pendulum at ``rig.pendulum_fallen_angle`` either way, falling at up to the
rate a fall from upright reaches there), over cart speeds up to the fastest the voltage limit gives.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache
from typing import Any

import numpy as np

#: how long the coast is followed [s] (the cart's braking time is about 0.1 s; the
#: pendulum's fall from the supervisor's angle takes about half a second)
HORIZON = 1.0
#: the rate of the simulation [Hz]
RATE = 500.0
#: cart speeds followed, as shares of the fastest
SPEEDS = (-1.0, -0.5, 0.0, 0.5, 1.0)


def pendulum_push(params: Any) -> float:
    """The margin [m] a balancing run's supervisor keeps inside ``rig.coast_limit`` for
    the pendulum's push on a coasting cart (0 when none adds to the cart's own coast);
    computed once per rig on the simulator's model."""
    p, s, r = params.plant, params.sim, params.rig
    key = (
        tuple(float(v) for v in dataclasses.astuple(p) if isinstance(v, int | float)),
        tuple(float(v) for v in dataclasses.astuple(s) if isinstance(v, int | float)),
        float(r.pendulum_fallen_angle),
        float(r.vmax),
        float(r.braking_time),
        float(r.braking_friction),
    )
    return _push(key, params)


@lru_cache(maxsize=16)
def _push(key: tuple, params: Any) -> float:  # the key holds what the answer depends on
    from labcli.backends import model_backend
    from labcli.backends.base import BackendRequest
    from labcli.params import coast_distance

    rig = params.rig
    quiet = dataclasses.replace(
        params.sim,
        cart_noise_counts=0.0,
        pendulum_noise_counts=0.0,
        end_stops=False,
    )
    model = params.replace(sim=quiet)
    top = _top_speed(model)
    angle = float(rig.pendulum_fallen_angle)
    # the rate a pendulum falling from upright has at that angle: the supervisor stops a
    # balancing run once the pendulum is past it, falling
    fall = math.sqrt(
        2.0 * float(params.plant.g) * (1.0 - math.cos(angle)) / float(params.plant.Lp) * 1.5
    )
    starts = [
        (v * top, side * angle, w * fall * side)
        for v in SPEEDS
        for side in (-1.0, 1.0)
        for w in (0.0, 0.5, 1.0)
    ]
    n = len(starts)
    from labcli import jit

    jit.use_for(n * HORIZON * RATE * jit.INTEGRATOR_TICK)
    backend = model_backend(BackendRequest(params=model, n=n, pose="upright"))
    backend.open(RATE)
    state = backend.state
    for i, (v, theta, w) in enumerate(starts):
        state[i] = (0.0, v, theta, w)
    zero = np.zeros(n)
    farthest = np.zeros(n)
    for _ in range(int(HORIZON * RATE)):
        backend.read()
        backend.write_volts(zero)
        backend.advance()
        farthest = np.maximum(farthest, np.abs(backend.state[:, 0]))
    backend.close()
    own = np.abs(
        coast_distance(np.array([v for v, _, _ in starts]), rig.braking_time, rig.braking_friction)
    )
    return float(max(0.0, np.max(farthest - own)))


def _top_speed(params: Any) -> float:
    """The cart's speed after 1 s at ``rig.vmax`` [m/s] on the simulator (the cart
    alone, from rest)."""
    from labcli.backends import model_backend
    from labcli.backends.base import BackendRequest

    backend = model_backend(BackendRequest(params=params, n=1, pose="absent"))
    backend.open(RATE)
    volts = np.full(1, float(params.rig.vmax))
    for _ in range(int(RATE)):
        backend.read()
        backend.write_volts(volts)
        backend.advance()
    speed = float(abs(backend.state[0, 1]))
    backend.close()
    return speed
