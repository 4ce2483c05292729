"""Nothing lost, with real processes: run files that cannot be clobbered, a full disk, a
killed writer, and a stop signal at every phase of a run on the (stand-in) board.

Every wait here is for a sign (a file the stand-in leaves as it reaches a phase, a
flushed sample, a prompt on stderr), never a fixed time, so the tests pass on a loaded
machine.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from labcli.storage import read_run

STANDIN = Path(__file__).resolve().parent / "quanser_standin"
TIMEOUT = 60.0


def _wait_for(predicate, proc, what: str, timeout: float = TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the process ended before {what}: {proc.stderr.read()}")
        time.sleep(0.02)
    pytest.fail(f"no sign of {what} within {timeout:g} s")


def _samples(path: Path) -> int:
    try:
        return len(read_run(path, load_signals=["t"]).signals.get("t", ()))
    except Exception:
        return 0


def _labcli(labcli_exe, *args, env=None, **kw):
    return subprocess.Popen(
        [labcli_exe, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        **kw,
    )


# -- run files -------------------------------------------------------------------------


def test_six_runs_started_together_make_six_good_files(labcli_exe, tmp_path):
    procs = [
        _labcli(labcli_exe, "step-p", "--duration", "0.5s", "--seed", str(i), cwd=tmp_path)
        for i in range(6)
    ]
    for p in procs:
        p.communicate(timeout=TIMEOUT)
        assert p.returncode == 0
    files = sorted((tmp_path / "runs").glob("*.h5"))
    assert len(files) == 6
    seeds = sorted(read_run(f).attrs["seed"] for f in files)
    assert seeds == list(range(6)) and all(read_run(f).status == "complete" for f in files)


def test_a_second_writer_of_the_same_file_is_refused_and_the_first_is_untouched(
    labcli_exe, tmp_path
):
    out = tmp_path / "same.h5"
    first = _labcli(labcli_exe, "step-p", "--realtime", "--duration", "3s", "--out", str(out))
    _wait_for(lambda: _samples(out) > 0, first, "the first run's first flush")
    second = _labcli(labcli_exe, "step-p", "--duration", "1s", "--out", str(out))
    _, err = second.communicate(timeout=TIMEOUT)
    assert second.returncode == 2
    assert err == (
        f"labcli: error: --out: {out} exists; give another name, or --force to overwrite it\n"
    )
    first.communicate(timeout=TIMEOUT)
    assert first.returncode == 0
    run = read_run(out)
    assert run.status == "complete" and len(run.signals["t"]) == 3000


def _file_size_limit(limit: int):
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_a_full_disk_stops_the_run_with_a_readable_aborted_file(labcli_exe, tmp_path):
    out = tmp_path / "full.h5"
    proc = _labcli(
        labcli_exe,
        "step-p",
        "--duration",
        "20s",
        "--out",
        str(out),
        preexec_fn=_file_size_limit(2_500_000),  # the predictions (1.4 MB) fit; the run does not
    )
    stdout, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 1
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(
        f"run aborted: the disk is full while writing {out}: the run stopped at t = "
    )
    with h5py.File(out, "r") as f:  # a plain HDF5 reader opens it
        assert f.attrs["status"] == "aborted" and "the disk is full" in f.attrs["reason"]
        n = f["signals/t"].shape[0]
        assert 1000 < n < 20_000
        assert json.loads(f.attrs["stop"])["volts"] == 0.0
    assert len(read_run(out).signals["x"]) == n


def test_a_full_disk_stops_a_monte_carlo_with_one_line_and_a_readable_file(labcli_exe, tmp_path):
    # 10 stored runs of 14 signals each: HDF5 keeps their metadata until a flush, which
    # once overran the limit (a crash, 660 lines) while the batch reported "complete"
    out = tmp_path / "mc.h5"
    proc = _labcli(
        labcli_exe,
        *("swingup", "--monte-carlo", "10", "--keep-signals", "--duration", "10s"),
        *("--out", str(out)),
        preexec_fn=_file_size_limit(683 * 1024),
    )
    stdout, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 1, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"run aborted: the disk is full while writing {out}: ")
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "aborted" and "the disk is full" in f.attrs["reason"]
    assert read_run(out).status == "aborted"


def test_no_room_for_the_file_is_one_line_and_no_run(labcli_exe, tmp_path):
    proc = _labcli(
        labcli_exe,
        "step-p",
        "--duration",
        "60s",
        "--out",
        str(tmp_path / "none.h5"),
        preexec_fn=_file_size_limit(200_000),
    )
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 1
    assert err == (
        f"labcli: error: the disk is full: no room for the run file {tmp_path / 'none.h5'}; "
        "nothing was run\n"
    )
    assert not (tmp_path / "none.h5").exists()


def test_a_killed_writers_file_opens_in_a_plain_hdf5_reader(labcli_exe, tmp_path):
    out = tmp_path / "killed.h5"
    proc = _labcli(labcli_exe, "step-p", "--realtime", "--duration", "30s", "--out", str(out))
    _wait_for(lambda: _samples(out) >= 500, proc, "500 flushed samples")
    proc.kill()
    proc.wait(timeout=TIMEOUT)
    with h5py.File(out, "r") as f:  # no swmr=True, no h5clear
        assert f.attrs["status"] == "running"
        assert f["signals/t"].shape[0] >= 500
    run = read_run(out)
    assert run.status == "incomplete" and "killed or crashed" in run.reason


# -- a stop at every phase, on the stand-in board ----------------------------------------


@pytest.fixture
def board(tmp_path):
    """Run labcli on the stand-in board; returns (start, marks folder, log)."""
    marks = tmp_path / "marks"
    marks.mkdir()
    log = tmp_path / "hil.json"

    def start(*args, stdin=None, **cfg):
        cfg.update(marks=str(marks), log=str(log))
        env = {
            **os.environ,
            "PYTHONPATH": str(STANDIN),
            "QUANSER_STANDIN": json.dumps(cfg),
        }
        return subprocess.Popen(
            [str(Path(sys.executable).parent / "labcli"), *args],
            stdin=stdin,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=tmp_path,
        )

    return start, marks, log


def _released(log: Path) -> dict:
    report = json.loads(log.read_text())
    assert report["last_volts"] == 0.0 and report["violations"] == [], report
    return report


RUN = [
    "step-p",
    "--backend",
    "quanser",
    "--no-centre",
    "--duration",
    "30s",
    "--out",
    "run.h5",
    "--max-lag",
    "100ms",
]


def test_ctrl_c_while_the_board_opens_closes_it_and_keeps_no_file(board, tmp_path):
    start, marks, log = board
    proc = start(*RUN, "--yes", open_delay=30)
    _wait_for(lambda: (marks / "opening").exists(), proc, "the board opening")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130 and "Traceback" not in err
    assert err.splitlines()[-1].startswith("labcli: interrupted: interrupted by the user (Ctrl-C)")
    assert "nothing was recorded, no file kept" in err
    _released(log)
    assert not (tmp_path / "run.h5").exists()


@pytest.mark.parametrize(
    ("sig", "words"),
    [
        (signal.SIGINT, "interrupted by the user (Ctrl-C)"),
        (signal.SIGTERM, "terminated by signal SIGTERM"),
        (signal.SIGHUP, "terminated by signal SIGHUP"),
    ],
)
def test_a_stop_in_the_loop_writes_0_V_and_an_interrupted_file(board, tmp_path, sig, words):
    start, marks, log = board
    proc = start(*RUN, "--yes", "--json")
    _wait_for(lambda: (marks / "sampling").exists(), proc, "the loop sampling")
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130 and "Traceback" not in err
    doc = json.loads(out)
    assert doc["status"] == "interrupted" and doc["reason"] == words
    run = read_run(tmp_path / "run.h5")
    assert run.status == "interrupted" and run.reason == words
    # the board marks "sampling" as it reads its 100th sample: the 99 before it had their
    # whole tick (read, volts written) and are kept; the 100th may be cut by the stop
    assert run.attrs["stop"]["volts"] == 0.0 and len(run.signals["t"]) >= 99
    _released(log)


def test_a_second_ctrl_c_during_the_teardown_cannot_cut_it_short(board, tmp_path):
    start, marks, log = board
    proc = start(*RUN, "--yes", close_delay=1.0)
    _wait_for(lambda: (marks / "sampling").exists(), proc, "the loop sampling")
    proc.send_signal(signal.SIGINT)
    _wait_for(lambda: (marks / "closing").exists(), proc, "the teardown")
    proc.send_signal(signal.SIGINT)  # while the board is being closed
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130 and "Traceback" not in err and "KeyboardInterrupt" not in err
    assert err.splitlines()[-1] == "labcli: interrupted: interrupted by the user (Ctrl-C)"
    run = read_run(tmp_path / "run.h5")
    assert run.status == "interrupted" and run.metrics  # finished: status, stop, metrics
    _released(log)


def test_no_answer_at_the_prompt_leaves_no_file(board, tmp_path):
    start, marks, log = board
    proc = start(*RUN, stdin=subprocess.DEVNULL)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130 and "Traceback" not in err
    assert "Run 1: centre the cart on the track" in err
    assert err.splitlines()[-1] == (
        "labcli: interrupted: no answer at the prompt (end of input), at the prompt before run 1"
    )
    assert not (tmp_path / "run.h5").exists() and not (marks / "opening").exists()


def test_ctrl_c_at_the_prompt_leaves_no_file(board, tmp_path):
    start, marks, log = board
    proc = start(*RUN, stdin=subprocess.PIPE)
    seen = []

    def prompted() -> bool:
        seen.append(proc.stderr.read(1))
        return "".join(seen).endswith("press Enter to start: ")

    _wait_for(prompted, proc, "the prompt")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130 and "Traceback" not in err
    assert err.splitlines()[-1] == (
        "labcli: interrupted: interrupted by the user (Ctrl-C), at the prompt before run 1"
    )
    assert not (tmp_path / "run.h5").exists()


# -- analyze ----------------------------------------------------------------------------


def test_a_killed_analyze_worker_loses_no_file(labcli_exe, tmp_path):
    from labcli.experiment import RunOptions
    from labcli.labs.step_p import run_step_p
    from labcli.params import load_params

    run_step_p(RunOptions(params=load_params(), out=tmp_path / "a.h5", duration=2.0), K=16.2)
    data = (tmp_path / "a.h5").read_bytes()
    for i in range(300):
        (tmp_path / f"copy{i:03d}.h5").write_bytes(data)
    proc = _labcli(labcli_exe, "analyze", str(tmp_path), "--jobs", "2", "--json")
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")

    def workers() -> list[int]:
        """The pool's workers: the children but multiprocessing's resource tracker (a
        child too, started when the pool makes its first lock: killing it is not the
        case under test)."""
        found = []
        try:
            pids = [int(p) for p in children.read_text().split()]
        except OSError:
            return []
        for pid in pids:
            try:
                command = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if b"resource_tracker" not in command:
                found.append(pid)
        return found

    _wait_for(lambda: len(workers()) >= 2, proc, "the workers")
    os.kill(workers()[-1], signal.SIGKILL)
    out, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 0 and out.strip(), err
    rows = json.loads(out)
    assert len(rows) == 301 and all(r["error"] is None for r in rows), err
    assert proc.returncode == 0 and "analysed 301 file(s), 0 failed" in err


def test_ctrl_c_while_the_figure_is_drawn_leaves_the_stored_run_whole(labcli_exe, tmp_path):
    out = tmp_path / "big.h5"
    # a long run drawn as SVG: the figure takes a while after the run is stored
    proc = _labcli(
        labcli_exe,
        "step-p",
        "--duration",
        "200s",
        "--out",
        str(out),
        "--plot",
        "big.svg",
        cwd=tmp_path,
    )

    def drawing() -> bool:
        # the sign: the figure's temporary file beside its name, made as matplotlib
        # starts writing it (the run is stored by then); a check of the run file's state
        # saw it late under load, and the signal came after the figure
        return any(tmp_path.glob(".big-*.svg"))

    _wait_for(drawing, proc, "the figure being written")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130 and "Traceback" not in err
    assert err.splitlines()[-1] == "labcli: interrupted: interrupted by the user (Ctrl-C)"
    run = read_run(out)
    assert run.status == "complete" and len(run.signals["t"]) == 200_000
    # the figure is whole or not there, and its temporary file is gone
    figure = tmp_path / "big.svg"
    assert not figure.exists() or figure.read_text().rstrip().endswith("</svg>")
    assert not any(tmp_path.glob(".big-*"))


def test_ctrl_c_of_analyze_prints_its_line(labcli_exe, tmp_path):
    from labcli.experiment import RunOptions
    from labcli.labs.step_p import run_step_p
    from labcli.params import load_params

    run_step_p(RunOptions(params=load_params(), out=tmp_path / "a.h5", duration=2.0), K=16.2)
    data = (tmp_path / "a.h5").read_bytes()
    for i in range(300):
        (tmp_path / f"copy{i:03d}.h5").write_bytes(data)
    proc = _labcli(labcli_exe, "analyze", str(tmp_path), "--jobs", "2")
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    _wait_for(lambda: len(children.read_text().split()) >= 2, proc, "the workers")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130 and "Traceback" not in err
    assert err.splitlines()[-1] == "labcli: interrupted: interrupted by the user (Ctrl-C)"
