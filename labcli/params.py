"""Plant, rig and simulator parameters: frozen dataclasses loaded from TOML.

A parameters file has three tables, ``[plant]``, ``[rig]`` and ``[sim]``. Each entry is
either a bare value or ``{ value = ..., unit = "...", source = "..." }``; when a unit is
given it must be the unit the field is expressed in, so a value in the wrong unit is
caught rather than silently misread.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from labcli.errors import ParamsError
from labcli.resources import params_path


def _unit(unit: str, doc: str, default: Any = dataclasses.MISSING) -> Any:
    """A field in ``unit``; with ``default``, an optional key (added after format 1.0;
    NaN: derived from the other keys when the file loads)."""
    return field(default=default, metadata={"unit": unit, "doc": doc})


@dataclass(frozen=True)
class Plant:
    """The physical cart, motor and pendulum (LABBOOK section 1). SI units."""

    M: float = _unit("kg", "cart mass with motor")
    r: float = _unit("m", "motor pinion radius")
    Rm: float = _unit("ohm", "motor winding resistance")
    Kt: float = _unit("N*m/A", "motor torque constant")
    Km: float = _unit("V*s/rad", "back-EMF constant")
    Kg: float = _unit("1", "gearbox ratio")
    Jm: float = _unit("kg*m^2", "motor rotor inertia")
    m: float = _unit("kg", "pendulum mass")
    Lp: float = _unit("m", "pivot to pendulum centre of mass")
    g: float = _unit("m/s^2", "gravity")
    r_pp: float = _unit("m", "position-encoder pinion radius")
    encoder_counts_per_rev: int = _unit("counts/rev", "encoder resolution")
    track_length: float = _unit("m", "total cart travel")

    @property
    def rotor_mass(self) -> float:
        """Motor rotor inertia reflected to the cart, Kg^2 Jm / r^2 [kg]."""
        return self.Kg**2 * self.Jm / self.r**2

    @property
    def back_emf_damping(self) -> float:
        """b = Kg^2 Kt Km / (r^2 Rm): electrical damping of the cart [N*s/m]."""
        return self.Kg**2 * self.Kt * self.Km / (self.r**2 * self.Rm)

    @property
    def force_per_volt(self) -> float:
        """c = Kg Kt / (r Rm): motor force on the cart per volt at standstill [N/V]."""
        return self.Kg * self.Kt / (self.r * self.Rm)

    @property
    def a(self) -> float:
        """a = 1 / (M + m/4 + Kg^2 Jm / r^2) of the linearised pendulum model [1/kg]."""
        return 1.0 / (self.M + self.m / 4.0 + self.rotor_mass)

    @property
    def pendulum_inertia(self) -> float:
        """J = (4/3) m Lp^2, the uniform rod about its pivot [kg*m^2]."""
        return 4.0 / 3.0 * self.m * self.Lp**2

    @property
    def half_track(self) -> float:
        """Distance from the track centre to each end stop [m]."""
        return self.track_length / 2.0

    @property
    def nominal_counts_per_m(self) -> float:
        """Nominal cart conversion 4096 / (2 pi r_pp) [counts/m]."""
        return self.encoder_counts_per_rev / (2.0 * math.pi * self.r_pp)

    @property
    def nominal_counts_per_rad(self) -> float:
        """Nominal pendulum conversion 4096 / (2 pi) [counts/rad]."""
        return self.encoder_counts_per_rev / (2.0 * math.pi)


@dataclass(frozen=True)
class Rig:
    """How the IP02 is wired to the board, and the limits every run enforces."""

    board_type: str = _unit("", "HIL board type, e.g. q4 or q8_usb")
    board_id: str = _unit("", "HIL board identifier")
    cart_encoder_channel: int = _unit("", "encoder channel of the cart")
    pendulum_encoder_channel: int = _unit("", "encoder channel of the pendulum")
    motor_output_channel: int = _unit("", "analog output that drives the amplifier")
    cart_counts_per_m: float = _unit("counts/m", "signed cart conversion")
    pendulum_counts_per_rad: float = _unit("counts/rad", "signed pendulum conversion")
    amplifier_gain: float = _unit("V/V", "motor volts per DAC volt")
    vmax: float = _unit("V", "output limit at the motor")
    dac_range: float = _unit("V", "DAC output range")
    track_limit: float = _unit("m", "software track limit, |x| beyond it stops a run")
    pendulum_fallen_angle: float = _unit("rad", "|theta| beyond it ends a balancing run")
    motor_sign: int = _unit(
        "",
        "+1, or -1 if a positive voltage moves the cart toward -x (the motor's wiring; "
        "`labcli hardware check --pulse` finds it)",
        1,
    )
    braking_time: float = _unit(
        "s",
        "time constant of the cart coasting at 0 V: a run stops a cart whose rest point at "
        "0 V (x + braking_time * xdot) would pass coast_limit (default: the model's, "
        "M_eq / (B_eq + sim.cart_viscous_damping) of the cart alone)",
        math.nan,
    )
    braking_friction: float = _unit(
        "m/s^2",
        "the deceleration the cart's Coulomb friction gives it as it coasts (default: "
        "sim.cart_coulomb_friction over the model's equivalent mass; 0 counts the viscous "
        "braking alone)",
        math.nan,
    )
    coast_limit: float = _unit(
        "m",
        "the farthest from the centre a stopped cart may coast: a cart whose rest point at "
        "0 V would pass it is stopped (default: 10 mm inside the end stops)",
        math.nan,
    )
    stall_volts: float = _unit(
        "V",
        "a motor driven with at least this while its cart does not move for stall_time "
        "ends the run (an end stop, a blocked cart, an encoder that does not count)",
        0.4,
    )
    stall_time: float = _unit("s", "how long a stall lasts before it ends a run", 0.3)
    amplifier_enable_channel: int = _unit(
        "",
        "digital output that enables the amplifier (a VoltPAQ-X2/X4's enable line), driven "
        "high during a run and low on every exit; -1: none",
        -1,
    )


@dataclass(frozen=True)
class Sim:
    """Realism of the virtual IP02; all zero/false is the ideal rig."""

    cart_viscous_damping: float = _unit("N*s/m", "viscous friction on the cart")
    cart_coulomb_friction: float = _unit("N", "kinetic (Coulomb) friction on the cart")
    cart_static_friction: float = _unit("N", "breakaway force of a cart at rest")
    pivot_damping: float = _unit("N*m*s/rad", "viscous damping at the pendulum pivot")
    encoder_quantisation: bool = _unit("", "report whole encoder counts")
    cart_noise_counts: float = _unit("counts", "RMS noise on the cart encoder")
    pendulum_noise_counts: float = _unit("counts", "RMS noise on the pendulum encoder")
    actuation_delay: float = _unit("s", "delay between writing and applying a voltage")
    actuator_gain: float = _unit("V/V", "true motor volts per volt commanded, over nominal")
    amplifier_limit: float = _unit("V", "largest voltage the amplifier delivers to the motor")
    output_saturation: bool = _unit("", "the DAC clips at the rig's dac_range")
    end_stops: bool = _unit("", "hard stops at the ends of the track")


@dataclass(frozen=True)
class Params:
    """Everything a run needs to know about the hardware, real or virtual."""

    plant: Plant
    rig: Rig
    sim: Sim
    source: str = "ip02"
    #: what is not known about the rig: ``"section.key" -> (low, high)`` in the key's
    #: unit, from each key's ``interval = [low, high]`` (a fit's 95 % interval, a
    #: datasheet's tolerance); the robust design draws rigs from it
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict, compare=False)
    #: where each key's value came from as its file says, ``"section.key" -> (source,
    #: value)``: a writer keeps the source of every key still at that value
    sources: dict[str, tuple[str, Any]] = field(default_factory=dict, compare=False)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The parameters as plain JSON-ready dictionaries (SI units)."""
        return {
            "plant": dataclasses.asdict(self.plant),
            "rig": dataclasses.asdict(self.rig),
            "sim": dataclasses.asdict(self.sim),
        }

    def to_json(self) -> str:
        """The parameters as a JSON document."""
        return json.dumps(self.to_dict())

    def replace(self, **sections: Any) -> Params:
        """A copy with whole sections replaced, e.g. ``replace(sim=ideal_sim)``: a model
        variant of the same rig, whose rig keys (its safety stop's braking) stay as they
        are. A new rig (a fit) is :meth:`refitted`."""
        return dataclasses.replace(self, **sections)

    def refitted(self, **sections: Any) -> Params:
        """A copy with whole sections replaced by those of another rig (a fit's), whose
        derived rig keys (:func:`derived_rig_keys`: how the cart brakes, where it may
        coast to) follow their keys: a fitted friction brings its braking with it. A key
        this rig sets to a value of its own (not its derivation), or that the new
        sections set, is kept as it is."""
        import numpy as np

        new = dataclasses.replace(self, **sections)
        before = derived_rig_keys(self.plant, self.sim)
        after = derived_rig_keys(new.plant, new.sim)
        follow = {
            key: float(after[key])
            for key, value in before.items()
            if np.ndim(after[key]) == 0
            and not _same(after[key], value)
            and _same(getattr(self.rig, key), value)
            and _same(getattr(new.rig, key), value)
        }
        return dataclasses.replace(new, rig=dataclasses.replace(new.rig, **follow))

    def rigs(self, idx: Sequence[int], n: int) -> Params:
        """The parameters of the rigs ``idx`` of a batch of ``n`` (a Monte Carlo's):
        every value given per rig (an array of shape ``(n,)``) taken at ``idx``, the
        others as they are."""
        import numpy as np

        take = np.asarray(idx, dtype=int)

        def section(values: Any) -> Any:
            picked = {
                f.name: np.asarray(v)[take]
                for f in dataclasses.fields(values)
                if np.ndim(v := getattr(values, f.name)) == 1 and np.shape(v)[0] == n
            }
            return dataclasses.replace(values, **picked) if picked else values

        return self.replace(plant=section(self.plant), rig=section(self.rig), sim=section(self.sim))


