"""The fit: the rig's keys that make the simulator replay the recorded runs best.

Each candidate rig replays every run's recorded voltage (:mod:`labcli.identification.replay`)
and is scored by the mean squared difference between the simulated and the recorded
motion, each run scaled by its own travel. The cart's stick and slip make this cost
non-smooth, so a global search (scipy's ``differential_evolution``, vectorised: each
member of its population is one rig of a batch replay, the delay an integer) comes first
and a local derivative-free polish (Powell) after. The cart is fitted first; the
pendulum's keys after, with the cart's fixed.

A key the runs do not determine keeps its base value and says why (:class:`KeyFit`):
its cost is flat, it is bound to another key (a correlation near 1), its value sits at
the edge of its search range, or its interval is wider than that range.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labcli.backends.sim_kernel import actuator, pack
from labcli.identification.keys import KEYS
from labcli.identification.records import Record, wrap
from labcli.identification.replay import replay
from labcli.params import Params

#: blocks each run is cut into for the bootstrap's weights
BLOCKS = 4
#: a key whose cost rises by less than this share of the best cost (plus the floor) when
#: moved by a tenth of its value is flat
FLAT_SHARE = 0.01
#: (the floor only absorbs arithmetic: a replay is deterministic, and a noise-free run's
#: cost, a twelfth of a squared count, is far below any fixed share of a noisy one's)
FLAT_FLOOR = 1e-13
#: a correlation above this binds two keys
BOUND_CORRELATION = 0.995
#: the length of the runs' stretches whose residuals the intervals treat as dependent [s]
CLUSTER_SECONDS = 0.1
#: where a swinging pendulum's replay ends: the angle from hanging [rad]
SWING_LIMIT = 0.6
#: nuisance keys of the pendulum's fit (not written to a params file): the swing's true
#: start angle over the encoder's first reading [rad], and its start rate [rad/s]
START_ANGLE, START_RATE = "start.theta", "start.thetadot"
NUISANCE = {START_ANGLE: (-0.005, 0.005), START_RATE: (-0.05, 0.05)}


@dataclass
class KeyFit:
    """What the fit found for one key.

    ``value`` is what the output file gets: the fitted value if ``identifiable``, else
    the base value; ``low``/``high`` the 95 % interval of the fitted value (None if not
    identifiable); ``why`` why not, and the experiment that would determine it.
    """

    key: str
    value: float
    base: float
    fitted: float | None = None
    low: float | None = None
    high: float | None = None
    identifiable: bool = True
    why: str | None = None

    def to_dict(self, rate: float | None = None) -> dict:
        """The key's entry of ``--json``'s ``fitted``: ``value``, ``low``, ``high`` and
        ``base`` in ``unit``; the delay, fitted in whole ticks of the runs' ``rate``
        [Hz], adds ``seconds``: the same four in its own unit."""
        out = {
            "value": self.value,
            "low": self.low,
            "high": self.high,
            "base": self.base,
            "identifiable": self.identifiable,
            "why": self.why,
            "unit": "ticks" if self.key == "sim.actuation_delay" else KEYS[self.key].unit,
        }
        if self.key == "sim.actuation_delay" and rate:
            out["seconds"] = {
                k: (None if v is None else v / rate)
                for k, v in (("value", self.value), ("low", self.low), ("high", self.high),
                             ("base", self.base))
            }  # fmt: skip
        return out

    def shown(self, value: float | None, rate: float | None) -> str:
        """``value`` as the terminal shows it: the delay in ms with its ticks beside it."""
        if value is None:
            return ""
        if self.key == "sim.actuation_delay" and rate:
            return f"{value / rate * 1000:.4g} ms ({value:.3g} ticks)"
        return f"{value:.4g}"


def base_value(base: Params, key: str, rate: float) -> float:
    """The base file's value of ``key`` (the delay in ticks at ``rate``)."""
    section, name = key.split(".")
    value = float(getattr(getattr(base, section), name))
    return round(value * rate) if key == "sim.actuation_delay" else value


