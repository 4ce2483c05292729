"""The wheel carries the lab sheets and parameter files: build it, install it in a fresh
virtual environment, and run a lab from outside the source tree."""

import json
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_wheel_installs_and_runs_a_lab(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(dist),
            str(REPO),
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = dist.glob("labcli-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "labcli/_data/labs/step-p.toml" in names
    assert "labcli/_data/params/ip02.toml" in names
    assert "labcli/_data/params/ip02-ideal.toml" in names

    env = tmp_path / "venv"
    venv.create(env, with_pip=True)
    py = env / "bin" / "python"
    subprocess.run(
        [str(py), "-m", "pip", "install", "--no-deps", "-q", str(wheel)],
        check=True,
        capture_output=True,
    )
    # The dependencies come from this environment (no network needed); labcli itself is
    # only the wheel's copy, since a .pth path is added after the venv's own site-packages.
    site = subprocess.run(
        [str(py), "-c", "import sysconfig;print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    )
    Path(site.stdout.strip(), "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run(
        [str(py), "-c", "import labcli;print(labcli.__file__)"],
        cwd=work,
        capture_output=True,
        text=True,
        check=True,
    )
    assert str(env) in where.stdout
    out = subprocess.run(
        [str(env / "bin" / "labcli"), "step-p", "--duration", "1s", "--json"],
        cwd=work,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["status"] == "complete" and (work / doc["run"]).exists()
    out = subprocess.run(
        [
            str(env / "bin" / "labcli"),
            "step-p",
            "--no-run",
            "--json",
            "--params",
            str(REPO / "data/params/ip02-ideal.toml"),
        ],
        cwd=work,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0 and json.loads(out.stdout)["predicted"]["rise_time"] > 0.4
