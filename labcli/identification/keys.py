"""The keys identify can fit: where each lives, its search range, its unit, and which
experiment determines it.

The motor's constants (Kt, Km, Kg, r, Rm) are not here: from motion alone only their
combinations (the force per volt, the back-EMF damping) are seen, and
``sim.actuator_gain`` and ``sim.cart_viscous_damping`` carry those.
"""

from __future__ import annotations

from dataclasses import dataclass

from labcli.errors import UsageError


@dataclass(frozen=True)
class Key:
    """One fittable key.

    Attributes
    ----------
    name
        ``section.key`` as in a params file.
    stage
        ``cart`` (fitted to the cart's motion) or ``pendulum`` (to the swing, with the
        cart's keys fixed).
    low, high
        The search range (SI units; ticks for the delay).
    unit
        The key's unit in the params file.
    physical_low
        True if ``low`` is the key's physical bound (0 friction), not only the search's:
        a value there is an answer, not a sign that the search ran out of room.
    meaning
        What the key is, physically.
    experiment
        The run that determines it.
    """

    name: str
    stage: str
    low: float
    high: float
    unit: str
    physical_low: bool
    meaning: str
    experiment: str


KEYS: dict[str, Key] = {
    k.name: k
    for k in (
        Key(
            "rig.motor_sign", "cart", -1, 1, "", True,
            "+1, or -1 if a positive voltage moves the cart toward -x",
            "any run where the cart moves",
        ),
        Key(
            "sim.actuation_delay", "cart", 0, 15, "s", True,
            "time between writing a voltage and the motor seeing it (whole ticks)",
            "a chirp or PRBS in a weak position loop",
        ),
        Key(
            "sim.actuator_gain", "cart", 0.2, 5.0, "V/V", False,
            "true motor volts per volt commanded, over the model's (the amplifier and the "
            "motor's force per volt together)",
            "braked steps of several sizes",
        ),
        Key(
            "sim.cart_viscous_damping", "cart", 0.0, 40.0, "N*s/m", True,
            "friction on the cart proportional to its speed, beyond the motor's back-EMF",
            "steps of several sizes, reaching different speeds",
        ),
        Key(
            "sim.cart_coulomb_friction", "cart", 0.0, 5.0, "N", True,
            "the constant friction force opposing a moving cart",
            "slow voltage ramps and plateaus both ways",
        ),
        Key(
            "sim.cart_static_friction", "cart", 0.0, 5.0, "N", True,
            "the force a cart at rest needs to start moving (never below the Coulomb "
            "friction; fitted as the excess over it)",
            "slow voltage ramps from rest both ways",
        ),
        Key(
            "sim.amplifier_limit", "cart", 0.5, 24.0, "V", False,
            "the largest voltage the amplifier delivers to the motor",
            "a braked step at the voltage limit",
        ),
        Key(
            "plant.Lp", "pendulum", 0.05, 1.5, "m", False,
            "the effective pivot to centre-of-mass length, as the swing's frequency gives it",
            "a free swing from a small angle with the cart held",
        ),
        Key(
            "sim.pivot_damping", "pendulum", 0.0, 0.05, "N*m*s/rad", True,
            "viscous damping at the pendulum's pivot (how fast a swing dies out)",
            "a free swing from a small angle with the cart held",
        ),
    )
}  # fmt: skip

CART_KEYS = tuple(k for k, v in KEYS.items() if v.stage == "cart")
PENDULUM_KEYS = tuple(k for k, v in KEYS.items() if v.stage == "pendulum")


def parse_fit(text: str) -> tuple[str, ...] | None:
    """``--fit``: ``auto`` (None: identify picks what the runs determine) or a list of
    keys; a name that is not a fittable key is refused naming them.

    Examples
    --------
    >>> parse_fit("auto") is None
    True
    >>> parse_fit("sim.actuator_gain, sim.cart_viscous_damping")
    ('sim.actuator_gain', 'sim.cart_viscous_damping')
    """
    text = text.strip()
    if text == "auto":
        return None
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise UsageError("--fit: give auto or keys, e.g. sim.actuator_gain,sim.actuation_delay")
    for name in names:
        if name not in KEYS:
            raise UsageError(
                f"--fit: {name!r} is not a key identify fits; use auto or some of "
                + ", ".join(KEYS)
            )
    return tuple(dict.fromkeys(names))