class Replayer:
    """Score candidate rigs against recorded runs (one batch replay per run).

    Parameters
    ----------
    base
        The parameters every key not being fitted comes from.
    records
        The runs, each replayed from rest at its first sample.
    signal
        ``x`` (the cart's motion) or ``both`` (the cart's and the pendulum's, each run
        scaled by its own range).
    jobs
        Threads a population is split across.
    """

    def __init__(
        self, base: Params, records: Sequence[Record], signal: str = "x", jobs: int = 1
    ) -> None:
        self.base = base
        self.records = list(records)
        self.signal = signal
        self.jobs = max(1, int(jobs))
        self.rate = self.records[0].rate
        self.weights = np.ones((len(self.records), BLOCKS))
        # each run's range of x and of the unwrapped angle (at least 1e-3): the scales of
        # its residuals
        self.scales = [
            (
                max(float(np.ptp(r.x)), 1e-3),
                max(float(np.ptp(np.unwrap(r.theta))), 1e-3) if len(r.theta) else 1e-3,
            )
            for r in self.records
        ]

    def tables(
        self, values: dict[str, np.ndarray], n: int, record: Record
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The integrator's, the actuator's and the delay table of ``n`` rigs whose
        ``values`` differ from the base."""
        base, rate = self.base, self.rate
        sim, plant, rig = base.sim, base.plant, base.rig

        def get(key: str) -> np.ndarray:
            v = values.get(key)
            return np.broadcast_to(
                np.asarray(base_value(base, key, rate) if v is None else v, float), (n,)
            )

        coulomb = get("sim.cart_coulomb_friction")
        changed = dataclasses.replace(
            sim,
            cart_viscous_damping=get("sim.cart_viscous_damping"),
            cart_coulomb_friction=coulomb,
            cart_static_friction=np.maximum(get("sim.cart_static_friction"), coulomb),
            pivot_damping=get("sim.pivot_damping"),
            actuator_gain=get("sim.actuator_gain"),
            amplifier_limit=get("sim.amplifier_limit"),
        )
        P = pack(plant, changed, n)
        P[:, 2] = get("plant.Lp")
        # the simulator's own actuator path; the wiring is the candidate's sign times the
        # sign the run was made with (the direction it moved)
        act = actuator(rig, changed, n, wiring=get("rig.motor_sign") * record.motor_sign)
        delay = np.rint(get("sim.actuation_delay")).astype(np.int64)
        return P, act, delay

    def _start(self, values: dict[str, np.ndarray], n: int, record: Record) -> np.ndarray:
        """The replay's first state of ``n`` rigs: at rest, the swing where the encoder
        read it, give or take what the nuisance keys say (a count of quantisation, a
        release not quite at rest)."""
        start = np.zeros((n, 4))
        start[:, 2] = record.theta[0] + np.broadcast_to(values.get(START_ANGLE, 0.0), (n,))
        start[:, 3] = np.broadcast_to(values.get(START_RATE, 0.0), (n,))
        return start

    def _in_threads(self, part: Callable[[slice], Any], n: int) -> list[Any]:
        """``part`` of each slice of ``n`` rigs, the slices split across :attr:`jobs`
        threads (the replay holds no lock of Python's)."""
        chunks = [slice(a[0], a[-1] + 1) for a in np.array_split(np.arange(n), self.jobs) if len(a)]
        if len(chunks) == 1:
            return [part(chunks[0])]
        from labcli.interrupts import uninterruptible

        pool = ThreadPoolExecutor(len(chunks))
        try:
            return list(pool.map(part, chunks))
        finally:
            # a stop waits here for the replays under way (a fraction of a second), held
            # from a second Ctrl-C: a thread left running is joined as Python exits,
            # where a signal kills it with a traceback (exit -2, not 130)
            with uninterruptible():
                pool.shutdown(wait=True, cancel_futures=True)

    def simulate(
        self, values: dict[str, np.ndarray], n: int, record: Record
    ) -> tuple[np.ndarray, np.ndarray]:
        """x and the true angle theta ``(n, T)`` of ``n`` rigs replaying
        ``record``, the population split across :attr:`jobs` threads."""
        P, act, delay = self.tables(values, n, record)
        start = self._start(values, n, record)
        half = float(self.base.plant.half_track)

        def part(sl: slice) -> tuple[np.ndarray, np.ndarray]:
            return replay(
                record.u, P[sl], act[sl], delay[sl], record.rate, record.pendulum, half, start[sl]
            )

        parts = self._in_threads(part, n)
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def _scaled(self, r: int, x: np.ndarray, th: np.ndarray) -> np.ndarray:
        """The scaled differences between replay ``x``, ``th`` and record ``r``."""
        record = self.records[r]
        x_scale, theta_scale = self.scales[r]
        res = (x - record.x) / x_scale
        if self.signal == "both":
            res = np.concatenate([res, wrap(th - record.theta) / theta_scale], axis=1)
        return res

    def residuals(self, values: dict[str, np.ndarray], n: int, record: Record) -> np.ndarray:
        """``(n, T)`` (or ``(n, 2T)`` with the pendulum) scaled differences between the
        replay and the recording."""
        x, th = self.simulate(values, n, record)
        return self._scaled(self.records.index(record), x, th)

    def weighted_residuals(self, values: dict[str, np.ndarray], n: int) -> np.ndarray:
        """``(n, N)`` residuals of every run whose squares sum to :meth:`cost`."""
        out = []
        for r, record in enumerate(self.records):
            res = self.residuals(values, n, record)
            T = len(record.u)
            blocks = np.array_split(np.arange(T), BLOCKS)
            share = np.zeros(T)
            for b, rows in enumerate(blocks):
                if len(rows):
                    share[rows] = self.weights[r, b] / len(rows)
            width = res.shape[1] // T  # the angle's columns follow the cart's
            out.append(res * np.sqrt(np.tile(share, width) / self.weights.sum()))
        return np.concatenate(out, axis=1)

    def cost(self, values: dict[str, np.ndarray], n: int) -> np.ndarray:
        """The weighted mean squared scaled residual of ``n`` rigs over every run; each
        thread replays its share of the rigs through every run (one hand-over a call)."""
        tables = [self.tables(values, n, record) for record in self.records]
        starts = [self._start(values, n, record) for record in self.records]
        half = float(self.base.plant.half_track)

        def part(sl: slice) -> np.ndarray:
            total = np.zeros(sl.stop - sl.start)
            for r, record in enumerate(self.records):
                P, act, delay = tables[r]
                x, th = replay(
                    record.u, P[sl], act[sl], delay[sl], record.rate, record.pendulum, half,
                    starts[r][sl],
                )  # fmt: skip
                sq = self._scaled(r, x, th) ** 2
                for b, block in enumerate(np.array_split(sq, BLOCKS, axis=1)):
                    if block.shape[1]:
                        total += self.weights[r, b] * block.mean(axis=1)
            return total

        return np.concatenate(self._in_threads(part, n)) / self.weights.sum()


@dataclass
class StageFit:
    """The best values of one stage's keys and what is known about each."""

    values: dict[str, float]
    cost: float
    keys: dict[str, KeyFit] = field(default_factory=dict)
    evaluations: int = 0


def _vector_to_values(names: Sequence[str], X: np.ndarray) -> dict[str, np.ndarray]:
    """Candidate values from the optimiser's ``(len(names), S)`` array (the static
    friction is searched as its excess over the Coulomb friction)."""
    values = {name: X[i] for i, name in enumerate(names)}
    if "sim.cart_static_friction" in values:
        coulomb = values.get("sim.cart_coulomb_friction")
        if coulomb is not None:
            values["sim.cart_static_friction"] = coulomb + values["sim.cart_static_friction"]
    return values


def _bounds(names: Sequence[str], limits: dict[str, tuple[float, float]]) -> list:
    return [limits.get(n, NUISANCE.get(n) or (KEYS[n].low, KEYS[n].high)) for n in names]


def search(
    replayer: Replayer,
    names: Sequence[str],
    fixed: dict[str, float],
    seed: int,
    limits: dict[str, tuple[float, float]] | None = None,
    maxiter: int = 200,
    popsize: int = 10,
    progress: Callable[[str], None] | None = None,
    x0: dict[str, float] | None = None,
) -> StageFit:
    """The global search then the local polish of the continuous ``names`` (the delay
    as whole ticks), every other key at ``fixed`` or the base; ``x0`` (values of
    ``names``) joins the search's first population."""
    from scipy.optimize import differential_evolution, minimize

    limits = limits or {}
    names = list(names)
    bounds = _bounds(names, limits)
    integral = np.array([n == "sim.actuation_delay" for n in names])
    counter = {"n": 0}

    def batch(X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, float).T).T  # (K, S)
        S = X.shape[1]
        counter["n"] += S
        values = {**{k: np.full(S, v) for k, v in fixed.items()}, **_vector_to_values(names, X)}
        return replayer.cost(values, S)

    generation = {"i": 0}

    def tell(*_args: Any, **_kw: Any) -> bool:
        generation["i"] += 1
        if progress is not None:
            progress(f"global search, generation {generation['i']}")
        return False

    found = differential_evolution(
        batch,
        bounds,
        vectorized=True,
        updating="deferred",
        integrality=integral if integral.any() else None,
        popsize=popsize,
        maxiter=maxiter,
        tol=1e-4,
        mutation=(0.5, 1.0),
        recombination=0.8,
        seed=seed,
        polish=False,
        init="sobol" if x0 is None else _around(x0, names, bounds, popsize, seed),
        callback=tell,
    )
    best = np.asarray(found.x, float)
    cont = [i for i, is_int in enumerate(integral) if not is_int]
    if cont:
        if progress is not None:
            progress("local polish")

        def one(z: np.ndarray) -> float:
            x = best.copy()
            x[cont] = z
            return float(batch(x[:, None])[0])

        polished = minimize(
            one,
            best[cont],
            method="Powell",
            bounds=[bounds[i] for i in cont],
            options={"xtol": 1e-5, "ftol": 1e-9, "maxfev": 400},
        )
        if polished.fun <= found.fun:
            best[cont] = polished.x
        best, used = _gauss_newton(replayer, names, best, cont, fixed, bounds)
        counter["n"] += used
    values = {k: float(v[0]) for k, v in _vector_to_values(names, best[:, None]).items()}
    return StageFit(values, float(batch(best[:, None])[0]), evaluations=counter["n"])


def _gauss_newton(
    replayer: Replayer,
    names: Sequence[str],
    best: np.ndarray,
    cont: Sequence[int],
    fixed: dict[str, float],
    bounds: list,
) -> tuple[np.ndarray, int]:
    """The least-squares finish of the search from ``best`` (trust-region steps on the
    replays' residuals, each Jacobian one batch of replays): the polish's direction
    search stops short of the minimum by more than the noise-free runs' spread, which
    the intervals would then miss. Returns the new ``best`` (never worse) and the
    replays it took."""
    from scipy.optimize import least_squares

    lo, hi = np.array([bounds[i] for i in cont], float).T
    used = {"n": 0}

    def at(Z: np.ndarray) -> np.ndarray:
        X = np.repeat(best[:, None], Z.shape[1], axis=1)
        X[list(cont)] = Z
        S = X.shape[1]
        used["n"] += S
        values = {**{k: np.full(S, v) for k, v in fixed.items()}, **_vector_to_values(names, X)}
        return replayer.weighted_residuals(values, S)

    def fun(z: np.ndarray) -> np.ndarray:
        return at(np.asarray(z, float)[:, None])[0]

    def jac(z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, float)
        h = 1e-4 * np.abs(z) + 1e-6 * (hi - lo)
        h = np.where(z + h > hi, -h, h)
        Z = np.repeat(z[:, None], len(z) + 1, axis=1)
        Z[np.arange(len(z)), np.arange(1, len(z) + 1)] += h
        R = at(Z)
        return ((R[1:] - R[0]) / h[:, None]).T

    x0 = np.clip(best[list(cont)], lo, hi)
    start = fun(x0)
    try:
        out = least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale="jac", max_nfev=40)
    except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - a degenerate Jacobian
        return best, used["n"]
    if float(out.fun @ out.fun) < float(start @ start):
        best = best.copy()
        best[list(cont)] = out.x
    return best, used["n"]