_SECTIONS: dict[str, type] = {"plant": Plant, "rig": Rig, "sim": Sim}


def _same(a: Any, b: Any) -> bool:
    """Equal floats, to rounding (``0.397`` written for ``0.814 / 2 - 0.01``); a per-rig
    array of a batch compares as never equal: it is set."""
    try:
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    except (TypeError, ValueError):
        return False


def _check_type(value: Any, expected: type, key: str, where: str) -> Any:
    if expected is bool:
        ok = isinstance(value, bool)
    elif expected is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif expected is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
        ok = ok and math.isfinite(value)
    else:
        ok = isinstance(value, expected)
    if not ok:
        names = {bool: "true or false", int: "a whole number", float: "a finite number"}
        raise ParamsError(
            f"{where}: {key} must be {names.get(expected, 'a string')}, got {value!r}"
        )
    return value


def _build(
    section: str,
    table: Any,
    where: str,
    intervals: dict[str, tuple[float, float]] | None = None,
    sources: dict[str, tuple[str, Any]] | None = None,
) -> Any:
    cls = _SECTIONS[section]
    if not isinstance(table, dict):
        raise ParamsError(f"{where}: [{section}] must be a table")
    known = {f.name: f for f in fields(cls)}
    for key in table:
        if key not in known:
            raise ParamsError(
                f"{where}: unknown key {section}.{key} (known keys: {', '.join(known)})"
            )
    values = {}
    for name, spec in known.items():
        key = f"{section}.{name}"
        if name not in table:
            if spec.default is not dataclasses.MISSING:
                values[name] = spec.default  # an optional key, added after format 1.0
                continue
            raise ParamsError(f"{where}: missing key {key}")
        entry = table[name]
        interval = source = None
        if isinstance(entry, dict):
            extra = set(entry) - {"value", "unit", "source", "interval"}
            if "value" not in entry or extra:
                raise ParamsError(
                    f"{where}: {key} must be a value or {{ value, unit, source, interval }}"
                )
            interval = entry.get("interval")
            source = entry.get("source")
            unit = entry.get("unit", spec.metadata["unit"])
            if unit != spec.metadata["unit"]:
                raise ParamsError(
                    f"{where}: {key} is in {unit!r}, expected {spec.metadata['unit']!r}"
                )
            entry = entry["value"]
        expected = {"float": float, "int": int, "bool": bool, "str": str}[spec.type]
        values[name] = _check_type(entry, expected, key, where)
        if sources is not None and isinstance(source, str):
            sources[key] = (source, values[name])
        if interval is not None:
            low, high = check_interval(key, interval, float(values[name]), where)
            if intervals is not None:
                intervals[key] = (low, high)
    return cls(**values)


