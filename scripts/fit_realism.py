"""Identify the simulator's realism so the virtual IP02 behaves like the course's rig.

Reruns the fit from scratch and prints the chosen values and the resulting table against
the hardware observations of LABBOOK section 3 ("step-p"):

- K = 16.2, 0.15 m step: overshoot below 1 %, steady-state error 0.004 to 0.012 m, rise
  time within 15 % of 0.40 s (rig: 0.024 %, 0.0079 m, 0.4028 s);
- K = 29.3: overshoot between 1 and 6 % (rig: 3.05 %);
- gains 20 to 70 step 2: the smallest meeting tr <= 0.2 s lies in [38, 65] (rig: 54), the
  largest meeting Mp <= 5 % in [26, 40] (rig: 34);
- the steady-state error falls as K grows.

Every candidate and gain is one rig of a single batch run of the shared runner, so the
whole fit is a few batch simulations. Usage:

    python scripts/fit_realism.py            # the fit, then the table for the chosen values
    python scripts/fit_realism.py --check    # only the table for data/params/ip02.toml
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys

import numpy as np

from labcli.analysis import step_metrics_batch
from labcli.backends.sim import SimBackend, Start
from labcli.controllers import ProportionalController
from labcli.params import load_params
from labcli.runner import MemorySink, RunSpec, run_loop

STEP = 0.15
DURATION = 3.0
SWEEP = np.arange(20.0, 71.0, 2.0)
GAINS = np.concatenate([[16.2, 29.3], SWEEP])
FIT_KEYS = (
    "actuator_gain",
    "amplifier_limit",
    "cart_viscous_damping",
    "cart_coulomb_friction",
    "cart_static_friction",
)


def simulate(base, candidates: list[dict[str, float]], seed: int = 0) -> list[dict]:
    """Step metrics of every gain for every candidate (one batch of rigs)."""
    n_g = len(GAINS)
    n = len(candidates) * n_g
    fields = {key: np.repeat([c[key] for c in candidates], n_g) for key in FIT_KEYS}
    params = base.replace(sim=dataclasses.replace(base.sim, **fields))
    sink = MemorySink()
    backend = SimBackend(params, n=n, start=Start(), seeds=[seed] * n)
    gains = np.tile(GAINS, len(candidates))
    run_loop(
        backend,
        ProportionalController(gains),
        lambda t: STEP,
        RunSpec(rate=1000.0, duration=DURATION),
        params.rig,
        sink,
    )
    out = []
    for i in range(len(candidates)):
        rows = [sink.signals(i * n_g + j) for j in range(n_g)]
        length = min(len(r["t"]) for r in rows)
        y = np.stack([r["x"][:length] for r in rows])
        m = step_metrics_batch(rows[0]["t"][:length], y, reference=STEP)
        out.append(summarise(m))
    return out


def summarise(m: dict[str, np.ndarray]) -> dict:
    """The observations the fit targets, from step metrics per gain of GAINS."""
    tr, os_, sse = m["rise_time"], m["overshoot"], m["steady_state_error"]
    sw = slice(2, None)
    meets_tr = SWEEP[np.nan_to_num(tr[sw], nan=9) <= 0.2]
    meets_os = SWEEP[np.nan_to_num(os_[sw], nan=99) <= 5.0]
    abs_sse = np.abs(sse[sw])
    slope = np.polyfit(SWEEP, abs_sse, 1)[0]
    half = len(SWEEP) // 2
    return {
        "tr16": tr[0],
        "os16": os_[0],
        "sse16": sse[0],
        "os29": os_[1],
        "k_tr": float(meets_tr.min()) if len(meets_tr) else None,
        "k_os": float(meets_os.max()) if len(meets_os) else None,
        "sse_slope": float(slope),
        "sse_low": float(abs_sse[:half].mean()),
        "sse_high": float(abs_sse[half:].mean()),
    }


def cost(s: dict) -> float:
    """Distance from the rig's own numbers (zero when every one is matched)."""
    if s["k_tr"] is None or s["k_os"] is None or not np.isfinite(s["tr16"]):
        return 1e9
    return float(
        ((s["tr16"] - 0.4028) / 0.02) ** 2
        + ((s["os16"] - 0.0) / 0.5) ** 2
        + ((s["sse16"] - 0.0079) / 0.002) ** 2
        + ((s["os29"] - 3.05) / 1.0) ** 2
        + ((s["k_tr"] - 54) / 6) ** 2
        + ((s["k_os"] - 34) / 3) ** 2
        + (0 if s["sse_slope"] < 0 and s["sse_high"] < s["sse_low"] else 10)
    )


