"""``labcli identify``: fit a params file's keys to recorded runs and check it on others.

The steps (docs/identify.md): read the runs; hold some out; fit the cart's keys to the
runs of the cart alone (the wiring sign first, then the global search and the polish),
then the pendulum's to the runs with it hanging; judge each key (a key the runs do not
determine keeps its base value); bound each by the Jacobian or by a bootstrap; replay the
held-out runs on the base and on the fitted file and compute each lab's own metrics on
both and on the measurement.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labcli.errors import LabcliError, UsageError
from labcli.identification.fit import (
    NUISANCE,
    SWING_LIMIT,
    KeyFit,
    Replayer,
    StageFit,
    base_value,
    bootstrap,
    judge,
    refit,
    search,
)
from labcli.identification.keys import CART_KEYS, KEYS, PENDULUM_KEYS
from labcli.identification.records import Record, load_records
from labcli.params import Params, dump_params, load_params

#: a run that drives the motor to this share of the amplifier's limit reaches it
REACHES_LIMIT = 0.9
#: a fit whose held-out RMS is within this share of the base's predicts them as well
TIE_SHARE = 1e-3
#: or within this [m] a held-out run (a twentieth of an encoder count): a tie
TIE_FLOOR = 1e-6
#: how much of an upright (unstable) run a replay is compared over [s]
UPRIGHT_WINDOW = 0.5


@dataclass
class Validation:
    """One held-out run replayed on the base and on the fitted file."""

    run: str
    lab: str
    rms_base: float
    rms_fitted: float
    metrics_base: dict[str, Any]
    metrics_fitted: dict[str, Any]
    metrics_measured: dict[str, Any]
    t: np.ndarray = field(repr=False, default=None)
    measured: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    base: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    fitted: dict[str, np.ndarray] = field(repr=False, default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The run's entry of ``--json``'s ``validation``."""
        return {
            "run": self.run,
            "lab": self.lab,
            "rms_base": self.rms_base,
            "rms_fitted": self.rms_fitted,
            "metrics_base": self.metrics_base,
            "metrics_fitted": self.metrics_fitted,
            "metrics_measured": self.metrics_measured,
        }


@dataclass
class Identification:
    """What ``labcli identify`` found: the fitted file and how well it predicts."""

    params: Params
    base: Params
    keys: dict[str, KeyFit]
    validation: list[Validation]
    cost: dict[str, float]
    runs: list[str]
    held_out: list[str]
    seconds: float
    notes: list[str] = field(default_factory=list)
    #: candidate rigs the searches replayed
    evaluations: int = 0
    #: the runs' sample rate [Hz]: the delay is fitted in its ticks
    rate: float | None = None

    @property
    def verdict(self) -> str:
        """How the fitted file predicts the held-out runs against the base: ``better``,
        ``tie`` (within :data:`TIE_SHARE` of the base's RMS or :data:`TIE_FLOOR`, far
        below an encoder count: the same prediction) or ``worse``."""
        base = sum(v.rms_base for v in self.validation)
        fitted = sum(v.rms_fitted for v in self.validation)
        tie = max(TIE_SHARE * base, TIE_FLOOR * len(self.validation))
        if fitted < base - tie:
            return "better"
        return "tie" if fitted <= base + tie else "worse"

    @property
    def better(self) -> bool:
        """True if the fitted file predicts the held-out runs better than the base
        (beyond a tie)."""
        return self.verdict == "better"

    @property
    def acceptable(self) -> bool:
        """True if the fit may be written without ``--keep-worse``: better, or a tie."""
        return self.verdict != "worse"

    def to_dict(self) -> dict[str, Any]:
        """``labcli identify --json``."""
        return {
            "fitted": {k: f.to_dict(self.rate) for k, f in self.keys.items()},
            "validation": [v.to_dict() for v in self.validation],
            "cost": self.cost,
            "runs": self.runs,
            "held_out": self.held_out,
            "better": self.better,
            "verdict": self.verdict,
            "notes": self.notes,
            "seconds": self.seconds,
            "evaluations": self.evaluations,
        }

    def toml(self, sources: dict[str, str]) -> str:
        """The fitted params file (every fitted key with its source, and its 95 %
        interval as the key's ``interval``, which the robust design draws rigs from)."""
        intervals = dict(self.params.intervals)  # a key left at the base keeps its own
        for k, f in self.keys.items():
            if not f.identifiable:
                continue
            intervals.pop(k, None)  # the base's no longer describes a fitted value
            if f.low is not None and f.high is not None and k != "sim.actuation_delay":
                # (the delay is fitted in whole ticks: it carries no interval in seconds)
                value = float(_section_value(self.params, k))
                intervals[k] = (min(f.low, value), max(f.high, value))
        return dump_params(dataclasses.replace(self.params, intervals=intervals), sources)

    def sources(self, today: _dt.date | None = None) -> dict[str, str]:
        """Each fitted key's ``source``: labcli identify, the date, the runs, the interval."""
        day = (today or _dt.date.today()).isoformat()
        runs = ", ".join(dict.fromkeys(Path(r.split("#")[0]).name for r in self.runs))
        out = {}
        for k, f in self.keys.items():
            if not f.identifiable:
                if f.value != f.base:  # the static friction at the fitted Coulomb's
                    out[k] = f"set by labcli identify on {day} from {runs}: {f.why}"
                continue
            interval = f", 95 % interval [{f.low:.4g}, {f.high:.4g}]" if f.low is not None else ""
            out[k] = f"fitted by labcli identify on {day} from {runs}{interval}"
        return out