def check_interval(key: str, interval: Any, value: float, where: str) -> tuple[float, float]:
    """``interval = [low, high]`` of ``key``: two numbers, ``low <= value <= high``, both
    inside the key's allowed range (:data:`RANGES`); ``(low, high)`` as floats."""
    ok = (
        isinstance(interval, list | tuple)
        and len(interval) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in interval)
    )
    if not ok:
        raise ParamsError(f"{where}: {key}'s interval must be [low, high], two numbers")
    low, high = float(interval[0]), float(interval[1])
    if not (math.isfinite(low) and math.isfinite(high) and low <= value <= high):
        raise ParamsError(
            f"{where}: {key}'s interval [{low:g}, {high:g}] must hold its value {value:g}"
        )
    if key not in RANGES:
        raise ParamsError(f"{where}: {key} takes no interval (it is not a number of the rig)")
    if not (in_range(key, low) and in_range(key, high)):
        raise ParamsError(
            f"{where}: {key}'s interval [{low:g}, {high:g}] must lie in {range_text(key)}"
        )
    return low, high


def params_file(path: str | Path | None = None) -> Path:
    """The file a ``--params`` value names: the file itself, else a shipped one by its
    name (``ip02``, ``ideal``), and ``None`` the shipped ``ip02``."""
    from labcli.resources import shipped_params

    if path is None:
        return params_path("ip02")
    file = Path(path)
    if not file.exists():
        file = shipped_params().get(str(path), file)  # a shipped file by its name
    return file


