"""The README's commands and the docs' examples, run as a user would: from a folder
outside the checkout (a temporary one), exactly as written."""

from __future__ import annotations

import glob
import re
import shlex
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

README = (REPO / "README.md").read_text()


def _console_blocks(text: str) -> list[list[str]]:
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


BLOCKS = _console_blocks(README)

#: what a command on the real rig says on a machine without Quanser's SDK (exit 1)
NO_SDK = "--backend quanser needs Quanser's HIL SDK for Python"


def _inputs(folder) -> None:
    """The files the README's saved-run commands name: two runs, old CSV recordings and a
    Simulink export."""
    import scipy.io

    from labcli.experiment import RunOptions
    from labcli.labs.step_p import run_step_p
    from labcli.params import load_params

    runs = folder / "runs"
    runs.mkdir()
    for name, k in (("a", 16.2), ("b", 25.0)):
        run_step_p(RunOptions(params=load_params(), out=runs / f"{name}.h5", duration=3.0), K=k)
    t = np.arange(0, 3, 0.002)
    x = 0.15 * (1 - np.exp(-4 * t) * (np.cos(4 * t) + np.sin(4 * t)))
    ref = np.full_like(t, 0.15)
    (folder / "old").mkdir()
    np.savetxt(folder / "old" / "k16.csv", np.column_stack([t, x, ref]), delimiter=",")
    (folder / "old" / "2025").mkdir()
    for name in ("k8", "k30"):
        np.savetxt(
            folder / "old" / "2025" / f"{name}.csv",
            np.column_stack([t, x, ref]),
            delimiter=",",
            header="t,x,ref",
            comments="",
        )
    scipy.io.savemat(folder / "simout.mat", {"t": t, "cart_pos": x, "setpoint": ref})


def _args(command: str, folder) -> list[str]:
    """The command's arguments as a shell gives them (globs expanded in ``folder``)."""
    out = []
    for word in shlex.split(command)[1:]:
        if any(c in word for c in "*?["):
            hits = sorted(glob.glob(word, root_dir=folder))
            out.extend(hits or [word])
        else:
            out.append(word)
    return out


@pytest.mark.parametrize("block", BLOCKS, ids=[b[0][7:40] for b in BLOCKS])
def test_every_readme_command_runs_as_written_from_a_temporary_folder(cli, tmp_path, block):
    if any(" runs/" in c or "old/" in c for c in block):
        _inputs(tmp_path)
    for command in block:
        if command.startswith("labcli analyze runs/"):
            (tmp_path / "runs" / "notes.h5").write_text("not a run\n")
        r = cli(*_args(command, tmp_path))
        if "--backend quanser" in command or command.startswith("labcli hardware"):
            assert r.code == 1 and NO_SDK in r.err, (command, r.err)
        elif command.startswith("labcli analyze runs/"):
            # the README shows the file that is not a run named with its reason: exit 1
            assert r.code == 1, (command, r.err)
            assert "runs/notes.h5: not an HDF5 file, so not a labcli run" in r.err
            assert (tmp_path / "lab4.csv").exists()
            (tmp_path / "runs" / "notes.h5").unlink()
        else:
            assert r.code == 0, (command, r.err)


def test_the_readme_python_example_runs_from_a_temporary_folder(tmp_path, monkeypatch):
    code = re.search(r"^```python\n(.*?)^```", README, flags=re.S | re.M).group(1)
    monkeypatch.chdir(tmp_path)
    _inputs(tmp_path)
    space: dict = {}
    exec(compile(code, "README.md", "exec"), space)
    assert space["doc"]["status"] == "complete"
    assert space["run"].attrs["lab"] == "step-p"
    assert len(space["df"]) == len(space["run"].signals["t"])


def test_the_docs_examples_pass_from_a_folder_outside_the_checkout(tmp_path):
    # the command docs/api.md gives, run from elsewhere: no path in an example may lean
    # on the checkout being the working folder
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "--doctest-glob=*.md",
            str(REPO / "docs"),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stdout[-2000:]
    assert re.search(r"\b\d+ passed", done.stdout)