def _section_value(params: Params, key: str) -> Any:
    section, name = key.split(".")
    return getattr(getattr(params, section), name)


def no_worse_than_base(
    replayer: Replayer,
    found: StageFit,
    fixed: dict[str, float],
    base: Params,
    rate: float,
    limits: dict[str, tuple[float, float]] | None,
) -> StageFit:
    """``found``, or where the base itself replays the training runs better (a search
    trapped far from it: one step-p run of the base rig once fitted a gain of 3.97
    against the base's 1.375, 85 times worse on its own run), the local polish from the
    base, whichever replays them best: a fit is never worse than its base on the runs
    it was fitted to."""
    start = {k: base_value(base, k, rate) for k in found.values}
    trial = {k: np.array([v]) for k, v in {**fixed, **start}.items()}
    base_cost = float(replayer.cost(trial, 1)[0])
    if base_cost >= found.cost:
        return found
    polished = refit(replayer, list(found.values), start, fixed, limits)
    trial = {k: np.array([v]) for k, v in {**fixed, **polished}.items()}
    cost = float(replayer.cost(trial, 1)[0])
    if cost > base_cost:  # (refit never ends worse than where it starts)
        polished, cost = start, base_cost
    return dataclasses.replace(found, values=polished, cost=cost)


def _static_is_flat(replayer: Replayer, values: dict[str, float], cost: float) -> bool:
    """True if a static friction above the Coulomb friction changes no replay: the cost
    at several excesses (up to a third of the range) stays within the flat share."""
    from labcli.identification.fit import FLAT_FLOOR, FLAT_SHARE

    excess = np.array([0.05, 0.2, 0.5, 1.0]) * (KEYS["sim.cart_static_friction"].high / 3.0)
    S = len(excess)
    trial = {k: np.full(S, v) for k, v in values.items()}
    trial["sim.cart_static_friction"] = values["sim.cart_static_friction"] + excess
    costs = replayer.cost(trial, S)
    return bool(np.all(costs - cost < FLAT_SHARE * cost + FLAT_FLOOR))


def _split(records: list[Record]) -> tuple[list[Record], list[Record]]:
    """Every fourth run held out (the last one of fewer than four); one run is both."""
    if len(records) < 2:
        return records, records
    held = [r for i, r in enumerate(records) if i % 4 == 3] or [records[-1]]
    return [r for r in records if r not in held], held


def _reach(records: Sequence[Record], base: Params) -> float:
    """The largest motor voltage the runs asked for, at the base's actuator gain [V]."""
    return max(float(np.max(np.abs(r.u))) for r in records) * float(base.sim.actuator_gain)