def load_params(path: str | Path | None = None) -> Params:
    """Load a parameters file; ``None`` loads the shipped ``data/params/ip02.toml``.

    Parameters
    ----------
    path
        A TOML file with ``[plant]``, ``[rig]`` and ``[sim]`` tables, or the name of a
        shipped one (``ip02``, ``ideal``), from any folder.

    Raises
    ------
    ParamsError
        If the file is missing or not TOML, or a key is unknown, missing or of the wrong
        type; the message names the key and the file.
    """
    file = params_file(path)
    where = str(path) if path is not None else file.name
    import stat

    try:
        mode = os.stat(file).st_mode
    except OSError:
        mode = None
    if mode is not None and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        # a FIFO or a device would block the read, or never end it
        raise ParamsError(f"params file {where} is not a regular file (a FIFO or a device)")
    if mode is not None and stat.S_ISREG(mode) and os.stat(file).st_size > 10_000_000:
        raise ParamsError(f"params file {where} is over 10 MB: not a parameter file")
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except RecursionError:
        raise ParamsError(f"{where} is not a parameter file: its tables nest too deep") from None
    except FileNotFoundError:
        raise ParamsError(f"params file {where} does not exist") from None
    except IsADirectoryError:
        raise ParamsError(f"params file {where} is a folder, not a TOML file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParamsError(f"{where} is not valid TOML: {exc}") from None
    return _from_tables(data, where)


def parse_params(text: str, where: str = "<text>") -> Params:
    """The parameters of a file's ``text``, checked as :func:`load_params` checks a file
    (a writer checks what it is about to write); ``where`` names it in a refusal."""
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ParamsError(f"{where} is not valid TOML: {exc}") from None
    return _from_tables(data, where)


def _from_tables(data: dict[str, Any], where: str) -> Params:
    for key in data:
        if key not in _SECTIONS:
            raise ParamsError(f"{where}: unknown table [{key}] (known: {', '.join(_SECTIONS)})")
    for section in _SECTIONS:
        if section not in data:
            raise ParamsError(f"{where}: missing table [{section}]")
    intervals: dict[str, tuple[float, float]] = {}
    sources: dict[str, tuple[str, Any]] = {}
    built = {name: _build(name, data[name], where, intervals, sources) for name in _SECTIONS}
    derived = derived_rig_keys(built["plant"], built["sim"])
    missing = {k: v for k, v in derived.items() if math.isnan(getattr(built["rig"], k))}
    built["rig"] = dataclasses.replace(built["rig"], **missing)
    _validate(built, where)
    return Params(
        plant=built["plant"],
        rig=built["rig"],
        sim=built["sim"],
        source=where,
        intervals=intervals,
        sources=sources,
    )


#: the physically possible (and safe) range of each number: (low, high, low open, high open)
RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "plant.M": (0, 100, True, False),
    "plant.r": (0, 0.1, True, False),
    "plant.Rm": (0, 1000, True, False),
    "plant.Kt": (0, 10, True, False),
    "plant.Km": (0, 10, True, False),
    "plant.Kg": (0, 1000, True, False),
    "plant.Jm": (0, 1, False, False),
    "plant.m": (0, 10, True, False),
    "plant.Lp": (0, 5, True, False),
    "plant.g": (0, 100, True, False),
    "plant.r_pp": (0, 0.1, True, False),
    "plant.encoder_counts_per_rev": (1, 1e7, False, False),
    "plant.track_length": (0, 10, True, False),
    "rig.cart_encoder_channel": (0, 63, False, False),
    "rig.pendulum_encoder_channel": (0, 63, False, False),
    "rig.motor_output_channel": (0, 63, False, False),
    "rig.amplifier_gain": (0, 100, True, False),
    "rig.vmax": (0, 100, True, False),
    "rig.dac_range": (0, 10, True, False),
    "rig.track_limit": (0, 5, True, False),
    "rig.pendulum_fallen_angle": (0, math.pi, True, False),
    "rig.braking_time": (0, 10, True, False),
    "rig.coast_limit": (0, 5, True, False),
    "rig.braking_friction": (0, 100, False, False),
    "rig.stall_volts": (0, 100, True, False),
    "rig.stall_time": (0, 60, True, False),
    "rig.amplifier_enable_channel": (-1, 63, False, False),
    "sim.cart_viscous_damping": (0, 1e3, False, False),
    "sim.cart_coulomb_friction": (0, 1e3, False, False),
    "sim.cart_static_friction": (0, 1e3, False, False),
    "sim.pivot_damping": (0, 10, False, False),
    "sim.cart_noise_counts": (0, 1e4, False, False),
    "sim.pendulum_noise_counts": (0, 1e4, False, False),
    "sim.actuation_delay": (0, 1, False, False),
    "sim.actuator_gain": (0, 10, True, False),
    "sim.amplifier_limit": (0, 100, True, False),
}


