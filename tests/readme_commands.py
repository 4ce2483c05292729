"""Runs every ``$ labcli ...`` command of the README as a user would: typed into a shell
(globs and all), from a temporary folder outside the checkout, one folder per console
block, each block's commands in the README's order (two blocks at a time: they share no
file). Writes what each did to a JSON file.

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
import time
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


def run_block(folder: Path, block: list[str], labcli: str) -> list[dict]:
    """The commands of one console block, in order, in ``folder``; what each did."""
    folder.mkdir(parents=True)
    if any(" runs/" in c or "old/" in c for c in block):
        inputs(folder, labcli)
    done = []
    for command in block:
        if command.startswith("labcli analyze runs/"):
            # the README shows a file in runs/ that is not a run, named with its reason
            (folder / "runs" / "notes.h5").write_text("not a run\n")
        shell = f"{Path(labcli).parent}/{command}"  # the environment's labcli
        started = time.perf_counter()
        r = subprocess.run(["bash", "-c", shell], cwd=folder, capture_output=True, text=True)
        seconds = time.perf_counter() - started
        (folder / "runs" / "notes.h5").unlink(missing_ok=True)
        done.append(
            {
                "command": command,
                "folder": str(folder),
                "code": r.returncode,
                "out": r.stdout[-4000:],
                "err": r.stderr[-4000:],
                "seconds": seconds,  # for a person finding the slow ones, not a test
            }
        )
    return done


def main(root: Path, results: Path) -> None:
    """Every block in a folder of its own; the blocks (independent of each other) two at
    a time, the longest first, so that the identify fit's block is not the last to start."""
    from concurrent.futures import ThreadPoolExecutor

    labcli = str(Path(sys.executable).parent / "labcli")
    blocks = console_blocks((REPO / "README.md").read_text())
    order = sorted(range(len(blocks)), key=lambda i: "labcli identify" not in " ".join(blocks[i]))
    with ThreadPoolExecutor(2) as pool:
        futures = {i: pool.submit(run_block, root / f"block-{i}", blocks[i], labcli) for i in order}
        done = [r for i in range(len(blocks)) for r in futures[i].result()]
    partial = results.with_suffix(".partial")
    partial.write_text(json.dumps(done))
    partial.replace(results)  # whole, or not there: a test process waits for it


if __name__ == "__main__":
    try:
        main(Path(sys.argv[1]), Path(sys.argv[2]))
    except BaseException:
        import traceback

        # the test processes wait for the results or this file, whichever comes
        Path(sys.argv[2]).with_suffix(".failed").write_text(traceback.format_exc())
        raise