def meets(s: dict) -> dict[str, bool]:
    """Each criterion of the issue, true or false."""
    return {
        "K=16.2 overshoot < 1 %": s["os16"] < 1.0,
        "K=16.2 sse in [0.004, 0.012] m": 0.004 <= s["sse16"] <= 0.012,
        "K=16.2 tr within 15 % of 0.40 s": abs(s["tr16"] - 0.40) <= 0.06,
        "K=29.3 overshoot in [1, 6] %": 1.0 <= s["os29"] <= 6.0,
        "smallest K with tr <= 0.2 s in [38, 65]": s["k_tr"] is not None and 38 <= s["k_tr"] <= 65,
        "largest K with Mp <= 5 % in [26, 40]": s["k_os"] is not None and 26 <= s["k_os"] <= 40,
        "sse falls as K grows (on average)": s["sse_slope"] < 0 and s["sse_high"] < s["sse_low"],
    }


def report(values: dict[str, float], s: dict) -> bool:
    print("realism values:")
    for key in FIT_KEYS:
        print(f"  {key:24s} {values[key]:.4g}")
    print(
        f"\n  K=16.2: tr {s['tr16']:.4f} s (rig 0.4028), overshoot {s['os16']:.3f} % (rig 0.024),"
        f" sse {s['sse16']:.4f} m (rig 0.0079)"
    )
    print(f"  K=29.3: overshoot {s['os29']:.2f} % (rig 3.05)")
    print(
        f"  sweep 20:70:2: smallest K with tr <= 0.2 s = {s['k_tr']} (rig 54), largest K with"
        f" Mp <= 5 % = {s['k_os']} (rig 34)"
    )
    print(
        f"  |sse| slope over K = {s['sse_slope']:.2e} m per V/m; mean |sse| for K 20-44 "
        f"{s['sse_low']:.4f} m, for K 46-70 {s['sse_high']:.4f} m\n"
    )
    ok = meets(s)
    for name, good in ok.items():
        print(f"  [{'x' if good else ' '}] {name}")
    return all(ok.values())


def fit(base) -> dict[str, float]:
    """Coarse grid, then a finer grid around the best candidate."""
    grid = {
        "actuator_gain": [1.0, 1.1, 1.2, 1.3],
        "amplifier_limit": [4.0, 5.0, 6.0, 24.0],
        "cart_viscous_damping": [0.0, 1.0, 2.0, 3.0],
        "cart_coulomb_friction": [0.2, 0.3, 0.4, 0.5],
        "cart_static_friction": [None],
    }
    best = None
    for stage in range(3):
        cands = [dict(zip(FIT_KEYS, v, strict=True)) for v in itertools.product(*grid.values())]
        for c in cands:  # breakaway is at least the kinetic friction
            static = c["cart_static_friction"]
            c["cart_static_friction"] = max(
                static or 0.0, c["cart_coulomb_friction"] * (1.2 if static is None else 1.0)
            )
        results = simulate(base, cands)
        scored = sorted(zip((cost(r) for r in results), range(len(cands)), strict=True))
        best = cands[scored[0][1]]
        print(
            f"stage {stage}: {len(cands)} candidates, best cost {scored[0][0]:.3g}: "
            + ", ".join(f"{k}={v:.4g}" for k, v in best.items()),
            file=sys.stderr,
        )
        step = {
            "actuator_gain": 0.05 / 2**stage,
            "amplifier_limit": 0.5 / 2**stage,
            "cart_viscous_damping": 0.5 / 2**stage,
            "cart_coulomb_friction": 0.05 / 2**stage,
            "cart_static_friction": 0.05 / 2**stage,
        }
        grid = {k: [max(0.0, best[k] + d * step[k]) for d in (-1, 0, 1)] for k in FIT_KEYS}
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="only the table for ip02.toml")
    args = parser.parse_args()
    base = load_params()
    if args.check:
        values = {k: float(getattr(base.sim, k)) for k in FIT_KEYS}
    else:
        values = fit(base)
    ok = report(values, simulate(base, [values])[0])
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