def _around(
    x0: dict[str, float], names: Sequence[str], bounds: list, popsize: int, seed: int
) -> np.ndarray:
    """A first population scattered about ``x0`` (a fifth of each value, a twentieth of
    each range; the delay a tick either way; the static friction's excess over its
    range's first third), ``x0`` itself its first member."""
    rng = np.random.default_rng(seed)
    S = popsize * len(names)
    lo, hi = np.array(bounds, float).T
    centre = np.array([_excess(x0, n) for n in names])
    spread = 0.2 * np.abs(centre) + 0.05 * (hi - lo)
    pop = centre + spread * rng.uniform(-1.0, 1.0, (S, len(names)))
    for j, n in enumerate(names):
        if n == "sim.actuation_delay":
            pop[:, j] = centre[j] + rng.integers(-1, 2, S)
        elif n == "sim.cart_static_friction":
            pop[:, j] = rng.uniform(0.0, (hi[j] - lo[j]) / 3.0, S)
    pop[0] = centre
    return np.clip(pop, lo, hi)


def refit(
    replayer: Replayer,
    names: Sequence[str],
    start: dict[str, float],
    fixed: dict[str, float],
    limits: dict[str, tuple[float, float]] | None = None,
) -> dict[str, float]:
    """A local refit of the continuous ``names`` from ``start`` (the bootstrap's
    replicates: the same runs, reweighted); never worse than ``start``."""
    from scipy.optimize import minimize

    cont = [n for n in names if n != "sim.actuation_delay"]
    held = {**fixed, **{n: start[n] for n in names if n not in cont}}
    bounds = _bounds(cont, limits or {})
    x0 = np.clip([_excess(start, n) for n in cont], *np.array(bounds).T)

    def one(z: np.ndarray) -> float:
        values = {**{k: np.array([v]) for k, v in held.items()}}
        values.update(_vector_to_values(cont, np.asarray(z, float)[:, None]))
        return float(replayer.cost(values, 1)[0])

    # Nelder-Mead from a simplex a twentieth of each value wide: it steps over the small
    # kinks of stick and slip that stall a line search at the first answer
    lo, hi = np.array(bounds, float).T
    simplex = np.vstack(
        [
            x0,
            *(
                np.clip(
                    x0 + np.eye(len(x0))[i] * (0.05 * abs(x0[i]) + 0.01 * (hi[i] - lo[i])), lo, hi
                )
                for i in range(len(x0))
            ),
        ]
    )
    out = minimize(
        one,
        x0,
        method="Nelder-Mead",
        bounds=bounds,
        options={"initial_simplex": simplex, "xatol": 1e-6, "fatol": 1e-14, "maxfev": 400},
    )
    if not out.fun <= one(x0):
        out.x = x0
    found = {k: float(v[0]) for k, v in _vector_to_values(cont, out.x[:, None]).items()}
    return {**{n: start[n] for n in names}, **found}


