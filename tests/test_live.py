"""The bench view (labcli.cli.live): the live panel in a real terminal (a pty), quiet
with --json and off a terminal; the panel's content; progress bars."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_in_pty

from labcli.cli.live import LivePanel, progress

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
LABCLI = [sys.executable, "-m", "labcli"]


def run_in_terminal(args: list[str], cwd: Path, stdout_pipe: bool = False) -> tuple[str, str, int]:
    """Run labcli with stderr (and stdout unless ``stdout_pipe``) on a pseudo-terminal;
    returns the terminal's text (escape sequences removed), stdout if piped, and the
    exit status. Reads until the process ends (a sign, not a fixed wait)."""
    env = {**os.environ, "COLUMNS": "100", "LINES": "40", "TERM": "xterm"}
    seen, piped, code = run_in_pty([*LABCLI, *args], cwd, env, stdout_pipe)
    return ANSI.sub("", seen.decode(errors="replace")), piped, code


def test_a_realtime_run_shows_the_design_then_the_live_panel_from_its_first_second(tmp_path):
    text, _, code = run_in_terminal(
        ["lqr", "--realtime", "--duration", "2s", "--no-save"], tmp_path
    )
    assert code == 0, text
    design = text.index("closed-loop poles")  # the design block
    panel = text.index("labcli lqr on sim (real time)")
    table = text.index("largest |theta|")  # the result table, after the run
    assert design < panel < table
    frames = [float(t) for t in re.findall(r"(\d+\.\d\d) / 2\.00 s", text[panel:table])]
    # the panel is there from the run's first second, and follows the run
    assert frames[0] <= 1.0
    assert min(f for f in frames if f > 0) <= 0.5
    assert frames[-1] == pytest.approx(2.0)
    assert sorted(frames) == frames
    assert "Ctrl-C stops the run: 0 V to the motor" in text[panel:table]
    assert "x = " in text[panel:table] and "θ = " in text[panel:table]
    assert "voltage limit ±6 V" in text[panel:table]
    assert "run complete" in text[panel:table]
    # said at once, before the design: what is being prepared
    lines = [line for line in text.splitlines() if line.strip()]
    assert lines[0] == "lqr: preparing the design and its predictions..."
    # a --no-save run keeps no file, and its panel says so
    assert "nothing is stored (--no-save)" in text and "the run file is kept" not in text


def test_the_first_line_is_said_before_the_options_are_read_and_wiped_if_they_are_refused(
    tmp_path,
):
    # the first line comes before Typer reads the options (a tenth of a second sooner:
    # benchmarks/run_all.py --only commands); a refused option takes its place, so a
    # person at the terminal sees one line, and a design that refuses a value says so
    # after it
    env = {**os.environ, "COLUMNS": "100", "TERM": "xterm"}
    seen, _, code = run_in_pty([*LABCLI, "lqr", "--bogus"], tmp_path, env)
    assert code == 2
    assert seen.startswith(b"lqr: preparing the design and its predictions...\r\x1b[2K")
    assert seen.endswith(
        b"labcli: error: No such option: --bogus (Possible options: --out, --us)\r\n"
    )
    assert seen.count(b"\n") == 1
    seen, _, code = run_in_pty([*LABCLI, "lqr", "--q1", "-3", "--no-run"], tmp_path, env)
    assert code == 2 and seen.splitlines()[0] == b"lqr: preparing the design..."
    assert b"labcli: error: --q1: a state weight must be zero or positive, got -3" in seen
    seen, _, code = run_in_pty([*LABCLI, "lqr", "--help"], tmp_path, env)
    assert code == 0 and b"preparing" not in seen


def test_with_json_only_the_json_reaches_stdout_and_no_panel_is_drawn(tmp_path):
    args = ["lqr", "--realtime", "--duration", "1s", "--no-save", "--json"]
    text, stdout, code = run_in_terminal(args, tmp_path, stdout_pipe=True)
    assert code == 0, text
    doc = json.loads(stdout)
    assert doc["lab"] == "lqr" and doc["status"] == "complete"
    assert "Ctrl-C stops" not in text and "/ 1.00 s" not in text
    # both streams on the terminal: still nothing but the JSON
    text, _, code = run_in_terminal(args, tmp_path)
    assert code == 0
    assert json.loads(text)["lab"] == "lqr"


def test_no_panel_when_stderr_is_not_a_terminal(tmp_path):
    proc = subprocess.run(
        [*LABCLI, "step-p", "--realtime", "--duration", "1s", "--no-save"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    # the design block comes before the result table
    assert proc.stdout.index("loop") < proc.stdout.index("rise time")


def test_the_calibration_panel_counts_live(tmp_path):
    text, _, code = run_in_terminal(
        ["calibrate-encoder", "--realtime", "--duration", "4s", "--trials", "1", "--no-save"],
        tmp_path,
    )
    assert code == 0, text
    counts = [int(c) for c in re.findall(r"counts: cart ([+-]\d+), pendulum", text)]
    # the count grows while the simulated hand moves the cart 11 in (12290 counts)
    assert counts[0] < 1000 and counts[-1] > 12000
    assert len(set(counts)) > 3


def _panel(info: dict) -> tuple[LivePanel, io.StringIO]:
    from rich.console import Console

    buffer = io.StringIO()
    console = Console(file=buffer, force_terminal=True, width=100)
    panel = LivePanel(console)
    panel.begin(info)
    return panel, buffer


def _text(panel: LivePanel) -> str:
    from rich.console import Console

    console = Console(file=io.StringIO(), width=100, color_system=None)
    with console.capture() as cap:
        console.print(panel.render())
    return cap.get()


INFO = {
    "lab": "swingup",
    "duration": 10.0,
    "runs": 1,
    "rigs": 1,
    "label": "swing-up",
    "modes": {"0": "pump", "1": "balance (LQR on the observer)"},
    "vmax": 6.0,
    "paced": True,
    "backend": "quanser",
}


def test_the_panel_shows_the_state_the_mode_and_the_voltage_limit():
    panel, _ = _panel(INFO)
    panel({"elapsed": 2.5, "t": 2.5, "x": 0.1234, "theta": -3.0, "u": 6.0, "mode": 0.0})
    text = _text(panel)
    assert "2.50 / 10.00 s" in text
    assert "x = +0.1234 m" in text and "θ = -3.0000 rad" in text and "u = +6.00 V" in text
    assert "mode: pump" in text
    assert "voltage limit ±6 V: AT THE LIMIT" in text
    panel({"elapsed": 3.0, "t": 3.0, "x": 0.0, "theta": 0.01, "u": 1.0, "mode": 1.0})
    text = _text(panel)
    assert "reached, for 1 sample(s) so far" in text
    # the samples since the last update count, not only the newest
    import numpy as np

    panel.info["rate"] = 1000.0
    recent = {"u": np.array([6.0] * 20 + [1.0] * 230)}
    panel({"elapsed": 3.25, "t": 3.25, "u": 1.0, "mode": 1.0, "recent": recent})
    text = _text(panel)
    assert "reached, for 0.021 s so far" in text
    assert "mode: balance (LQR on the observer)" in text
    assert "counts" not in text  # only a calibration shows them
    panel.end("aborted", "cart past the track limit")
    assert "run aborted: cart past the track limit" in _text(panel)


def test_an_unpaced_run_shows_its_panel_only_once_it_has_taken_a_while():
    panel, buffer = _panel({**INFO, "paced": False, "runs": 3, "duration": 2.0})
    panel({"elapsed": 0.5, "run": 0, "t": 0.5})
    assert buffer.getvalue() == ""  # quick work needs no panel
    panel.started -= 1.0  # as if the run had gone on for a second
    panel({"elapsed": 2.5, "run": 1, "t": 0.5})
    assert "2.50 / 6.00 s" in _text(panel)
    assert "run 2 of 3" in _text(panel)
    assert buffer.getvalue() != ""
    panel.end("complete", None)
    assert panel.live is None


def test_progress_yields_every_item_off_a_terminal():
    assert list(progress(range(5), 5, "counting")) == [0, 1, 2, 3, 4]


def test_a_monte_carlo_shows_its_progress(tmp_path):
    args = ["swingup", "--monte-carlo", "40", "--duration", "10s", "--no-save"]
    text, _, code = run_in_terminal(args, tmp_path)
    assert code == 0, text
    assert "labcli swingup on sim (full speed): 40 runs" in text
    frames = [float(t) for t in re.findall(r"(\d+\.\d\d) / 10\.00 s", text)]
    assert frames and frames == sorted(frames)


def test_a_robust_search_shows_its_progress_in_a_terminal(tmp_path):
    """The robust search's rig runs, a bar on stderr while they go (gone at the end)."""
    args = ["step-p", "--search", "--design-model", "robust", "--scatter"]
    args += ["sim.actuator_gain=10%", "--robust", "120", "--k-range", "10:20:1", "--no-run"]
    text, _, code = run_in_terminal(args, tmp_path)
    assert code == 0, text
    shares = [int(p) for p in re.findall(r"robust search\s.*?(\d+)%", text)]
    assert shares and shares == sorted(shares) and shares[0] < 100, text[-2000:]
