"""The robust search (issue 39): every candidate on every drawn rig, in batches of the
simulator's kernel that keep only the metrics. Prints the seconds and the peak memory
of the two sizes the issue names, beside their targets:

- 201 proportional gains x 200 rigs of 3 s at 1 kHz (target: within 20 s on two cores);
- 200 PD candidates (two zeros x 100 Kd) x 200 rigs of 1.5 s (target: within 10 s);
- peak memory at most 500 MB (brute force kept every signal: 4.6 GB for 40,000 runs).

This is the brute force itself, chunked: racing (successive halving) is not built yet.

    .venv/bin/python benchmarks/bench_robust.py [--rigs 200]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

from labcli.backends.base import BackendRequest
from labcli.controllers import LeadController, ProportionalController
from labcli.params import load_params
from labcli.robust import parse_scatter, robust_search


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigs", type=int, default=200)
    args = ap.parse_args()
    params = load_params()
    scatter = parse_scatter(
        [f"{k}=10%" for k in ("sim.actuator_gain", "plant.M", "sim.cart_coulomb_friction")],
        params,
    )
    request = BackendRequest(params=params)
    gains = np.round(np.linspace(1.0, 21.0, 201), 6)
    started = time.perf_counter()
    answer = robust_search(
        params, request, [{"K": float(k)} for k in gains],
        lambda d: ProportionalController(gains[d]), 0.15, 1000.0, 3.0, 0, scatter, args.rigs,
        0.5, 4.5,
    )  # fmt: skip
    p_seconds = time.perf_counter() - started
    print(
        f"step-p: {len(gains)} gains x {args.rigs} rigs of 3 s: {p_seconds:.1f} s "
        f"(target 20 s; {p_seconds / 20:.2f} of it), best K = {answer.best.settings['K']:g} "
        f"P = {answer.best.p_meet:.2f}"
    )
    kd = np.tile(np.linspace(2.0, 8.0, 100), 2)
    zero = np.repeat([12.0, 25.0], 100)
    grid = [{"Kd": float(k), "zero": float(z)} for k, z in zip(kd, zero, strict=True)]
    started = time.perf_counter()
    answer = robust_search(
        params, request, grid,
        lambda d: LeadController(kd[d], zero[d], 200.0), 0.15, 1000.0, 1.5, 0, scatter,
        args.rigs, 0.2, 5.0,
    )  # fmt: skip
    pd_seconds = time.perf_counter() - started
    best = answer.best
    print(
        f"tune-pd: 200 candidates x {args.rigs} rigs of 1.5 s: {pd_seconds:.1f} s "
        f"(target 10 s; {pd_seconds / 10:.2f} of it), best Kd = {best.settings['Kd']:.3g} "
        f"zero {best.settings['zero']:g} P = {best.p_meet:.2f}"
    )
    print(f"peak memory: {_peak_mb():.0f} MB (target 500 MB)")


if __name__ == "__main__":
    main()
