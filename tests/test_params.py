import dataclasses
import math
import tomllib
from dataclasses import asdict

import pytest

from labcli.errors import ParamsError
from labcli.params import (
    COAST_MARGIN,
    coast_distance,
    dump_params,
    equivalent_mass,
    load_params,
    model_braking_time,
)
from labcli.resources import params_path


def test_shipped_parameters_hold_the_lab_book_values(params):
    p = params.plant
    assert (p.M, p.r, p.Rm, p.Kt, p.Km, p.Kg, p.Jm) == (
        0.94,
        6.36e-3,
        2.6,
        7.67e-3,
        7.67e-3,
        3.71,
        3.9e-7,
    )
    assert (p.m, p.Lp, p.g, p.r_pp, p.track_length) == (0.230, 0.3302, 9.81, 0.01482975, 0.814)
    assert p.nominal_counts_per_m == pytest.approx(43959, abs=1)
    assert p.nominal_counts_per_rad == pytest.approx(651.9, abs=0.05)
    rig = params.rig
    assert rig.board_type == "q4" and rig.board_id == "0"
    assert rig.cart_encoder_channel == 0 and rig.pendulum_encoder_channel == 1
    assert rig.motor_output_channel == 0 and rig.amplifier_gain == 1.0
    assert rig.cart_counts_per_m > 0 and rig.pendulum_counts_per_rad < 0  # LABBOOK wiring
    assert rig.vmax == 6.0
    assert rig.track_limit < p.half_track


def test_ideal_rig_has_every_realism_term_off(ideal, params):
    s = ideal.sim
    assert s.cart_viscous_damping == s.cart_coulomb_friction == s.cart_static_friction == 0
    assert s.pivot_damping == 0 and s.actuation_delay == 0
    assert s.cart_noise_counts == s.pendulum_noise_counts == 0
    assert not (s.encoder_quantisation or s.output_saturation or s.end_stops)
    assert ideal.plant == params.plant
    # the rig is the same but for how its cart brakes: the ideal has no friction
    same = {k: getattr(params.rig, k) for k in ("braking_time", "braking_friction")}
    assert dataclasses.replace(ideal.rig, **same) == params.rig
    assert ideal.rig.braking_time > params.rig.braking_time and ideal.rig.braking_friction == 0


def test_derived_values(params):
    p = params.plant
    assert p.a == pytest.approx(1 / (0.94 + 0.230 / 4 + 3.71**2 * 3.9e-7 / 6.36e-3**2))
    assert p.pendulum_inertia == pytest.approx(4 / 3 * 0.23 * 0.3302**2)


def _write(tmp_path, text):
    f = tmp_path / "p.toml"
    f.write_text(text)
    return f


def test_unknown_key_names_the_key_and_file(tmp_path):
    text = params_path().read_text().replace("[sim]\n", "[sim]\nwind = 3.0\n")
    f = _write(tmp_path, text)
    with pytest.raises(ParamsError, match=r"p\.toml: unknown key sim\.wind"):
        load_params(f)


def test_missing_key(tmp_path):
    lines = [ln for ln in params_path().read_text().splitlines() if not ln.startswith("Kg ")]
    f = _write(tmp_path, "\n".join(lines))
    with pytest.raises(ParamsError, match=r"p\.toml: missing key plant\.Kg"):
        load_params(f)


def test_wrong_type(tmp_path):
    text = params_path().read_text().replace("M = { value = 0.94", 'M = { value = "heavy"')
    with pytest.raises(ParamsError, match=r"plant\.M must be a finite number, got 'heavy'"):
        load_params(_write(tmp_path, text))


def test_wrong_unit_is_caught(tmp_path):
    text = (
        params_path()
        .read_text()
        .replace('value = 0.3302, unit = "m"', 'value = 33.02, unit = "cm"')
    )
    with pytest.raises(ParamsError, match=r"plant\.Lp is in 'cm', expected 'm'"):
        load_params(_write(tmp_path, text))


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ParamsError, match="does not exist"):
        load_params(tmp_path / "nope.toml")
    with pytest.raises(ParamsError, match="not valid TOML"):
        load_params(_write(tmp_path, "[plant\n"))


