"""The hardware loop against the stand-in board, paced by its clock: 1 kHz for 60 s and
2 kHz for 30 s.

Runs observer-based LQR balancing (the heaviest linear controller of the labs) through
the Quanser backend and the shared runner, and prints per-tick times at p50, p99 and max:

- compute: from the sample to the end of the board's write call (the recorded
  ``compute_time``);
- tick: labcli's part of it, the same less the board's write call (on the stand-in a
  Python function with its checks; on a board a C call): the tick's arithmetic and the
  backend's conversions;

and the ticks whose write came after the next sample was due, and whether any sample was
lost (a buffer overrun or a sample older than --max-lag ends the run, so a complete run
lost none).

    python benchmarks/bench_hardware_loop.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
#: the tick's target at p99 [s]
TICK_P99 = 40e-6


def run(rate: float, seconds: float, max_lag: float) -> dict:
    """One observer-based LQR run on the stand-in at ``rate`` [Hz]; its figures."""
    sys.path.insert(0, str(HERE.parent / "tests" / "quanser_standin"))
    os.environ["QUANSER_STANDIN"] = json.dumps({"pose": "upright", "theta0": 0.02})
    from labcli.backends.quanser import QuanserBackend
    from labcli.experiment import RunOptions
    from labcli.labs.lqr import run_lqr
    from labcli.params import load_params

    writes: list[float] = []
    write = QuanserBackend.write_volts

    def timed(self, volts):
        start = time.perf_counter()
        write(self, volts)
        writes.append(time.perf_counter() - start)

    QuanserBackend.write_volts = timed
    try:
        opts = RunOptions(
            params=load_params(),
            backend="quanser",
            yes=True,
            no_save=True,
            duration=seconds,
            rate=rate,
            max_lag=max_lag,
        )
        result = run_lqr(opts, step=0.1)
    finally:
        QuanserBackend.write_volts = write
    compute = np.asarray(result.recording.signals["compute_time"], dtype=float)
    board = np.asarray(writes[: len(compute)])
    tick = compute[: len(board)] - board
    timing = result.extra["timing"]
    return {
        "rate": rate,
        "seconds": seconds,
        "status": result.status,
        "reason": result.reason,
        "compute": np.percentile(compute, [50, 99, 100]),
        "tick": np.percentile(tick, [50, 99, 100]),
        "late": timing.get("late_ticks"),
        "lag": timing.get("max_lag"),
        "lost": 0 if result.status == "complete" else None,
    }


def report(figures: dict, line) -> None:
    """Print one run's figures with ``line(name, value, target, ok)``."""
    f = figures
    print(
        f"hardware loop, stand-in board at {f['rate'] / 1000:g} kHz for {f['seconds']:g} s, "
        f"observer-based LQR: {f['status']}" + (f" ({f['reason']})" if f["reason"] else "")
    )
    c, t = f["compute"] * 1e6, f["tick"] * 1e6
    line("compute (sample to written) p50 / p99 / max", f"{c[0]:.0f}/{c[1]:.0f}/{c[2]:.0f} us", "-")
    line(
        "tick (less the board's write call) p50 / p99",
        f"{t[0]:.1f}/{t[1]:.1f} us",
        f"p99 <= {TICK_P99 * 1e6:.0f} us",
        t[1] <= TICK_P99 * 1e6,
    )
    line("writes after the next sample was due", f"{f['late']}", "-")
    line(
        "samples lost",
        "0" if f["lost"] == 0 else "run ended early",
        "0",
        f["lost"] == 0,
    )


def _line(name: str, value: str, target: str, ok: bool | None = None) -> None:
    mark = "" if ok is None else ("  met" if ok else "  NOT MET")
    print(f"  {name:58s} {value:>14s}   target {target}{mark}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the 1 kHz run")
    parser.add_argument(
        "--max-lag", type=float, default=0.1, help="stop when a sample is this old [s]"
    )
    args = parser.parse_args()
    report(run(1000.0, args.seconds, args.max_lag), _line)
    report(run(2000.0, args.seconds / 2, args.max_lag), _line)


if __name__ == "__main__":
    main()
