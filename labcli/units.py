"""Quantities with units, as typed on the command line.

A value is a number followed by an optional unit (``0.15m``, ``15cm``, ``11in``, ``3s``,
``500ms``, ``15deg``, ``2rad/s``, ``1Hz``, ``4.5%``). A bare number is read in SI units
(a ratio for percentages). Every parser returns the SI value.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from labcli.errors import UsageError

_NUMBER = re.compile(r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*([^\s\d].*?)?\s*$")


@dataclass(frozen=True)
class Kind:
    """A physical kind of quantity: its name, SI unit and accepted units."""

    name: str
    si_unit: str
    factors: dict[str, float]
    example: str

    def accepted(self) -> str:
        """List the accepted unit names, for error messages."""
        return ", ".join(self.factors)


LENGTH = Kind(
    "length", "m", {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254, "ft": 0.3048}, "0.15m"
)
TIME = Kind("time", "s", {"s": 1.0, "ms": 1e-3, "min": 60.0}, "3s")
ANGLE = Kind("angle", "rad", {"rad": 1.0, "deg": math.pi / 180.0}, "15deg")
ANGULAR_FREQUENCY = Kind(
    "angular frequency", "rad/s", {"rad/s": 1.0, "Hz": 2.0 * math.pi}, "2rad/s"
)
FREQUENCY = Kind("frequency", "Hz", {"Hz": 1.0, "kHz": 1e3, "rad/s": 1.0 / (2.0 * math.pi)}, "1Hz")
VOLTAGE = Kind("voltage", "V", {"V": 1.0, "mV": 1e-3}, "6V")
RATIO = Kind("ratio", "", {"%": 1e-2}, "4.5%")
NUMBER = Kind("number", "", {}, "16.2")

_ALIASES = {"hz": "Hz", "khz": "kHz", "v": "V", "mv": "mV", "inch": "in", "sec": "s"}


#: the largest magnitude any quantity may have (a larger one is a typo, or an attack)
MAX_MAGNITUDE = 1e9
#: the most values a list or range may hold
MAX_VALUES = 10_000


def parse_quantity(text: str, kind: Kind) -> float:
    """Parse ``text`` as a quantity of ``kind`` and return its SI value.

    Parameters
    ----------
    text
        A number with an optional unit, e.g. ``"15cm"``; a bare number is SI.
    kind
        The kind of quantity expected.

    Returns
    -------
    float
        The value in SI units (a fraction for ratios).

    Raises
    ------
    UsageError
        If the text is not a number followed by one of the kind's units.

    Examples
    --------
    >>> parse_quantity("15cm", LENGTH)
    0.15
    >>> parse_quantity("11in", LENGTH)
    0.2794
    >>> parse_quantity("500ms", TIME)
    0.5
    """
    match = _NUMBER.match(str(text))
    if match is None:
        raise UsageError(_expectation(text, kind))
    value = float(match.group(1))
    unit = match.group(2)
    if unit is not None:
        unit = _ALIASES.get(unit.lower(), unit) if unit not in kind.factors else unit
        if unit not in kind.factors:
            raise UsageError(_expectation(text, kind))
        value *= kind.factors[unit]
    if not math.isfinite(value) or abs(value) > MAX_MAGNITUDE:
        raise UsageError(
            f"{text!r} is not a usable {kind.name}: give a finite number of at most "
            f"{MAX_MAGNITUDE:g} in size (e.g. {kind.example})"
        )
    return value


def _expectation(text: str, kind: Kind) -> str:
    if not kind.factors:
        return f"{text!r} is not a number (e.g. {kind.example})"
    return (
        f"{text!r} is not a {kind.name}; give a number with one of the units "
        f"{kind.accepted()} (e.g. {kind.example}), a bare number is {kind.si_unit or 'a ratio'}"
    )


def parse_list(text: str, kind: Kind) -> list[float]:
    """Parse a comma-separated list of quantities, e.g. ``"1,2,5rad/s"``.

    A unit written only on the last item applies to every item.

    Examples
    --------
    >>> parse_list("1,2,5Hz", FREQUENCY)
    [1.0, 2.0, 5.0]
    >>> [round(v, 4) for v in parse_list("90,180deg", ANGLE)]
    [1.5708, 3.1416]
    """
    items = [item.strip() for item in str(text).split(",")]
    if any(items) and not all(items):
        raise UsageError(
            f"{text!r} has an empty item; give the values separated by single commas, e.g. 1,2,5"
        )
    items = [item for item in items if item]
    if len(items) > MAX_VALUES:
        raise UsageError(f"{len(items):,} values given; a list holds at most {MAX_VALUES:,}")
    if not items:
        raise UsageError(f"{text!r} is empty; give one or more values separated by commas")
    last = _NUMBER.match(items[-1])
    shared_unit = last.group(2) if last is not None else None
    out = []
    for item in items:
        bare = _NUMBER.match(item)
        if bare is not None and bare.group(2) is None and shared_unit is not None:
            item = item + shared_unit
        out.append(parse_quantity(item, kind))
    return out


def parse_band(text: str, kind: Kind = NUMBER) -> tuple[float, float]:
    """Parse ``low:high`` into two increasing positive values; a bare ``low`` takes the
    unit written after ``high``.

    Examples
    --------
    >>> parse_band("0.5:20rad/s", ANGULAR_FREQUENCY)
    (0.5, 20.0)
    >>> [round(v, 4) for v in parse_band("1:5Hz", ANGULAR_FREQUENCY)]
    [6.2832, 31.4159]
    """
    parts = str(text).split(":")
    if len(parts) != 2:
        raise UsageError(f"{text!r} is not a band; write low:high, e.g. {_band_example(kind)}")
    low, high = (p.strip() for p in parts)
    unit = re.sub(r"^[-+0-9.eE]+", "", high)
    if unit and re.fullmatch(r"[-+0-9.eE]+", low):
        low += unit
    lo, hi = parse_quantity(low, kind), parse_quantity(high, kind)
    if not 0 < lo < hi:
        raise UsageError(
            f"{text!r}: the band's low end must be positive and below its high end, "
            f"e.g. {_band_example(kind)}"
        )
    return lo, hi


def _band_example(kind: Kind) -> str:
    return f"0.5:20{kind.si_unit}" if kind.si_unit else "0.5:20"


def parse_range(text: str, kind: Kind = NUMBER) -> list[float]:
    """Parse ``start:stop:step`` (inclusive of ``stop``) or a comma list into values.

    Examples
    --------
    >>> parse_range("1:2:0.5")
    [1.0, 1.5, 2.0]
    """
    text = str(text)
    if ":" not in text:
        return parse_list(text, kind)
    parts = text.split(":")
    if len(parts) != 3:
        raise UsageError(f"{text!r} is not a range; write start:stop:step, e.g. 1:20:0.1")
    start, stop, step = (parse_quantity(p, kind) for p in parts)
    if step <= 0:
        raise UsageError(f"{text!r}: the step must be positive, e.g. 1:20:0.1")
    if stop < start:
        raise UsageError(f"{text!r}: the start must not exceed the stop, e.g. 1:20:0.1")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > MAX_VALUES:
        raise UsageError(
            f"{text!r} holds {count:,} values; a range holds at most {MAX_VALUES:,} "
            "(use a larger step)"
        )
    # Round to the step's decimals so that 16.2 on a 0.1 grid is exactly 16.2.
    decimals = max(0, -int(math.floor(math.log10(step))) + 6)
    return [round(start + i * step, decimals) for i in range(count)]