def test_dump_round_trips(tmp_path, params):
    f = _write(tmp_path, dump_params(params))
    again = load_params(f)
    assert again.plant == params.plant and again.rig == params.rig and again.sim == params.sim
    assert math.isclose(again.plant.Jm, 3.9e-7)


@pytest.mark.parametrize(
    ("name", "speed", "coast"), [("ip02", 0.84, 78), ("ip02-ideal", 1.34, 187)]
)
def test_the_coast_limit_leaves_the_braking_distance_from_full_speed(name, speed, coast):
    """The figures in rig.coast_limit's source are the simulator's: the cart's full speed
    at 6 V and how far it coasts from there at 0 V; the braking bound the supervisor
    uses (braking_time, braking_friction) is that distance, so a cart at full speed is
    stopped where it still comes to rest inside the coast limit, short of the end stop."""
    import numpy as np

    from labcli.backends.sim import SimBackend, Start

    p = load_params(name)
    free = p.replace(sim=dataclasses.replace(p.sim, end_stops=False))
    sim = SimBackend(free, start=Start(x=-5.0))
    sim.open(1000.0)
    for volts, ticks in ((6.0, 4000), (0.0, 0)):
        for _ in range(ticks):
            sim.read()
            sim.write_volts(np.array([volts]))
            sim.advance()
    top, start = float(sim.state[0, 1]), float(sim.state[0, 0])
    for _ in range(4000):
        sim.read()
        sim.write_volts(np.zeros(1))
        sim.advance()
    coasted = float(sim.state[0, 0]) - start
    rig = p.rig
    bound = coast_distance(top, rig.braking_time, rig.braking_friction)
    assert top == pytest.approx(speed, abs=0.005) and coasted * 1000 == pytest.approx(
        coast, abs=0.5
    )
    assert bound >= coasted - 1e-4  # the supervisor's braking never promises a shorter coast
    stopped_by = rig.coast_limit - bound  # where a cart at full speed is stopped
    assert stopped_by + coasted <= rig.coast_limit + 1e-4 < p.plant.half_track
    source = tomllib.loads(params_path(name).read_text())["rig"]["coast_limit"]["source"]
    for figure in (f"{speed:.2f} m/s", f"{coast:.0f} mm", f"{stopped_by:.3f} m"):
        assert figure in source, figure


def test_a_written_file_leaves_the_braking_keys_to_follow_the_friction(tmp_path, params):
    """braking_time and braking_friction follow [sim]'s friction (a fitted rig's, say):
    a file written by labcli leaves them out, so that a changed friction moves them."""
    text = dump_params(params)
    lines = [line.split(" = ")[0] for line in text.splitlines()]
    assert "braking_time" not in lines and "braking_friction" not in lines
    assert "coast_limit = { value = 0.397," in text  # the shipped file sets it: kept
    stiffer = text.replace(
        "cart_coulomb_friction = { value = 0.45,", "cart_coulomb_friction = { value = 0.9,"
    )
    (tmp_path / "stiffer.toml").write_text(stiffer)
    loaded = load_params(tmp_path / "stiffer.toml")
    assert loaded.rig.braking_friction == pytest.approx(2 * params.rig.braking_friction)


@pytest.mark.parametrize(
    ("key", "section", "change", "expected"),
    [
        (
            "braking_time",
            "sim",
            {"cart_viscous_damping": 0.8},
            lambda p: model_braking_time(p.plant, 0.8),
        ),
        (
            "braking_friction",
            "sim",
            {"cart_coulomb_friction": 0.15},
            lambda p: 0.15 / equivalent_mass(p.plant),
        ),
        ("coast_limit", "plant", {"track_length": 0.7}, lambda p: 0.35 - COAST_MARGIN),
    ],
)
def test_each_derived_key_follows_its_source_and_a_set_one_is_kept(
    params, key, section, change, expected
):
    """Issue 37 point 2: every derived rig key moves with the key it derives from when a
    section is replaced (a fit's, an edit's); one the rig sets to its own value stays."""
    new = getattr(params, section).__class__(**{**asdict(getattr(params, section)), **change})
    moved = params.refitted(**{section: new})
    assert getattr(moved.rig, key) == pytest.approx(expected(moved))
    assert getattr(moved.rig, key) != pytest.approx(getattr(params.rig, key))
    own = params.replace(rig=dataclasses.replace(params.rig, **{key: 0.123}))
    assert getattr(own.refitted(**{section: new}).rig, key) == 0.123
    # a model variant of the same rig (the ideal prediction's) keeps the rig's safety keys
    assert getattr(params.replace(**{section: new}).rig, key) == getattr(params.rig, key)