def _chosen(
    fit: Sequence[str] | None,
    cart: Sequence[Record],
    swing: Sequence[Record],
    base: Params,
) -> tuple[list[str], dict[str, str]]:
    """The keys to fit, and why each other key is left (not identifiable from these
    runs). An explicit ``--fit`` of a key the runs cannot determine is refused."""
    reach, limit = _reach(cart, base) if cart else 0.0, float(base.sim.amplifier_limit)
    why: dict[str, str] = {}
    for k in CART_KEYS:
        if not cart:
            why[k] = f"no run of the cart alone or with the pendulum hanging; {KEYS[k].experiment}"
    if cart and reach < REACHES_LIMIT * limit:
        why["sim.amplifier_limit"] = (
            f"no run drove the motor to the amplifier's limit (at most {reach:.2f} V of "
            f"{limit:g} V); {KEYS['sim.amplifier_limit'].experiment} determines it"
        )
    for k in PENDULUM_KEYS:
        if not swing:
            why[k] = f"no run with the pendulum hanging; {KEYS[k].experiment} determines it"
    if fit is None:
        return [k for k in KEYS if k not in why], why
    for k in fit:
        if k in why:
            raise UsageError(f"--fit: {k} cannot be determined from these runs: {why[k]}")
    return list(fit), {k: "not asked for (--fit)" for k in KEYS if k not in fit}


def _once_each(paths: Sequence[str | Path]) -> None:
    """Refuse a run file given twice (by any name): it would count twice in the fit, or
    be fitted and held out at once."""
    from labcli.outputs import file_identity

    seen: dict[tuple[object, ...], str | Path] = {}
    for path in paths:
        first = seen.setdefault(file_identity(path), path)
        if first is not path:
            same = "" if str(first) == str(path) else f" (as {first})"
            raise UsageError(
                f"{path}: this run file is given twice{same}; give each run once (a held-out "
                "run, --validate, is not also fitted)"
            )


