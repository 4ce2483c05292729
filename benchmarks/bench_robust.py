"""The robust search (issue 39): every candidate on every drawn rig, in batches of the
simulator's kernel that keep only the metrics. Prints the seconds and the peak memory
of the two sizes the issue names, beside their targets:

- 201 proportional gains x 200 rigs of 3 s at 1 kHz (target: within 20 s on two cores);
- 200 PD candidates (two zeros x 100 Kd) x 200 rigs of 1.5 s (target: within 10 s);
- peak memory at most 500 MB (brute force kept every signal: 4.6 GB for 40,000 runs).

Each size is run twice: with the race (successive halving, the default) and as brute
force (every candidate on every rig, one round), and the two answers compared.

    .venv/bin/python benchmarks/bench_robust.py [--rigs 200]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

import labcli.robust as robust
from labcli.backends.base import BackendRequest
from labcli.controllers import LeadController, ProportionalController
from labcli.params import load_params
from labcli.robust import parse_scatter, robust_search


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _sizes(params, scatter, rigs):
    """(name, target [s], the search's arguments) of the two sizes."""
    request = BackendRequest(params=params)
    gains = np.round(np.linspace(1.0, 21.0, 201), 6)
    kd = np.tile(np.linspace(2.0, 8.0, 100), 2)
    zero = np.repeat([12.0, 25.0], 100)
    pd_grid = [{"Kd": float(k), "zero": float(z)} for k, z in zip(kd, zero, strict=True)]
    yield (
        f"step-p: 201 gains x {rigs} rigs of 3 s",
        20.0,
        (params, request, [{"K": float(k)} for k in gains],
         lambda d: ProportionalController(gains[d]), 0.15, 1000.0, 3.0, 0, scatter, rigs,
         0.5, 4.5),
    )  # fmt: skip
    yield (
        f"tune-pd: 200 candidates x {rigs} rigs of 1.5 s",
        10.0,
        (params, request, pd_grid, lambda d: LeadController(kd[d], zero[d], 200.0), 0.15,
         1000.0, 1.5, 0, scatter, rigs, 0.2, 5.0),
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigs", type=int, default=200)
    args = ap.parse_args()
    params = load_params()
    scatter = parse_scatter(
        [f"{k}=10%" for k in ("sim.actuator_gain", "plant.M", "sim.cart_coulomb_friction")],
        params,
    )
    first = robust.FIRST_ROUND
    for name, target, call in _sizes(params, scatter, args.rigs):
        timed = {}
        for how, first_round in (("race", first), ("brute force", args.rigs)):
            robust.FIRST_ROUND = first_round
            started = time.perf_counter()
            answer = robust_search(*call)
            timed[how] = (time.perf_counter() - started, answer)
        robust.FIRST_ROUND = first
        (race_s, race), (brute_s, brute) = timed["race"], timed["brute force"]
        same = race.best.settings == brute.best.settings
        print(
            f"{name}: race {race_s:.1f} s (target {target:g} s; {race_s / target:.2f} of it), "
            f"brute force {brute_s:.1f} s ({brute_s / race_s:.1f}x), rig runs "
            f"{race.to_dict()['rig_runs']} against {brute.to_dict()['rig_runs']}; best "
            f"{race.best.settings} P = {race.best.p_meet:.2f}, "
            f"{'the same answer' if same else 'brute force: ' + str(brute.best.settings)}"
        )
    print(f"peak memory: {_peak_mb():.0f} MB (target 500 MB)")


if __name__ == "__main__":
    main()
