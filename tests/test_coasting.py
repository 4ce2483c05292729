"""labcli.coasting: the pendulum's push a balancing cart's supervisor keeps room for."""

from __future__ import annotations


def test_the_pendulum_push_is_what_the_model_coasts_beyond_the_cart_alone(params):
    """The margin is the model's: at the supervisor's angle, falling, the cart at up to
    its top speed coasts this much beyond its own braking (84 mm on the course's rig);
    a lighter pendulum pushes less."""
    import dataclasses

    from labcli.coasting import pendulum_push

    push = pendulum_push(params)
    assert 0.05 < push < 0.12
    light = params.replace(plant=dataclasses.replace(params.plant, m=0.05))
    assert pendulum_push(light) < push / 2
