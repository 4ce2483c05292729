"""Runs every ``$ labcli ...`` command of the README as a user would: typed into a shell
(globs and all), from a temporary folder outside the checkout, one folder per console
block, in the README's order. Writes what each did to a JSON file.

It runs as a process of its own (``python readme_commands.py FOLDER RESULTS``), started
when the test session begins (``conftest.py``) so that the minute the README's commands
take uses the core the tests leave idle; ``tests/test_readme.py`` waits for it to end
and checks every command.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def console_blocks(text: str) -> list[list[str]]:
    """The ``$ labcli ...`` commands of each console block, without their comments."""
    blocks = []
    for body in re.findall(r"^```console\n(.*?)^```", text, flags=re.S | re.M):
        commands = [
            re.sub(r"\s+#.*$", "", line[2:]).strip()
            for line in body.splitlines()
            if line.startswith("$ labcli ")
        ]
        if commands:
            blocks.append(commands)
    return blocks


def inputs(folder: Path, labcli: str) -> None:
    """The files the README's saved-run commands name: two runs, old CSV recordings
    (bare numbers, and with a header) and a Simulink export."""
    import numpy as np
    import scipy.io

    for name, k in (("a", "16.2"), ("b", "25")):
        subprocess.run(
            [labcli, "step-p", "--k", k, "--duration", "3s", "--out", f"runs/{name}.h5"],
            cwd=folder,
            check=True,
            capture_output=True,
        )
    t = np.arange(0, 3, 0.002)
    x = 0.15 * (1 - np.exp(-4 * t) * (np.cos(4 * t) + np.sin(4 * t)))
    ref = np.full_like(t, 0.15)
    (folder / "old" / "2025").mkdir(parents=True)
    np.savetxt(folder / "old" / "k16.csv", np.column_stack([t, x, ref]), delimiter=",")
    for name in ("k8", "k30"):
        table = np.column_stack([t, x, ref])
        np.savetxt(
            folder / "old" / "2025" / f"{name}.csv",
            table,
            delimiter=",",
            header="t,x,ref",
            comments="",
        )
    scipy.io.savemat(folder / "simout.mat", {"t": t, "cart_pos": x, "setpoint": ref})


def main(root: Path, results: Path) -> None:
    labcli = str(Path(sys.executable).parent / "labcli")
    done = []
    for i, block in enumerate(console_blocks((REPO / "README.md").read_text())):
        folder = root / f"block-{i}"
        folder.mkdir(parents=True)
        if any(" runs/" in c or "old/" in c for c in block):
            inputs(folder, labcli)
        for command in block:
            if command.startswith("labcli analyze runs/"):
                # the README shows a file in runs/ that is not a run, named with its reason
                (folder / "runs" / "notes.h5").write_text("not a run\n")
            shell = f"{Path(labcli).parent}/{command}"  # the environment's labcli
            r = subprocess.run(["bash", "-c", shell], cwd=folder, capture_output=True, text=True)
            (folder / "runs" / "notes.h5").unlink(missing_ok=True)
            done.append(
                {
                    "command": command,
                    "folder": str(folder),
                    "code": r.returncode,
                    "out": r.stdout[-4000:],
                    "err": r.stderr[-4000:],
                }
            )
    results.write_text(json.dumps(done))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