def derived_rig_keys(plant: Plant, sim: Sim) -> dict[str, float]:
    """The rig keys a file may leave out, as they follow from the others: how the cart
    brakes (``braking_time``, ``braking_friction``, from its friction in ``[sim]``) and
    ``coast_limit`` (:data:`COAST_MARGIN` inside the end stops)."""
    return {
        "braking_time": model_braking_time(plant, sim.cart_viscous_damping),
        "braking_friction": sim.cart_coulomb_friction / equivalent_mass(plant),
        "coast_limit": plant.half_track - COAST_MARGIN,
    }


#: how far inside the end stops a stopped cart must come to rest by default [m]
COAST_MARGIN = 0.01


def model_braking_time(plant: Plant, viscous: float = 0.0) -> float:
    """The time constant [s] of the cart alone coasting at 0 V: its equivalent mass over
    its back-EMF damping (the linear model's ``-A[1, 1]``) and ``viscous`` friction
    [N s/m] (the rig's ``sim.cart_viscous_damping``). Coulomb friction only shortens the
    coast, so ``braking_time * v`` bounds the distance a cart at ``v`` needs to stop."""
    from labcli.model import linearise

    A, _ = linearise(plant, pendulum=False)
    return float(1.0 / (-A[1, 1] + viscous / equivalent_mass(plant)))


def equivalent_mass(plant: Plant) -> float:
    """The cart's mass with the motor's rotor seen through the gears [kg]: the force per
    volt over the linear model's ``B[1]`` (the acceleration per volt)."""
    from labcli.model import linearise

    _, B = linearise(plant, pendulum=False)
    return float(plant.Kg * plant.Kt / (plant.Rm * plant.r) / B[1, 0])


def coast_distance(speed: Any, braking_time: float, friction: float) -> Any:
    """How far a cart at ``speed`` [m/s] coasts at 0 V before it stops [m]: viscous
    braking of time constant ``braking_time`` [s] and a constant ``friction``
    deceleration [m/s^2], ``tau |v| - a tau^2 ln(1 + |v| / (a tau))`` (``tau |v|`` with
    no friction). Signed like ``speed``; works on arrays.

    Examples
    --------
    >>> round(float(coast_distance(1.0, 0.1, 0.0)), 6)
    0.1
    >>> round(float(coast_distance(-1.0, 0.1, 0.5)), 4)
    -0.0848
    """
    import numpy as np

    v = np.abs(speed)
    if friction <= 0.0:
        return braking_time * np.asarray(speed, dtype=float)
    scale = friction * braking_time
    return np.sign(speed) * (braking_time * v - scale * braking_time * np.log1p(v / scale))


