"""The 1 kHz hardware loop against the stand-in board, paced by its clock, for 60 s.

Runs observer-based LQR balancing (the heaviest controller of the balancing labs) through
the Quanser backend and the shared runner, and prints the per-tick compute time (sample
to write) at p50, p99 and max, the ticks whose write came after the next sample was due,
and whether any sample was lost (a buffer overrun ends the run, so a complete run lost
none).

    python benchmarks/bench_hardware_loop.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument(
        "--max-lag", type=float, default=0.1, help="stop when a sample is this old [s]"
    )
    args = parser.parse_args()
    sys.path.insert(0, str(HERE.parent / "tests" / "quanser_standin"))
    os.environ["QUANSER_STANDIN"] = json.dumps({"pose": "upright", "theta0": 0.02})
    from labcli.experiment import RunOptions
    from labcli.labs.lqr import run_lqr
    from labcli.params import load_params

    opts = RunOptions(
        params=load_params(),
        backend="quanser",
        yes=True,
        no_save=True,
        duration=args.seconds,
        max_lag=args.max_lag,
    )
    result = run_lqr(opts, step=0.1)
    t = result.extra["timing"]
    print(f"hardware loop, stand-in board at 1 kHz for {args.seconds:g} s, observer-based LQR:")
    print(f"  status              {result.status} ({result.reason or 'no stop'})")
    print(f"  compute p50         {t['compute_p50'] * 1e6:7.1f} us")
    print(
        f"  compute p99         {t['compute_p99'] * 1e6:7.1f} us   (target < 200 us: "
        f"{'met' if t['compute_p99'] < 200e-6 else 'NOT met'})"
    )
    print(f"  compute max         {t['compute_max'] * 1e6:7.1f} us")
    print(f"  ticks over 1 ms     {t['over_period']}")
    print(f"  late writes         {t['late_ticks']} (written after the next sample was due)")
    print(
        f"  largest sample lag  {t['max_lag'] * 1e3:7.2f} ms  "
        f"(runs stop at {args.max_lag * 1e3:g} ms)"
    )
    print(f"  samples lost        {0 if result.status == 'complete' else 'run ended early'}")


if __name__ == "__main__":
    main()
