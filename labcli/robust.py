"""Design on the rig in front of you, with the odds: P(meet) of each candidate design.

What is not known about the rig is a range per key (``interval = [low, high]`` in a
params file, a fit's 95 % interval; or ``--scatter KEY=LOW:HIGH`` / ``KEY=PCT%``).
Rigs are drawn from those ranges, each key uniform and independent (a Latin hypercube,
:mod:`scipy.stats.qmc`), and every candidate is run on the same drawn rigs (common random
numbers) by the simulator's batch kernel, each member exactly as ``labcli <lab> --params
<that rig's file>`` would run on the simulator (same duration, reference, seed and noise:
the simulator draws rig ``i``'s noise from ``seeds[i]``, so a batch member is the run
made alone), and measured by the lab's own step analysis.

P(meet) of a design is the fraction of the drawn rigs whose run meets every limit given;
a run the safety supervisor stops fails. Its interval is the exact binomial one
(Clopper-Pearson). What P cannot know: a model-form error (backlash, cable drag, a
loose belt) is outside every scatter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labcli.errors import UsageError
from labcli.params import RANGES, Params, in_range, range_text

#: rigs drawn by default (``--robust N``)
DEFAULT_RIGS = 400
#: members of one batch of the kernel (the memory one batch holds: members x samples)
CHUNK_MEMBERS = 400
#: the level of the intervals on P
LEVEL = 0.95


def scatterable() -> list[str]:
    """The keys a scatter may name: every number of ``[plant]`` and ``[sim]`` with an
    allowed range (a rig's wiring and limits are not uncertain, they are set)."""
    return [k for k in RANGES if k.split(".")[0] in ("plant", "sim")]


def _value(params: Params, key: str) -> float:
    section, name = key.split(".")
    return float(getattr(getattr(params, section), name))


def parse_scatter(texts: Sequence[str] | None, params: Params) -> dict[str, tuple[float, float]]:
    """The ranges ``--scatter`` gives (``KEY=LOW:HIGH`` absolute, in the key's unit, or
    ``KEY=PCT%``: the params file's value times ``1 +/- PCT/100``), each key once; with
    none given, the intervals the params file carries (:attr:`Params.intervals`).

    Raises
    ------
    UsageError
        An unknown key, a malformed, empty or reversed range, or one outside the key's
        allowed range: one line naming what is accepted.
    """
    if not texts:
        return {k: v for k, v in params.intervals.items() if k in scatterable()}
    known = scatterable()
    out: dict[str, tuple[float, float]] = {}
    for text in texts:
        key, sep, spread = text.partition("=")
        key, spread = key.strip(), spread.strip()
        if not sep or not spread:
            raise UsageError(
                f"--scatter: {text!r} is not KEY=LOW:HIGH or KEY=PCT% "
                "(e.g. sim.actuator_gain=1.2:1.6 or plant.M=10%)"
            )
        if key not in known:
            raise UsageError(
                f"--scatter: {key!r} is not a key labcli scatters; give one of {', '.join(known)}"
            )
        if key in out:
            raise UsageError(f"--scatter: {key} is given twice; give each key once")
        value = _value(params, key)
        try:
            if spread.endswith("%"):
                share = float(spread[:-1]) / 100.0
                if not 0 <= share < 1:
                    raise UsageError(
                        f"--scatter: {key}={spread}: a share lies in [0%, 100%), got {spread}"
                    )
                low, high = sorted((value * (1 - share), value * (1 + share)))
            else:
                a, colon, b = spread.partition(":")
                if not colon or not a.strip() or not b.strip():
                    raise ValueError
                low, high = float(a), float(b)
        except ValueError:
            raise UsageError(
                f"--scatter: {text!r} is not KEY=LOW:HIGH or KEY=PCT% "
                "(e.g. sim.actuator_gain=1.2:1.6 or plant.M=10%)"
            ) from None
        if not (math.isfinite(low) and math.isfinite(high)) or low > high:
            raise UsageError(
                f"--scatter: {key}={spread} is reversed or not finite; give LOW <= HIGH"
            )
        if not (in_range(key, low) and in_range(key, high)):
            raise UsageError(
                f"--scatter: {key}={spread} leaves the key's allowed range {range_text(key)}"
            )
        out[key] = (low, high)
    return out


def draw_rigs(
    params: Params, scatter: dict[str, tuple[float, float]], n: int, seed: int
) -> dict[str, NDArray]:
    """``n`` rigs from ``scatter``: each key uniform over its range and independent of
    the others, drawn as a Latin hypercube (every share of each range equally filled);
    ``{key: (n,)}``. A zero-width range is its value on every rig."""
    from scipy.stats import qmc

    keys = list(scatter)
    if not keys:
        return {}
    u = qmc.LatinHypercube(d=len(keys), seed=np.random.default_rng(seed)).random(n)
    return {
        k: scatter[k][0] + (scatter[k][1] - scatter[k][0]) * u[:, j] for j, k in enumerate(keys)
    }


def with_rigs(params: Params, values: dict[str, NDArray], members: NDArray) -> Params:
    """``params`` with the drawn ``values`` of rigs ``members`` as per-rig arrays."""
    import dataclasses

    changes: dict[str, dict[str, Any]] = {"plant": {}, "sim": {}}
    for key, v in values.items():
        section, name = key.split(".")
        changes[section][name] = np.asarray(v, float)[members]
    return params.replace(
        plant=dataclasses.replace(params.plant, **changes["plant"]),
        sim=dataclasses.replace(params.sim, **changes["sim"]),
    )


def clopper_pearson(k: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """The exact binomial interval of a share ``k / n`` at ``level``: it holds the true
    share with at least that probability, whatever it is."""
    from scipy.stats import beta

    if n <= 0:
        return 0.0, 1.0
    alpha = 1.0 - level
    low = 0.0 if k == 0 else float(beta.ppf(alpha / 2, k, n - k + 1))
    high = 1.0 if k == n else float(beta.ppf(1 - alpha / 2, k + 1, n - k))
    return low, high


@dataclass
class Candidate:
    """One design and how it did on the drawn rigs."""

    settings: dict[str, float]
    meets: NDArray  # (rigs,) bool
    rise_time: NDArray  # (rigs,) [s], NaN where not reached
    overshoot: NDArray  # (rigs,) [%]
    settling_time: NDArray  # (rigs,) [s]
    peak_volts: NDArray  # (rigs,) the largest voltage asked for [V]
    saturated: NDArray  # (rigs,) bool: the voltage sat at the limit
    aborted: NDArray  # (rigs,) bool: the supervisor stopped the run
    margin: float = 0.0  # the median over rigs of the smallest share left to a limit
    p_each: dict[str, float] = field(default_factory=dict)

    @property
    def rigs(self) -> int:
        return len(self.meets)

    @property
    def p_meet(self) -> float:
        return float(np.mean(self.meets)) if self.rigs else 0.0

    def interval(self) -> tuple[float, float]:
        return clopper_pearson(int(np.count_nonzero(self.meets)), self.rigs)

    def to_dict(self) -> dict[str, Any]:
        """The candidate's entry of ``design.robust.candidates``."""

        def q(values: NDArray, p: float) -> float | None:
            finite = values[np.isfinite(values)]
            return float(np.percentile(finite, p)) if finite.size else None

        low, high = self.interval()
        return {
            **self.settings,
            "p_meet": self.p_meet,
            "p_low": low,
            "p_high": high,
            "rigs": self.rigs,
            "p_each": self.p_each,
            "quantiles": {
                "rise_time": [q(self.rise_time, p) for p in (5, 50, 95)],
                "overshoot_95": q(self.overshoot, 95),
                "settling_time_95": q(self.settling_time, 95),
            },
            "saturated": float(np.mean(self.saturated)) if self.rigs else 0.0,
            "aborted": float(np.mean(self.aborted)) if self.rigs else 0.0,
        }


@dataclass
class RobustAnswer:
    """Every candidate of a robust search and the one chosen (None: none meets the spec
    on any rig)."""

    candidates: list[Candidate]
    best: Candidate | None
    rigs: int
    seed: int
    scatter: dict[str, tuple[float, float]]
    specs: dict[str, float | None]
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """``design.robust`` of ``--json`` and of the run file."""
        return {
            "rigs": self.rigs,
            "seed": self.seed,
            "scatter": {k: [lo, hi] for k, (lo, hi) in self.scatter.items()},
            "specs": self.specs,
            "candidates": [c.to_dict() for c in self.candidates],
            "best": self.best.to_dict() if self.best is not None else None,
            "rig_runs": sum(c.rigs for c in self.candidates),
            "seconds": self.seconds,
        }


def judge(
    rise: NDArray, overshoot: NDArray, aborted: NDArray, tr_max: float | None, os_max: float | None
) -> tuple[NDArray, dict[str, NDArray], NDArray]:
    """Which runs meet every limit (a limit not given is met by any run that reaches the
    metric; a run the supervisor stopped fails), each limit alone, and each run's
    smallest share left to a limit (negative: missed)."""
    each: dict[str, NDArray] = {}
    margins = []
    if tr_max is not None:
        each["rise_time"] = np.isfinite(rise) & (rise <= tr_max) & ~aborted
        margins.append((tr_max - rise) / tr_max)
    if os_max is not None:
        each["overshoot"] = np.isfinite(overshoot) & (overshoot <= os_max) & ~aborted
        margins.append((os_max - overshoot) / max(os_max, 1e-9))
    meets = ~aborted & np.isfinite(rise) & np.isfinite(overshoot)
    for ok in each.values():
        meets &= ok
    if margins:  # a metric not reached leaves no margin: -inf
        margin = np.min(np.nan_to_num(np.vstack(margins), nan=-np.inf), axis=0)
    else:
        margin = np.zeros_like(rise)
    return meets, each, np.where(aborted, -np.inf, margin)


class _StepSink:
    """Keeps what the step metrics need of every rig: the cart's position ``(n, steps)``
    and the largest voltage asked for (not the other signals: a batch's memory is its
    members times its samples)."""

    takes_rigs = True

    def __init__(self, n: int, steps: int) -> None:
        self.t = np.zeros(steps)
        self.x = np.zeros((n, steps))
        self.peak = np.zeros(n)

    def append(self, run: int, block: dict[str, NDArray], start: int | None = None) -> None:
        """Copy the block's ``t`` and ``x`` ``(samples, rigs)`` into place, and keep the
        largest ``|u_cmd|`` (the loop hands each signal apart; ``start`` is given)."""
        at = 0 if start is None else start
        for name, values in block.items():
            if name == "t":
                self.t[at : at + len(values)] = values
            elif name == "x":
                self.x[:, at : at + len(values)] = values.T
            elif name == "u_cmd" and len(values):
                self.peak = np.maximum(self.peak, np.nanmax(np.abs(values), axis=0))

    def flush(self) -> None:
        """Nothing to make durable."""


def step_runs(
    params: Params,
    request: Any,
    controller_of: Callable[[NDArray], Any],
    step: float,
    rate: float,
    duration: float,
    seed: int,
    values: dict[str, NDArray],
    design_of_member: NDArray,
    rig_of_member: NDArray,
    advance: Callable[[int], None] | None = None,
) -> dict[str, NDArray]:
    """Design ``design_of_member[i]`` on drawn rig ``rig_of_member[i]`` for each member
    ``i``: arrays of the step metrics the lab's analysis takes, the largest voltage asked
    for, saturation and aborts, one entry per member.

    The members run in batches of :data:`CHUNK_MEMBERS` that keep only the metrics;
    every member's noise is drawn from ``seed``, as the run of that rig alone.
    ``advance(members done)`` is called after each batch."""
    from dataclasses import replace

    from labcli.analysis import step_metrics_batch
    from labcli.backends import model_backend
    from labcli.runner import RunSpec, run_loop
    from labcli.signals import Step

    total = len(design_of_member)
    out = {
        name: np.full(total, np.nan)
        for name in ("rise_time", "overshoot", "settling_time", "peak_volts")
    }
    out["aborted"] = np.zeros(total, bool)
    out["saturated"] = np.zeros(total, bool)
    spec = RunSpec(rate=rate, duration=duration)
    vmax = float(params.rig.vmax)
    for a in range(0, total, CHUNK_MEMBERS):
        members = np.arange(a, min(a + CHUNK_MEMBERS, total))
        design_of, rig_of = design_of_member[members], rig_of_member[members]
        batch = with_rigs(params, values, rig_of)
        m = len(members)
        req = replace(request, params=batch, n=m, seeds=(seed,) * m, realtime=False)
        sink = _StepSink(m, spec.samples)
        outcome = run_loop(
            model_backend(req), controller_of(design_of), Step(step).values, spec, batch.rig, sink
        )
        if outcome.late is not None:
            raise outcome.late
        stopped = np.array([r.reason is not None for r in outcome.rigs])
        for i, rig in enumerate(outcome.rigs):  # what follows a rig's end is not its own
            if rig.samples < spec.samples:
                sink.x[i, rig.samples :] = sink.x[i, max(rig.samples - 1, 0)]
        metrics = step_metrics_batch(sink.t, sink.x, reference=step)
        for name in ("rise_time", "overshoot", "settling_time"):
            out[name][members] = np.where(stopped, np.nan, metrics[name])
        asked = sink.peak
        out["peak_volts"][members] = asked
        out["saturated"][members] = asked >= vmax * (1 - 1e-9)
        out["aborted"][members] = stopped
        if advance is not None:
            advance(int(members[-1]) + 1)
    return out


def choose(candidates: list[Candidate]) -> Candidate | None:
    """The candidate most likely to meet the spec; those within one standard error of
    the best P are told apart by their margin to the limits, then by the smallest peak
    voltage. None when no candidate meets it on any rig."""
    if not candidates:
        return None
    top = max(c.p_meet for c in candidates)
    if top <= 0:
        return None
    leader = max(candidates, key=lambda c: (c.p_meet, c.rigs))
    se = math.sqrt(top * (1 - top) / leader.rigs) if leader.rigs else 0.0
    # only those run on as many rigs as the leader: a candidate left behind by the race
    # has a P of fewer rigs, not one to weigh against the leader's
    close = [c for c in candidates if c.p_meet >= top - se and c.rigs == leader.rigs]
    return min(close, key=lambda c: (-round(c.margin, 9), float(np.median(c.peak_volts))))


#: the racing's first round of rigs; each later round doubles the rigs run so far
FIRST_ROUND = 50


def rounds(rigs: int) -> list[int]:
    """How many rigs have run after each round of the race: :data:`FIRST_ROUND`, then
    doubling, ending at ``rigs`` (one round when there are no more than that)."""
    out = [min(rigs, FIRST_ROUND)]
    while out[-1] < rigs:
        out.append(min(rigs, 2 * out[-1]))
    return out


def robust_search(
    params: Params,
    request: Any,
    grid: Sequence[dict[str, float]],
    controller_of: Callable[[NDArray], Any],
    step: float,
    rate: float,
    duration: float,
    seed: int,
    scatter: dict[str, tuple[float, float]],
    rigs: int,
    tr_max: float | None,
    os_max: float | None,
    progress: Callable[[str, int, int], None] | None = None,
) -> RobustAnswer:
    """P(meet) of each design of ``grid`` (its settings, e.g. ``{"K": 16.2}``) on up to
    ``rigs`` rigs drawn from ``scatter``; ``controller_of(design indices)`` is their
    runtime controller, one per member.

    A race (successive halving): every design runs on the first rigs; after each round
    (:func:`rounds`) a design goes on only while its interval's upper end still reaches
    the leader's lower end, so that the rigs go to the designs that may be the best.
    Every design runs on the same rigs in the same order (common random numbers), and
    each reports the rigs it ran on. With no scatter (or a zero-width one) every rig is
    the params file's own, so P is 1 or 0: the ``rig`` search. ``progress(what, done,
    total)`` hears of the rig runs as each round ends (the total: those done and those
    the race's survivors have left)."""
    import time

    started = time.perf_counter()
    values = draw_rigs(params, scatter, rigs, seed)
    names = ("rise_time", "overshoot", "settling_time", "peak_volts", "saturated", "aborted")
    runs: list[dict[str, list[NDArray]]] = [{n: [] for n in names} for _ in grid]
    alive = np.arange(len(grid))
    done = 0
    ran = 0
    say = progress or (lambda what, done, total: None)
    say("robust search", 0, len(grid) * rigs)
    for upto in rounds(rigs):
        fresh = np.arange(done, upto)
        designs = np.repeat(alive, len(fresh))
        on = np.tile(fresh, len(alive))
        left = len(designs) + len(alive) * (rigs - upto)  # if every survivor runs on

        def advance(members: int, ran: int = ran, left: int = left) -> None:
            say("robust search", ran + members, ran + left)

        out = step_runs(params, request, controller_of, step, rate, duration, seed, values,
                        designs, on, advance)  # fmt: skip
        for k, d in enumerate(alive):
            part = slice(k * len(fresh), (k + 1) * len(fresh))
            for n in names:
                runs[d][n].append(out[n][part])
        done = upto
        ran += len(designs)
        meets = {
            int(d): judge(
                np.concatenate(runs[d]["rise_time"]),
                np.concatenate(runs[d]["overshoot"]),
                np.concatenate(runs[d]["aborted"]),
                tr_max,
                os_max,
            )[0]
            for d in alive
        }
        bounds = {d: clopper_pearson(int(np.count_nonzero(m)), len(m)) for d, m in meets.items()}
        floor = max(low for low, _ in bounds.values())
        alive = np.array([d for d in alive if bounds[int(d)][1] >= floor], dtype=int)
        say("robust search", ran, ran + len(alive) * (rigs - done))
    candidates = []
    for d, settings in enumerate(grid):
        got = {n: np.concatenate(runs[d][n]) for n in names}
        meets, each, margin = judge(
            got["rise_time"], got["overshoot"], got["aborted"], tr_max, os_max
        )
        candidates.append(
            Candidate(
                dict(settings),
                meets,
                got["rise_time"],
                got["overshoot"],
                got["settling_time"],
                got["peak_volts"],
                got["saturated"].astype(bool),
                got["aborted"].astype(bool),
                margin=float(np.median(margin)),
                p_each={k: float(np.mean(v)) for k, v in each.items()},
            )
        )
    return RobustAnswer(
        candidates,
        choose(candidates),
        rigs,
        seed,
        scatter,
        {"tr_max": tr_max, "os_max": os_max},
        time.perf_counter() - started,
    )