def identify(
    paths: Sequence[str | Path],
    base: Params | str | Path | None = None,
    fit: Sequence[str] | None = None,
    validate: Sequence[str | Path] = (),
    bootstrap_count: int = 0,
    seed: int = 0,
    jobs: int = 1,
    progress: Callable[[str], None] | None = None,
) -> Identification:
    """Fit the rig's keys to the runs of ``paths`` (see the module docstring).

    Parameters
    ----------
    paths
        Run files (one run or several each).
    base
        The params file the fit starts from and copies every other key from (default:
        the shipped ip02).
    fit
        The keys to fit; None picks those the runs can determine.
    validate
        Run files held out of the fit; none: every fourth run of ``paths`` is.
    bootstrap_count
        Refits on reweighted runs for the intervals (0: the Jacobian's).
    seed
        Seed of the global search and the bootstrap.
    jobs
        Threads the replays are split across.

    Raises
    ------
    UsageError
        For bad runs, keys or an unknown base (see :func:`load_records`).
    """
    started = time.perf_counter()
    _once_each([*paths, *validate])
    base = base if isinstance(base, Params) else load_params(base)
    rigs: dict[tuple[Any, ...], str] = {}
    records = load_records(paths, rigs=rigs)
    notes: list[str] = []
    if validate:
        held = load_records(validate, option="--validate", rigs=rigs)
        if round(held[0].rate, 6) != round(records[0].rate, 6):
            raise UsageError(
                f"--validate: its runs are at {held[0].rate:g} Hz, the fitted ones at "
                f"{records[0].rate:g} Hz; validate on runs of the same rate"
            )
        used = records
    else:
        used, held = _split(records)
        if used is held:
            notes.append(
                "one run only: it is fitted and validated on (hold out others with --validate)"
            )
        else:
            notes.append("held out for validation: " + ", ".join(r.name for r in held))
    rate = used[0].rate
    upright = [r for r in used if r.pose == "upright"]
    if upright:
        notes.append(
            "balancing runs (unstable upright) are used for validation only: "
            + ", ".join(r.name for r in upright)
        )
    cart = [r for r in used if r.pose == "absent"] or [r for r in used if r.pose == "hanging"]
    swing = [r.until_angle(SWING_LIMIT) for r in used if r.pose == "hanging"]
    names, left = _chosen(fit, cart, swing, base)
    fitted: dict[str, float] = {}
    keys: dict[str, KeyFit] = {}
    cost: dict[str, float] = {}
    evaluations = 0
    limits = {
        "sim.amplifier_limit": (
            KEYS["sim.amplifier_limit"].low,
            max(_reach(cart, base) if cart else 1.0, 1.0),
        )
    }
    for stage_name, stage_keys, recs, signal in (
        ("cart", [k for k in names if KEYS[k].stage == "cart"], cart, "x"),
        ("pendulum", [k for k in names if KEYS[k].stage == "pendulum"], swing, "both"),
    ):
        if not stage_keys:
            continue
        replayer = Replayer(base, recs, signal=signal, jobs=jobs)
        fixed = dict(fitted)
        if "rig.motor_sign" in stage_keys:
            trial = {"rig.motor_sign": np.array([1.0, -1.0])}
            trial.update({k: np.full(2, v) for k, v in fixed.items()})
            signs = replayer.cost(trial, 2)
            fixed["rig.motor_sign"] = 1.0 if signs[0] <= signs[1] else -1.0
            keys["rig.motor_sign"] = KeyFit(
                "rig.motor_sign",
                fixed["rig.motor_sign"],
                base_value(base, "rig.motor_sign", rate),
                fitted=fixed["rig.motor_sign"],
            )
            if signs[0] == signs[1]:
                keys["rig.motor_sign"].identifiable = False
                keys["rig.motor_sign"].why = "the runs move the same either way"
            stage_keys = [k for k in stage_keys if k != "rig.motor_sign"]
        if progress is not None:
            progress(f"fitting the {stage_name}: {', '.join(stage_keys)}")
        first: dict[str, float] | None = None
        found: StageFit | None = None
        if "sim.cart_static_friction" in stage_keys:
            # stick and slip first left out (the static friction at the Coulomb): the
            # breakaway's traps (a cart held by a large static friction) come after a
            # search has found the rest, whose answer then seeds the full search
            loose = [k for k in stage_keys if k != "sim.cart_static_friction"]
            if loose:
                frozen = {**fixed, "sim.cart_static_friction": 0.0}
                pre = search(replayer, loose, frozen, seed, limits, progress=progress)
                evaluations += pre.evaluations
                coulomb = pre.values.get(
                    "sim.cart_coulomb_friction", float(base.sim.cart_coulomb_friction)
                )
                first = {**pre.values, "sim.cart_static_friction": coulomb}
                if _static_is_flat(replayer, {**fixed, **first}, pre.cost):
                    # no run sees the breakaway: the search without it is the answer
                    found = dataclasses.replace(pre, values=first)
        if found is None:
            nuisance = list(NUISANCE) if stage_name == "pendulum" else []
            found = search(
                replayer, [*stage_keys, *nuisance], fixed, seed, limits, progress=progress, x0=first
            )
            evaluations += found.evaluations
            for k in nuisance:  # held where the search put them, as the runs' own start
                fixed[k] = found.values.pop(k)
        found = no_worse_than_base(replayer, found, fixed, base, rate, limits)
        verdicts = judge(replayer, found, stage_keys, fixed, limits)
        if bootstrap_count > 0:
            intervals = bootstrap(
                replayer, found, stage_keys, fixed, bootstrap_count, seed, progress, limits
            )
            for k, (lo, hi) in intervals.items():
                # a few blocks' refits cannot see the encoders' quantisation: the
                # bootstrap widens the Jacobian's interval, never narrows it
                v = verdicts[k]
                v["low"] = lo if v["low"] is None else min(lo, v["low"])
                v["high"] = hi if v["high"] is None else max(hi, v["high"])
        if "sim.amplifier_limit" in stage_keys:
            motor = (
                _reach(recs, base)
                / float(base.sim.actuator_gain)
                * found.values.get("sim.actuator_gain", float(base.sim.actuator_gain))
            )
            if motor < found.values["sim.amplifier_limit"] * 0.999:
                verdicts["sim.amplifier_limit"]["why"] = (
                    f"the fitted rig never reaches it (at most {motor:.2f} V at the motor); "
                    f"{KEYS['sim.amplifier_limit'].experiment} determines it"
                )
        for k in stage_keys:
            v = verdicts[k]
            lo, hi = KEYS[k].low, KEYS[k].high
            if v["why"] is None and v["low"] is not None and v["high"] - v["low"] > hi - lo:
                v["why"] = f"its interval [{v['low']:.3g}, {v['high']:.3g}] is wider than its range"
            value = found.values[k]
            ok = v["why"] is None
            keys[k] = KeyFit(
                k,
                value if ok else base_value(base, k, rate),
                base_value(base, k, rate),
                fitted=value,
                low=v["low"] if ok else None,
                high=v["high"] if ok else None,
                identifiable=ok,
                why=v["why"],
            )
        fitted.update({k: keys[k].value for k in found.values if k in keys})
        fitted.update({k: v for k, v in fixed.items()})
        cost[stage_name] = found.cost
    for k, why in left.items():
        if k not in keys:
            b = base_value(base, k, rate)
            keys[k] = KeyFit(k, b, b, identifiable=False, why=why)
    static, coulomb = keys["sim.cart_static_friction"], keys["sim.cart_coulomb_friction"]
    if not static.identifiable and coulomb.identifiable and coulomb.fitted is not None:
        # runs that never see a breakaway are replayed as well by a static friction at
        # the Coulomb friction as by any above it; the base's own would hold a cart the
        # fitted rig lets move (a 1 cm step of a rig with a lower Coulomb friction)
        static.value = coulomb.value
        static.why = f"{static.why}; set to the fitted Coulomb friction"
    params = apply(base, keys, rate)
    if params.sim.cart_static_friction != static.value:
        static.value = float(params.sim.cart_static_friction)
        static.why = f"{static.why}; raised to the fitted Coulomb friction (never below it)"
    ordered = {k: keys[k] for k in KEYS}
    validation = validate_runs(held, base, params)
    return Identification(
        params,
        base,
        ordered,
        validation,
        cost,
        [r.name for r in used],
        [r.name for r in held],
        time.perf_counter() - started,
        notes,
        evaluations,
        rate,
    )