def test_a_fitted_friction_brings_its_coast_into_the_written_file(tmp_path, params):
    """The issue's rig: 0.15 N Coulomb friction and 0.8 N s/m viscous damping coast
    97.4 mm from 0.84 m/s at 0 V; the file written for it predicts the same coast (the
    base's braking values gave 77.8 mm, a stop 20 mm too late)."""
    sim = dataclasses.replace(params.sim, cart_coulomb_friction=0.15, cart_viscous_damping=0.8)
    (tmp_path / "fitted.toml").write_text(dump_params(params.refitted(sim=sim)))
    rig = load_params(tmp_path / "fitted.toml").rig
    coast = coast_distance(0.84, rig.braking_time, rig.braking_friction)
    assert coast == pytest.approx(0.0974, abs=5e-4)
    assert coast_distance(0.84, params.rig.braking_time, params.rig.braking_friction) == (
        pytest.approx(0.0778, abs=5e-4)
    )


def test_a_file_nested_too_deep_is_one_line(tmp_path):
    """Issue 37 point 6: a TOML nested 50,000 deep is refused, not a RecursionError."""
    (tmp_path / "deep.toml").write_text("a = " + "[" * 50000 + "]" * 50000 + "\n")
    with pytest.raises(ParamsError, match="is not a parameter file: its tables nest too deep"):
        load_params(tmp_path / "deep.toml")


def _with_interval(tmp_path, interval: str) -> str:
    text = (
        params_path("ip02")
        .read_text()
        .replace(
            'actuator_gain = { value = 1.375, unit = "V/V",',
            f'actuator_gain = {{ value = 1.375, unit = "V/V", interval = {interval},',
        )
    )
    (tmp_path / "spread.toml").write_text(text)
    return str(tmp_path / "spread.toml")


def test_a_key_carries_its_interval_and_every_writer_keeps_it(tmp_path):
    """Issue 39: ``interval = [low, high]`` in a key's table is what is not known about
    it; it is read, written back by labcli, and read again the same."""
    p = load_params(_with_interval(tmp_path, "[1.2, 1.6]"))
    assert p.intervals == {"sim.actuator_gain": (1.2, 1.6)}
    (tmp_path / "again.toml").write_text(dump_params(p))
    assert load_params(tmp_path / "again.toml").intervals == p.intervals
    moved = p.refitted(sim=dataclasses.replace(p.sim, cart_coulomb_friction=0.3))
    assert moved.intervals == p.intervals and load_params().intervals == {}


@pytest.mark.parametrize(
    ("interval", "message"),
    [
        ("[1.4, 1.6]", "sim.actuator_gain's interval [1.4, 1.6] must hold its value 1.375"),
        ("[1.6, 1.2]", "sim.actuator_gain's interval [1.6, 1.2] must hold its value 1.375"),
        ("[1.2]", "sim.actuator_gain's interval must be [low, high], two numbers"),
        ('["a", 2]', "sim.actuator_gain's interval must be [low, high], two numbers"),
        ("[0, 2]", "sim.actuator_gain's interval [0, 2] must lie in (0, 10]"),
    ],
)
def test_a_bad_interval_is_one_line(tmp_path, interval, message):
    with pytest.raises(ParamsError) as caught:
        load_params(_with_interval(tmp_path, interval))
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_parse_params_checks_text_as_load_params_checks_a_file():
    """A writer checks what it is about to write: the same keys, the same refusals."""
    from labcli.params import ParamsError, parse_params

    text = dump_params(load_params())
    assert parse_params(text).to_dict() == load_params().to_dict()
    bad = text.replace("vmax = { value = 6.0,", "vmax = { value = 60.0,")
    with pytest.raises(ParamsError, match=r"^new\.toml: rig\.vmax = 60 V needs"):
        parse_params(bad, "new.toml")
