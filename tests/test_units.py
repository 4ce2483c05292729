import math

import pytest

from labcli import units
from labcli.errors import UsageError


@pytest.mark.parametrize(
    ("text", "kind", "expected"),
    [
        ("0.15m", units.LENGTH, 0.15),
        ("15cm", units.LENGTH, 0.15),
        ("11in", units.LENGTH, 0.2794),
        ("0.15", units.LENGTH, 0.15),
        ("3s", units.TIME, 3.0),
        ("500ms", units.TIME, 0.5),
        ("15deg", units.ANGLE, math.radians(15)),
        ("2rad/s", units.ANGULAR_FREQUENCY, 2.0),
        ("1Hz", units.ANGULAR_FREQUENCY, 2 * math.pi),
        ("1Hz", units.FREQUENCY, 1.0),
        ("1kHz", units.FREQUENCY, 1000.0),
        ("4.5%", units.RATIO, 0.045),
        ("-1s", units.TIME, -1.0),
        ("1e-3m", units.LENGTH, 1e-3),
    ],
)
def test_parse_quantity_returns_si(text, kind, expected):
    assert units.parse_quantity(text, kind) == pytest.approx(expected)


@pytest.mark.parametrize("text", ["0.5furlong", "abc", "", "11xyz", "m"])
def test_bad_quantity_names_what_is_accepted(text):
    with pytest.raises(UsageError) as err:
        units.parse_quantity(text, units.LENGTH)
    assert "m, cm, mm, in" in str(err.value)


def test_range_is_inclusive_and_exact_on_the_grid():
    grid = units.parse_range("1:20:0.1")
    assert len(grid) == 191
    assert grid[0] == 1.0 and grid[-1] == 20.0
    assert 16.2 in grid


def test_list_shares_a_trailing_unit():
    assert units.parse_list("1,2,5rad/s", units.ANGULAR_FREQUENCY) == [1.0, 2.0, 5.0]
    assert units.parse_list("10,20cm", units.LENGTH) == pytest.approx([0.1, 0.2])


@pytest.mark.parametrize("text", ["5:1:0.1", "1:5:0", "1:5", "1:2:3:4"])
def test_bad_range(text):
    with pytest.raises(UsageError):
        units.parse_range(text)
