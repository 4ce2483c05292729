"""Every lab on the strict board stand-in, on a busy PC: completed runs and ticks acted on.

Runs each lab (and the multi-run forms) on ``--backend quanser`` against the stand-in in
``tests/quanser_standin`` at the default ``--max-lag`` (5 ms), three times each, with
``--hogs`` CPU-bound processes beside it (default 2), then ``--centre`` five times, and
prints for each: how many completed, the least share of ticks acted on, the worst lag.
The runs are the labs' short forms (their sheets' ``quick`` options) so that the whole
takes a few minutes. Issue 40's "Done when": every one 3 of 3, acting on >= 95 %.

    python benchmarks/bench_board_load.py            # two busy processes beside it
    python benchmarks/bench_board_load.py --hogs 0   # a quiet machine
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STANDIN = ROOT / "tests" / "quanser_standin"
BOARD = ("--backend", "quanser", "--yes", "--no-centre")

#: (name, pose, arguments): the labs of issue 40's list
CASES = [
    ("calibrate-encoder", "absent", ["calibrate-encoder", "--trials", "1", "--duration", "4s"]),
    ("step-p", "absent", ["step-p", "--duration", "2s"]),
    (
        "step-p --run-sweep",
        "absent",
        ["step-p", "--sweep", "10,16.2", "--run-sweep", "--duration", "1s"],
    ),
    ("tune-pd", "absent", ["tune-pd", "--duration", "2s"]),
    ("freq-resp sine", "absent", ["freq-resp", "--omega", "10,20", "--duration", "3s"]),
    ("freq-resp chirp", "absent", ["freq-resp", "--chirp", "2:20rad/s", "--duration", "6s"]),
    ("place-poles", "upright", ["place-poles", "--duration", "3s"]),
    (
        "place-poles --ref sine",
        "upright",
        ["place-poles", "--ref", "sine", "--omega", "1,2", "--duration", "3s"],
    ),
    ("observer", "upright", ["observer", "--duration", "3s"]),
    ("lqr", "upright", ["lqr", "--duration", "3s"]),
    ("swingup", "hanging", ["swingup", "--duration", "5s"]),
    ("identify --run", "absent", ["identify", "--run", "--stages", "ramp", "--duration", "1s"]),
]

#: the same labs at their sheets' defaults (``--defaults``: about 25 minutes with three
#: of each); only what a form needs is given
DEFAULTS = [
    ("calibrate-encoder", "absent", ["calibrate-encoder"]),
    ("step-p", "absent", ["step-p"]),
    ("step-p --run-sweep", "absent", ["step-p", "--sweep", "10,16.2", "--run-sweep"]),
    ("tune-pd", "absent", ["tune-pd"]),
    ("freq-resp sine", "absent", ["freq-resp"]),
    ("freq-resp chirp", "absent", ["freq-resp", "--chirp", "0.5:20rad/s", "--duration", "15s"]),
    ("place-poles", "upright", ["place-poles"]),
    ("place-poles --ref sine", "upright", ["place-poles", "--ref", "sine", "--omega", "1,2"]),
    ("observer", "upright", ["observer"]),
    ("lqr", "upright", ["lqr"]),
    ("swingup", "hanging", ["swingup"]),
    ("identify --run", "absent", ["identify", "--run"]),
]


def run(args: list[str], cfg: dict, folder: Path, tag: str) -> dict:
    """One lab on the stand-in; its exit, status, acted share and worst lag."""
    env = {**os.environ, "PYTHONPATH": str(STANDIN), "QUANSER_STANDIN": json.dumps(cfg)}
    exe = Path(sys.executable).parent / "labcli"
    out = folder / f"{tag}.h5"
    p = subprocess.run(
        [str(exe), *args, *BOARD[: 3 if "--centre" in args else 4], "--json", "--out", str(out)],
        capture_output=True, text=True, env=env, cwd=folder,
    )  # fmt: skip
    try:
        doc = json.loads(p.stdout)
    except json.JSONDecodeError:
        return {"code": p.returncode, "status": "no output", "why": p.stderr.strip()[-200:]}
    timing = doc.get("timing") or {}
    return {
        "code": p.returncode,
        "status": doc.get("status"),
        "why": doc.get("reason"),
        "acted": timing.get("acted_share"),
        "lag": timing.get("max_lag"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hogs", type=int, default=2, help="CPU-bound processes beside it")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--centre", type=int, default=5, help="--centre runs")
    parser.add_argument("--only", help="run only the lab of this name (e.g. 'lqr')")
    parser.add_argument(
        "--defaults", action="store_true", help="each lab at its sheet's defaults (long)"
    )
    opts = parser.parse_args()
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(opts.hogs)]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            print(f"{opts.hogs} CPU-bound process(es) beside; os.getloadavg {os.getloadavg()}")
            print(f"{'lab':26} {'complete':>9} {'least acted':>12} {'worst lag':>10}")
            for name, pose, args in DEFAULTS if opts.defaults else CASES:
                if opts.only and name != opts.only:
                    continue
                cfg: dict = {"pose": pose}
                if name == "calibrate-encoder":
                    cfg["hand"] = {"channel": "cart", "distance": 0.2794}
                tag = name.replace(" ", "").replace("-", "")
                rows = [run(args, cfg, folder, f"{tag}{i}") for i in range(opts.repeat)]
                _line(name, rows, opts.repeat)
            rows = []
            for i in range(0 if opts.only else opts.centre):
                cfg = {"start_x": 0.1 * (-1) ** i}
                rows.append(run(["step-p", "--duration", "1s", "--centre"], cfg, folder, f"c{i}"))
            if rows:
                _line("step-p --centre", rows, opts.centre)
    finally:
        for h in hogs:
            h.kill()


def _line(name: str, rows: list[dict], total: int) -> None:
    done = sum(r["status"] == "complete" for r in rows)
    acted = [r["acted"] for r in rows if r.get("acted") is not None]
    lags = [r["lag"] for r in rows if r.get("lag") is not None]
    least = f"{min(acted):.1%}" if acted else "-"
    worst = f"{max(lags) * 1000:.1f} ms" if lags else "-"
    print(f"{name:26} {done:>5} of {total} {least:>12} {worst:>10}", flush=True)
    for r in rows:
        if r["status"] != "complete":
            print(f"    {r['status']}: {r['why']}", flush=True)


if __name__ == "__main__":
    main()