def _interval(low: float, high: float, low_open: bool, high_open: bool) -> str:
    return f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"


def in_range(key: str, value: float) -> bool:
    """True if ``value`` lies in the allowed range of ``key`` (:data:`RANGES`)."""
    low, high, low_open, high_open = RANGES[key]
    return (value > low if low_open else value >= low) and (
        value < high if high_open else value <= high
    )


def range_text(key: str) -> str:
    """The allowed range of ``key`` as written in messages, e.g. ``(0, 10]``."""
    return _interval(*RANGES[key])


def _validate(built: dict[str, Any], where: str) -> None:
    """Refuse values that are physically impossible or defeat the safety limits, naming
    the key and the range it must lie in."""
    for key, (low, high, low_open, high_open) in RANGES.items():
        section, name = key.split(".")
        obj = built[section]
        value = getattr(obj, name)
        unit = next(f.metadata["unit"] for f in fields(obj) if f.name == name)
        if not in_range(key, value):
            raise ParamsError(
                f"{where}: {key} must lie in {_interval(low, high, low_open, high_open)}"
                f"{' ' + unit if unit not in ('', '1') else ''}, got {value:g}"
            )
    plant, rig = built["plant"], built["rig"]
    for key in ("cart_counts_per_m", "pendulum_counts_per_rad"):
        if not 1 <= abs(getattr(rig, key)) <= 1e8:
            raise ParamsError(
                f"{where}: rig.{key} must be a conversion of 1 to 1e8 counts per unit "
                f"(negative if the encoder counts down), got {getattr(rig, key):g}"
            )
    if rig.vmax / rig.amplifier_gain > rig.dac_range:
        raise ParamsError(
            f"{where}: rig.vmax = {rig.vmax:g} V needs {rig.vmax / rig.amplifier_gain:g} V "
            f"from the converter through rig.amplifier_gain = {rig.amplifier_gain:g}, beyond "
            f"rig.dac_range = {rig.dac_range:g} V: lower vmax to at most "
            f"{rig.dac_range * rig.amplifier_gain:g} V"
        )
    if rig.motor_sign not in (1, -1):
        raise ParamsError(f"{where}: rig.motor_sign must be 1 or -1, got {rig.motor_sign}")
    if rig.track_limit >= plant.half_track:
        raise ParamsError(
            f"{where}: rig.track_limit = {rig.track_limit:g} m must lie inside the end stops "
            f"at {plant.half_track:g} m (plant.track_length / 2)"
        )
    if not rig.track_limit <= rig.coast_limit <= plant.half_track:
        raise ParamsError(
            f"{where}: rig.coast_limit = {rig.coast_limit:g} m must lie between "
            f"rig.track_limit = {rig.track_limit:g} m and the end stops at "
            f"{plant.half_track:g} m"
        )


def dump_params(params: Params, sources: dict[str, str] | None = None) -> str:
    """Write parameters back as TOML in the ``{ value, unit, source }`` form."""
    sources = sources or {}
    lines = ["# Written by labcli.", ""]
    for section, cls in _SECTIONS.items():
        lines.append(f"[{section}]")
        obj = getattr(params, section)
        derived = derived_rig_keys(params.plant, params.sim) if section == "rig" else {}
        for spec in fields(cls):
            value = getattr(obj, spec.name)
            if spec.name in derived and value == derived[spec.name]:
                continue  # left to follow the keys it comes from (a fitted friction, ...)
            text = (
                ("true" if value else "false")
                if isinstance(value, bool)
                else json.dumps(value)
                if isinstance(value, str)
                else repr(value)
            )
            key = f"{section}.{spec.name}"
            kept, given = params.sources.get(key, (None, None))
            src = sources.get(key) or (kept if given == value else None) or spec.metadata["doc"]
            interval = params.intervals.get(f"{section}.{spec.name}")
            spread = (
                f", interval = [{float(interval[0])!r}, {float(interval[1])!r}]" if interval else ""
            )
            lines.append(
                f'{spec.name} = {{ value = {text}, unit = "{spec.metadata["unit"]}"{spread}, '
                f"source = {json.dumps(src)} }}"
            )
        lines.append("")
    return "\n".join(lines)
