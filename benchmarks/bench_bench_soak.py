"""Every lab on the board stand-in at the defaults, many times, with the PC kept busy: how
often a run finishes, and how old a sample the motor was ever driven on.

Starts ``--busy`` CPU-bound processes (default 2, on this two-core machine: a lab PC with
a virus scan and a browser), then runs each lab's short run (its sheet's ``quick``
options) ``--runs`` times (default 10) through ``labcli <lab> --backend quanser --yes``
at the default ``--max-lag`` of 5 ms, and prints per lab the runs complete, the late and
not-acted-on ticks, the worst sample age, and the oldest sample a voltage was written on
(by the stand-in's own clock: it must stay within 5 ms).

    python benchmarks/bench_bench_soak.py [--runs 10] [--busy 2] [--labs swingup,lqr]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
STANDIN = HERE.parent / "tests" / "quanser_standin"


def one_run(lab: object, folder: Path, i: int) -> dict:
    """One run of ``lab`` on the stand-in; its JSON document and the stand-in's log."""
    log = folder / f"{lab.name}-{i}.json"
    cfg = {"log": str(log), "pose": lab.pose}
    if lab.name == "calibrate-encoder":
        cfg["hand"] = {"cart": 0.2794}
    env = {**os.environ, "PYTHONPATH": str(STANDIN), "QUANSER_STANDIN": json.dumps(cfg)}
    exe = Path(sys.executable).parent / "labcli"
    proc = subprocess.run(
        [str(exe), lab.name, *lab.quick, "--backend", "quanser", "--yes", "--json", "--no-save"],
        capture_output=True,
        text=True,
        env=env,
        cwd=folder,
        timeout=300,
    )
    doc = json.loads(proc.stdout) if proc.stdout.strip() else {"status": "failed"}
    report = json.loads(log.read_text()) if log.exists() else {}
    return {"code": proc.returncode, "doc": doc, "report": report, "err": proc.stderr}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--busy", type=int, default=2)
    parser.add_argument("--labs", default="", help="comma-separated labs (default: every lab)")
    args = parser.parse_args()
    from labcli.labs.registry import all_labs

    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            wanted = [name for name in args.labs.split(",") if name]
            for lab in [lab for lab in all_labs() if not wanted or lab.name in wanted]:
                results = [one_run(lab, folder, i) for i in range(args.runs)]
                timing = [r["doc"].get("timing") or {} for r in results]
                rows.append(
                    {
                        "lab": lab.name,
                        "complete": sum(r["doc"].get("status") == "complete" for r in results),
                        "late": max((t.get("late_ticks") or 0) for t in timing),
                        "stale": max((t.get("stale_ticks") or 0) for t in timing),
                        "worst": max((t.get("max_lag") or 0.0) for t in timing),
                        "acted": max(r["report"].get("max_acted_age", 0.0) for r in results),
                        "reasons": sorted(
                            {
                                str(r["doc"].get("reason"))
                                for r in results
                                if r["doc"].get("status") != "complete"
                            }
                        ),
                    }
                )
                print_row(rows[-1], args.runs)
    finally:
        for p in busy:
            p.kill()
    total = sum(r["complete"] for r in rows)
    worst_acted = max(r["acted"] for r in rows)
    print(
        f"\n{total} of {len(rows) * args.runs} runs complete with {args.busy} busy processes; "
        f"the oldest sample acted on: {worst_acted * 1000:.2f} ms (limit 5 ms)"
    )


def print_row(row: dict, runs: int) -> None:
    print(
        f"{row['lab']:<18} {row['complete']:>2}/{runs} complete   late ticks <= {row['late']:>4}"
        f"   not acted on <= {row['stale']:>4}   worst age {row['worst'] * 1000:6.2f} ms"
        f"   oldest acted on {row['acted'] * 1000:5.2f} ms"
        + (f"   ({'; '.join(row['reasons'])})" if row["reasons"] else ""),
        flush=True,
    )


if __name__ == "__main__":
    main()