def apply(base: Params, keys: dict[str, KeyFit], rate: float) -> Params:
    """``base`` with each identifiable key's value (the delay from ticks to seconds; the
    static friction never below the Coulomb friction)."""
    sections = {"plant": base.plant, "rig": base.rig, "sim": base.sim}
    changes: dict[str, dict[str, Any]] = {s: {} for s in sections}
    for k, f in keys.items():
        if not f.identifiable and f.value == f.base:
            continue
        section, name = k.split(".")
        value: Any = f.value
        if k == "sim.actuation_delay":
            value = round(f.value) / rate
        elif k == "rig.motor_sign":
            value = int(f.value)
        changes[section][name] = value
    sim = dataclasses.replace(base.sim, **changes["sim"])
    if sim.cart_static_friction < sim.cart_coulomb_friction:
        sim = dataclasses.replace(sim, cart_static_friction=sim.cart_coulomb_friction)
    return base.refitted(
        plant=dataclasses.replace(base.plant, **changes["plant"]),
        rig=dataclasses.replace(base.rig, **changes["rig"]),
        sim=sim,
    )


def _replayed(params: Params, record: Record) -> tuple[np.ndarray, np.ndarray]:
    return Replayer(params, [record]).simulate({}, 1, record)


def validate_runs(held: Sequence[Record], base: Params, fitted: Params) -> list[Validation]:
    """Each held-out run replayed on ``base`` and on ``fitted``: the RMS position error
    [m] and the lab's own metrics of each replay and of the measurement (a balancing run:
    its first :data:`UPRIGHT_WINDOW` seconds, no metrics)."""
    from labcli.analysis import AnalysisOptions
    from labcli.labs.registry import get_lab

    out = []
    for rec in held:
        short = rec.head(UPRIGHT_WINDOW) if rec.pose == "upright" else rec
        xb, thb = (a[0] for a in _replayed(base, short))
        xf, thf = (a[0] for a in _replayed(fitted, short))
        metrics: list[dict[str, Any]] = [{}, {}, {}]
        if rec.pose != "upright" and rec.run is not None:
            lab = get_lab(rec.lab)
            run = rec.run
            for i, (x, th) in enumerate(((xb, thb), (xf, thf), (rec.x, rec.theta))):
                signals = {**run.signals, "x": x, "theta": th}
                try:
                    metrics[i] = lab.analyse(
                        dataclasses.replace(run, signals=signals), AnalysisOptions()
                    )
                except (LabcliError, ValueError, KeyError, IndexError):  # no metrics of it
                    metrics[i] = {}
        t = np.arange(len(short.u)) / rec.rate
        out.append(
            Validation(
                rec.name,
                rec.lab,
                float(np.sqrt(np.mean((xb - short.x) ** 2))),
                float(np.sqrt(np.mean((xf - short.x) ** 2))),
                metrics[0],
                metrics[1],
                metrics[2],
                t,
                {"x": short.x, "theta": short.theta},
                {"x": xb, "theta": thb},
                {"x": xf, "theta": thf},
            )
        )
    return out