def _excess(values: dict[str, float], name: str) -> float:
    """A value as the search holds it (the static friction as its excess)."""
    if name == "sim.cart_static_friction" and "sim.cart_coulomb_friction" in values:
        return values[name] - values["sim.cart_coulomb_friction"]
    return values[name]


def judge(
    replayer: Replayer,
    stage: StageFit,
    names: Sequence[str],
    fixed: dict[str, float],
    limits: dict[str, tuple[float, float]] | None = None,
) -> dict[str, dict]:
    """For each key of ``names``: its Jacobian interval and whether the cost determines
    it (flat, bound to another key, at the edge of its range). Returns per key
    ``{low, high, why}`` (``why`` None when it is determined)."""
    limits = limits or {}
    best = stage.values
    cont = [n for n in names if n != "sim.actuation_delay"]
    out: dict[str, dict] = {n: {"low": None, "high": None, "why": None} for n in names}
    c0 = stage.cost
    # profiles: each key moved a tenth of its value (or of its range, near zero) both ways
    trials: list[dict[str, float]] = []
    for n in cont:
        lo, hi = limits.get(n, (KEYS[n].low, KEYS[n].high))
        step = max(0.1 * abs(best[n]), 0.02 * (hi - lo))
        for sign in (-1.0, 1.0):
            v = dict(best)
            v[n] = best[n] + sign * step
            if n == "sim.cart_coulomb_friction" and "sim.cart_static_friction" in best:
                v["sim.cart_static_friction"] = best["sim.cart_static_friction"] + sign * step
            trials.append(v)
    if "sim.actuation_delay" in names:
        for sign in (-1.0, 1.0):
            v = dict(best)
            v["sim.actuation_delay"] = best["sim.actuation_delay"] + sign
            trials.append(v)
    if trials:
        S = len(trials)
        values = {k: np.full(S, val) for k, val in fixed.items()}
        for k in trials[0]:
            values[k] = np.array([t[k] for t in trials])
        costs = replayer.cost(values, S)
        at = 0
        for n in [*cont, *(["sim.actuation_delay"] if "sim.actuation_delay" in names else [])]:
            lower, upper = costs[at], costs[at + 1]
            at += 2
            lo, hi = limits.get(n, (KEYS[n].low, KEYS[n].high))
            moved = [c for c, inside in ((lower, best[n] - 1e-12 > lo), (upper, True)) if inside]
            if n == "sim.actuation_delay":
                moved = [c for c, inside in ((lower, best[n] >= 1), (upper, True)) if inside]
            rise = min(moved) - c0
            if rise < FLAT_SHARE * c0 + FLAT_FLOOR:
                out[n]["why"] = (
                    f"the runs' cost is flat in it (moving it by a tenth changes the fit by "
                    f"{max(rise, 0) / max(c0, 1e-300):.1%})"
                )
    # the Jacobian of the scaled residuals: intervals and correlations
    if cont:
        steps = np.array(
            [max(1e-4 * abs(best[n]), 1e-5 * (KEYS[n].high - KEYS[n].low)) for n in cont]
        )
        S = len(cont) + 1
        values = {k: np.full(S, val) for k, val in fixed.items()}
        for k in best:
            values[k] = np.full(S, best[k])
        for j, n in enumerate(cont):
            values[n] = values[n].copy()
            values[n][j + 1] += steps[j]
            if n == "sim.cart_coulomb_friction" and "sim.cart_static_friction" in best:
                values["sim.cart_static_friction"] = values["sim.cart_static_friction"].copy()
                values["sim.cart_static_friction"][j + 1] += steps[j]
        parts = [replayer.residuals(values, S, rec) for rec in replayer.records]
        res = np.concatenate(parts, axis=1)
        J = ((res[1:] - res[0]) / steps[:, None]).T  # (N, K)
        cov, z = _covariance(
            J,
            res[0],
            _stretches(replayer.records, parts),
            _counts(replayer.records, parts, replayer.scales),
        )
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        # which keys the runs tell apart is the Jacobian's own (the noise aside)
        shape = np.linalg.pinv(J.T @ J)
        spread = np.sqrt(np.maximum(np.diag(shape), 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = shape / np.outer(spread, spread)
        for j, n in enumerate(cont):
            out[n]["low"] = best[n] - z * sd[j]
            out[n]["high"] = best[n] + z * sd[j]
            for i, other in enumerate(cont):
                if i != j and np.isfinite(corr[i, j]) and abs(corr[i, j]) > BOUND_CORRELATION:
                    if out[n]["why"] is None:
                        out[n]["why"] = (
                            f"bound to {other} (correlation {corr[i, j]:.3f}): the runs "
                            "determine only a combination of the two"
                        )
    for n in names:
        lo, hi = limits.get(n, (KEYS[n].low, KEYS[n].high))
        edge = 0.005 * (hi - lo)
        at_low = best[n] - lo < edge and not KEYS[n].physical_low
        if out[n]["why"] is None and (at_low or hi - best[n] < edge):
            out[n]["why"] = f"the best value sits at the edge of the search range [{lo:g}, {hi:g}]"
    return out


def _stretches(records: Sequence[Record], parts: Sequence[np.ndarray]) -> np.ndarray:
    """The stretch of each residual column for the sandwich covariance: at least
    :data:`CLUSTER_SECONDS` of one run (its x and angle columns together)."""
    ids, first = [], 0
    for record, part in zip(records, parts, strict=True):
        T = len(record.u)
        width = max(int(round(CLUSTER_SECONDS * record.rate)), 1)
        block = np.arange(T) // width
        ids.append(first + np.tile(block, part.shape[1] // T))
        first += int(block[-1]) + 1
    return np.concatenate(ids)


def _counts(
    records: Sequence[Record], parts: Sequence[np.ndarray], scales: Sequence[tuple[float, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """For each residual column: the run of samples over which its encoder read one
    count (its quantisation error is one draw there), and the size of that count in the
    residuals' scaled units (the smallest step the signal takes; 0 if it never moves)."""
    ids, size, first = [], [], 0
    for record, part, scale in zip(records, parts, scales, strict=True):
        signals = [record.x, record.theta][: part.shape[1] // len(record.u)]
        for signal, unit in zip(signals, scale, strict=False):
            steps = np.abs(np.diff(signal))
            moved = steps > 1e-12
            count = float(np.min(steps[moved])) if moved.any() else 0.0
            run = np.concatenate([[0], np.cumsum(moved)])
            ids.append(first + run)
            first += int(run[-1]) + 1
            size.append(np.full(len(signal), count / unit))
    return np.concatenate(ids), np.concatenate(size)


def _covariance(
    J: np.ndarray,
    r: np.ndarray,
    stretches: np.ndarray,
    counts: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, float]:
    """The covariance of least-squares estimates with Jacobian ``J`` ``(N, k)`` and
    residuals ``r`` ``(N,)``, and the two-sided 95 % quantile to scale it by.

    Two sources, added. The noise: the residuals of a replay are not independent (a
    misfit spans a swing), so the spread is taken from whole ``stretches`` of the runs
    (the cluster-robust sandwich, with its small-sample factor and Student's t on the
    stretches' degrees of freedom), never narrower than with independent residuals.
    The encoders' quantisation: an error uniform over one count (variance 1/12 of its
    square) that is one draw for as long as the encoder reads the same count, which the
    residuals cannot show (a cart at rest keeps one error to the run's end, and a
    noise-free fit absorbs it)."""
    from scipy.stats import t as student

    N, k = J.shape
    inverse = np.linalg.pinv(J.T @ J)
    naive = float(r @ r) / max(N - k, 1) * inverse
    B = int(stretches.max()) + 1
    scores = np.zeros((B, k))
    np.add.at(scores, stretches, J * r[:, None])
    dof = max(B - k, 1)
    robust = inverse @ (scores.T @ scores) @ inverse * (B / dof) * ((N - 1) / max(N - k, 1))
    scale = np.sqrt(np.maximum(np.diag(naive), 0) / np.maximum(np.diag(robust), 1e-300))
    noise = robust * np.outer(np.maximum(scale, 1.0), np.maximum(scale, 1.0))
    run, size = counts
    gain = (J @ inverse) * size[:, None]  # each column's influence on the estimates
    draws = np.zeros((int(run.max()) + 1, k))
    np.add.at(draws, run, gain)
    return noise + draws.T @ draws / 12.0, float(student.ppf(0.975, dof))


def bootstrap(
    replayer: Replayer,
    stage: StageFit,
    names: Sequence[str],
    fixed: dict[str, float],
    count: int,
    seed: int,
    progress: Callable[[str], None] | None = None,
    limits: dict[str, tuple[float, float]] | None = None,
) -> dict[str, tuple[float, float]]:
    """95 % intervals of ``names`` from ``count`` refits with the runs' blocks reweighted
    (Bayesian bootstrap: Dirichlet weights over blocks of every run)."""
    rng = np.random.default_rng(seed)
    rows = []
    saved = replayer.weights
    try:
        for i in range(count):
            replayer.weights = rng.dirichlet(np.ones(saved.size)).reshape(saved.shape)
            rows.append(refit(replayer, names, stage.values, fixed, limits))
            if progress is not None:
                progress(f"bootstrap {i + 1} of {count}")
    finally:
        replayer.weights = saved
    out = {}
    for n in names:
        v = np.array([r[n] for r in rows])
        out[n] = (float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5)))
    return out
