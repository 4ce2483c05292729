"""--scope (labcli.cli.scope): refused without a display; the window process draws what
the run loop sends it, and the loop never waits on it."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from labcli.cli.scope import Scope


def test_scope_is_refused_with_one_line_where_there_is_no_display(cli, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    r = cli("lqr", "--scope", "--duration", "1s")
    assert r.code == 2 and r.err.count("\n") == 1
    assert r.err == (
        "labcli: error: --scope: no display to open a window on (DISPLAY is not set); "
        "after the run, --plot FILE draws its figure\n"
    )


def _image(path):
    import matplotlib.image

    return matplotlib.image.imread(path)[..., :3]


def test_the_window_draws_the_last_seconds_it_was_sent(tmp_path, monkeypatch):
    out = tmp_path / "scope.png"
    monkeypatch.setenv("LABCLI_SCOPE_SAVE", str(out))
    scope = Scope()
    scope.begin({"lab": "lqr", "label": "balance", "vmax": 6.0})
    t = np.arange(0, 8, 0.001)
    for k in range(0, len(t), 250):  # blocks of 0.25 s, as the run file gets them
        part = slice(k, k + 250)
        scope(
            {
                "run": 0,
                "recent": {
                    "t": t[part],
                    "x": 0.1 * np.sin(t[part]),
                    "theta": 0.01 * np.cos(t[part]),
                    "u": 2 * np.sin(3 * t[part]),
                },
            }
        )
    scope.end("complete", None)
    assert scope.proc.wait(timeout=60) == 0
    image = _image(out)
    blue = np.all(np.abs(image - np.array([31, 119, 180]) / 255) < 0.08, axis=-1).sum()
    assert blue > 800  # three traces
    red = np.all(np.abs(image - np.array([214, 39, 40]) / 255) < 0.08, axis=-1).sum()
    assert red > 100  # the ±6 V lines


def test_a_closed_window_does_not_stop_the_run(tmp_path):
    scope = Scope(command=[sys.executable, "-c", "import sys; sys.stdin.close()"])
    scope.begin({"lab": "lqr"})
    scope.proc.wait(timeout=60)
    for _ in range(100):  # the pipe is closed at the other end: nothing raises
        scope({"recent": {"t": np.zeros(250), "x": np.zeros(250)}})
    scope.end("complete", None)


def test_a_run_with_the_scope_feeds_the_window(tmp_path):
    out = tmp_path / "scope.png"
    env = {
        **os.environ,
        "DISPLAY": os.environ.get("DISPLAY", ":99"),
        "MPLBACKEND": "Agg",
        "LABCLI_SCOPE_SAVE": str(out),
    }
    args = ["lqr", "--scope", "--realtime", "--duration", "1s", "--no-save"]
    proc = subprocess.run(
        [sys.executable, "-m", "labcli", *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline:  # the window's sign it is done
        time.sleep(0.05)
    image = _image(out)
    blue = np.all(np.abs(image - np.array([31, 119, 180]) / 255) < 0.08, axis=-1).sum()
    assert blue > 500
