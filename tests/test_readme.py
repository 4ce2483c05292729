"""The README's commands and the docs' examples, run as a user would: from a folder
outside the checkout (a temporary one), exactly as written. The commands run in a
process of their own, started as the session begins (``readme_commands.py``)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO
from readme_commands import console_blocks

README = (REPO / "README.md").read_text()
COMMANDS = [c for block in console_blocks(README) for c in block]

#: what a command on the real rig says on a machine without Quanser's SDK (exit 1)
NO_SDK = "--backend quanser needs Quanser's HIL SDK for Python"


@pytest.mark.parametrize("i", range(len(COMMANDS)), ids=[c[7:45] for c in COMMANDS])
def test_every_readme_command_runs_as_written_from_a_temporary_folder(readme_results, i):
    r = readme_results[i]
    command, err = r["command"], r["err"]
    assert command == COMMANDS[i]
    assert "Traceback" not in err, err
    if "--backend quanser" in command or command.startswith("labcli hardware"):
        assert r["code"] == 1 and NO_SDK in err, (command, err)  # one line, before a prompt
        assert len(err.strip().splitlines()) == 1
    elif command.startswith("labcli analyze runs/"):
        # the README shows the file in runs/ that is not a run, named with its reason
        # (exit 1), beside the table of the others
        assert r["code"] == 1, (command, err)
        assert "runs/notes.h5: not an HDF5 file, so not a labcli run" in err
        assert (Path(r["folder"]) / "lab4.csv").exists()
    else:
        assert r["code"] == 0, (command, err)


def _monte_carlo(readme_results, spread):
    """The run file the README's Monte Carlo of ``spread`` wrote."""
    from labcli.storage import read_run

    command = f"labcli swingup --monte-carlo 50 --perturb {spread:g}%"
    r = next(r for r in readme_results if r["command"] == command)
    for path in sorted(Path(r["folder"], "runs").glob("*swingup*.h5")):
        run = read_run(path, load_signals=())
        if run.attrs["design"].get("monte_carlo", {}).get("perturb") == spread / 100:
            return run
    raise AssertionError(f"no run file of {command}")


def test_the_readme_monte_carlo_figures_hold(readme_results, params):
    # the README says 50 of 50 within 10 % and 20 %, and 48 to 50 within 30 % (seed 0:
    # 49): its own commands' files say so, within the track, with no signals stored
    for spread, at_least in ((10, 50), (20, 50), (30, 48)):
        run = _monte_carlo(readme_results, spread)
        m = run.metrics
        assert m["runs"] == 50 and m["successes"] >= at_least, m
        assert m["x_extreme"] < params.rig.track_limit
        assert m["success_rate"] == pytest.approx(m["successes"] / 50)
        # the catch rate's exact 95 % interval (issue 39: the same interval as P's)
        assert m["success_rate_low"] <= m["success_rate"] <= m["success_rate_high"]
        if m["successes"] == 50:
            assert m["success_rate_high"] == 1.0 and m["success_rate_low"] == pytest.approx(
                0.9289, abs=1e-4
            )
        assert m["catch_time_min"] <= m["catch_time_median"] <= m["catch_time_max"]
        assert len(run.runs) == 50 and run.attrs["signals_stored"] is False
        assert sum(bool(s.metrics["balanced"]) for s in run.runs) == m["successes"]


def test_the_readme_python_example_runs_from_a_temporary_folder(readme_results, monkeypatch):
    code = re.search(r"^```python\n(.*?)^```", README, flags=re.S | re.M).group(1)
    saved = next(r for r in readme_results if r["command"].startswith("labcli runs runs/"))
    monkeypatch.chdir(saved["folder"])  # its runs/a.h5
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
