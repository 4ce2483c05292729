"""Regenerate the README's figures (docs/figures/*.png) from real runs on the simulator.

    .venv/bin/python docs/make_figures.py

Each figure is what ``--plot`` (or ``--bode``, ``--rlocus``) writes for the command shown
beside it in the README.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent / "figures"
RUNS = [
    ("calibrate-encoder", ["calibrate-encoder", "--yes"]),
    ("step-p", ["step-p", "--k", "16.2"]),
    ("step-p-locus", ["step-p", "--search", "--k-range", "1:40:0.5", "--no-run"]),
    ("tune-pd", ["tune-pd"]),
    ("freq-resp", ["freq-resp", "--kd", "5.62", "--zero", "12", "--chirp", "0.5:20rad/s"]),
    ("place-poles", ["place-poles", "--push", "3s,6s"]),
    ("place-poles-bode", ["place-poles", "--ref", "sine", "--omega", "1,2,5,8"]),
    ("observer", ["observer"]),
    ("lqr", ["lqr", "--q1", "10"]),
    ("swingup", ["swingup"]),
]


def main() -> None:
    HERE.mkdir(exist_ok=True)
    work = Path(tempfile.mkdtemp())
    for name, args in RUNS:
        out = HERE / f"{name}.png"
        if name.endswith("-locus"):
            extra = ["--rlocus", str(out)]
        elif name.endswith("-bode"):
            extra = ["--bode", str(out), "--no-save"]
        else:
            extra = ["--plot", str(out), "--no-save"]
        subprocess.run(
            [sys.executable, "-m", "labcli", *args, *extra],
            cwd=work,
            check=True,
            capture_output=True,
        )
        print(f"{out.relative_to(HERE.parent.parent)}: labcli {' '.join(args)}")


if __name__ == "__main__":
    main()
