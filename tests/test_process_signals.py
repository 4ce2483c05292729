"""Real signals to a real labcli process: Ctrl-C (SIGINT), SIGTERM and SIGKILL."""

import json
import os
import signal
import subprocess
import time

import pytest

from labcli.errors import RunFileError
from labcli.storage import read_run


def _start(labcli_exe, path, *extra):
    return subprocess.Popen(
        [
            labcli_exe,
            "step-p",
            "--realtime",
            "--duration",
            "30s",
            "--out",
            str(path),
            "--json",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_samples(path, seconds, proc, timeout=30.0):
    """Poll the live file until it holds ``seconds`` of run; return (wall time, t_last)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        try:
            t = read_run(path).signals.get("t")
        except (RunFileError, OSError, KeyError):
            t = None
        if t is not None and len(t) and t[-1] >= seconds:
            return time.monotonic(), float(t[-1])
        time.sleep(0.05)
    pytest.fail("the run never started writing")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sig", "code", "words"),
    [
        (signal.SIGINT, 130, "interrupted by the user (Ctrl-C)"),
        (signal.SIGTERM, 130, "terminated by signal SIGTERM"),
    ],
)
def test_interrupt_ends_the_run_as_interrupted_with_every_sample(
    labcli_exe, tmp_path, sig, code, words
):
    path = tmp_path / "run.h5"
    proc = _start(labcli_exe, path)
    wall0, t0 = _wait_for_samples(path, 1.0, proc)
    time.sleep(0.7)
    sent = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == code, err
    doc = json.loads(out)
    assert doc["status"] == "interrupted" and doc["reason"] == words
    run = read_run(path)
    assert run.status == "interrupted" and run.reason == words
    t = run.signals["t"]
    # every sample up to the interrupt: the run time reached covers the wall time elapsed
    assert t[-1] >= t0 + (sent - wall0) - 0.1
    assert abs(run.signals["u"][-1]) <= 6.0 and len(t) == len(run.signals["x"])


@pytest.mark.slow
def test_sigkill_leaves_a_readable_file_with_all_but_the_last_second(labcli_exe, tmp_path):
    path = tmp_path / "run.h5"
    proc = _start(labcli_exe, path)
    wall0, t0 = _wait_for_samples(path, 1.0, proc)
    time.sleep(1.5)
    killed = time.monotonic()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    run = read_run(path)
    assert run.status == "incomplete"
    assert "killed or crashed" in run.reason
    t = run.signals["t"]
    assert t[-1] >= t0 + (killed - wall0) - 1.0
    assert len(run.signals["x"]) == len(t) and run.attrs["lab"] == "step-p"


_SLOW_FIT = """
import sys, threading, time
from pathlib import Path
import labcli.identification.fit as fit

ready, real = Path(sys.argv[1]), fit.replay


def slow_replay(*args):
    # each replay takes a second, as a long run's does: a stop meets the threads busy
    ready.touch()
    time.sleep(1.0)
    return real(*args)


fit.replay = slow_replay
sys.argv = ["labcli", "identify", *sys.argv[2:]]
from labcli.cli.main import main

main()
"""


@pytest.mark.slow
def test_a_second_ctrl_c_during_a_fit_still_exits_130_in_one_line(cli, tmp_path):
    """Issue 37: the first Ctrl-C stops the fit; a second one, while the fit's threads
    finish the replays under way, is held: exit 130, one line, no traceback."""
    import sys

    for k in ("8", "16.2"):
        assert cli("step-p", "--k", k, "--duration", "1s", "--out", f"k{k}.h5").code == 0
    ready = tmp_path / "fitting"
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_FIT, str(ready), "k8.h5", "k16.2.h5"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while not ready.exists():  # the sign that the fit's threads are replaying
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the fit never started"
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    said = proc.stderr.readline()  # the first press acted on: labcli is ending
    proc.send_signal(signal.SIGINT)  # the second, while any replay thread is still busy
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, said + err
    assert said + err == "labcli: interrupted: interrupted by the user (Ctrl-C)\n"
