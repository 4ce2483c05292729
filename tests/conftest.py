"""Shared fixtures: parameters, and running the CLI in-process."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from labcli.params import load_params

REPO = Path(__file__).resolve().parent.parent
IDEAL = REPO / "data" / "params" / "ip02-ideal.toml"


@pytest.fixture(scope="session")
def params():
    return load_params()


@pytest.fixture(scope="session")
def ideal():
    return load_params(IDEAL)


class CliResult:
    def __init__(self, code: int, out: str, err: str) -> None:
        self.code, self.out, self.err = code, out, err

    @property
    def json(self):
        return json.loads(self.out)


@pytest.fixture
def cli(capsys, tmp_path, monkeypatch):
    """Run ``labcli ARGS`` in-process in a temporary folder; returns code, out, err."""
    from labcli.cli.main import main

    monkeypatch.chdir(tmp_path)

    def run(*args: str) -> CliResult:
        monkeypatch.setattr(sys, "argv", ["labcli", *args])
        try:
            main(list(args))
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return run


@pytest.fixture
def labcli_exe():
    """The installed console script (for subprocess tests)."""
    exe = Path(sys.executable).parent / "labcli"
    assert exe.exists(), "labcli is not installed in this environment"
    return str(exe)


def pytest_configure(config):
    import tempfile

    os.environ.setdefault("MPLBACKEND", "Agg")
    # the report's figure cache of a test session is its own, never the user's
    os.environ["LABCLI_CACHE"] = tempfile.mkdtemp(prefix="labcli-cache-")


def run_in_pty(cmd, cwd, env, stdout_pipe=False, answer=None):
    """Run ``cmd`` with stdin and stderr (and stdout unless ``stdout_pipe``) on a
    pseudo-terminal, reading until the process ends (a sign, not a fixed wait).

    ``answer(seen, write)``, if given, is called after each read with everything the
    terminal showed so far and a function that types into it (a person at the prompt).
    Returns the terminal's bytes, stdout if piped, and the exit status.
    """
    import pty
    import select
    import subprocess
    import time

    master, slave = pty.openpty()
    out = subprocess.PIPE if stdout_pipe else slave
    proc = subprocess.Popen(cmd, stdin=slave, stdout=out, stderr=slave, cwd=cwd, env=env)
    os.close(slave)
    seen = b""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the terminal closed: the process ended
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
        if answer is not None:
            answer(seen, lambda data: os.write(master, data))
    piped = proc.stdout.read().decode() if stdout_pipe else ""
    code = proc.wait(timeout=60)
    os.close(master)
    return seen, piped, code


#: the README's commands, run in a process of their own (tests/readme_commands.py)
_README_RUN: dict = {}
#: where a pytest-xdist worker finds the README's results (set by the controlling process)
README_RESULTS_ENV = "LABCLI_TEST_README_RESULTS"


def _start_readme_commands() -> Path:
    """Start the README's commands in a process of their own; the file of its results."""
    import subprocess
    import tempfile

    root = Path(tempfile.mkdtemp(prefix="labcli-readme-"))
    results = root / "results.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            str(Path(__file__).parent / "readme_commands.py"),
            str(root / "w"),
            str(results),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    _README_RUN.update(proc=proc, results=results, root=root)
    return results


def _in_parallel(config) -> bool:
    """True in the controlling process of a pytest-xdist run (``-n 2``)."""
    return bool(getattr(config.option, "numprocesses", None)) and not hasattr(config, "workerinput")


def pytest_sessionstart(session):
    """With pytest-xdist, the controlling process starts the README's commands, once for
    every worker (each worker starting its own ran them twice, a core's worth of work),
    if the session's paths include test_readme.py; the workers find their results
    through the environment they inherit."""
    if not _in_parallel(session.config):
        return
    args = [str(a) for a in session.config.args]
    if any(a.rstrip("/").endswith("tests") or "test_readme" in a for a in args) or not args:
        os.environ[README_RESULTS_ENV] = str(_start_readme_commands())


def pytest_collection_finish(session):
    """Start the README's commands as the session begins, if test_readme's tests are to
    run: the minute they take uses the core the tests leave idle (a worker of a parallel
    run leaves that to the controlling process)."""
    if hasattr(session.config, "workerinput"):
        return
    if not any(item.path.name == "test_readme.py" for item in session.items):
        return
    _start_readme_commands()


def pytest_sessionfinish(session, exitstatus):
    import shutil

    proc = _README_RUN.get("proc")
    if proc is not None:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        shutil.rmtree(_README_RUN["root"], ignore_errors=True)


@pytest.fixture(scope="session")
def readme_results():
    """What each README command did (waits for the process that runs them to end, or,
    in a worker of a parallel run, for its results file: the sign that it has)."""
    import time

    proc = _README_RUN.get("proc")
    if proc is not None:
        _, err = proc.communicate()
        assert proc.returncode == 0, err[-3000:]
        return json.loads(_README_RUN["results"].read_text())
    shared = os.environ.get(README_RESULTS_ENV)
    assert shared, "the README's commands were not started"
    results, failed = Path(shared), Path(shared).with_suffix(".failed")
    deadline = time.monotonic() + 1800
    while not results.exists():
        assert not failed.exists(), failed.read_text()[-3000:]
        assert time.monotonic() < deadline, "the README's commands never finished"
        time.sleep(0.2)
    return json.loads(results.read_text())


def _same_metrics(got: dict | None, expected: dict | None) -> None:
    """``got`` has the keys and values of ``expected``: numbers within 1e-12 (relative),
    everything else equal."""
    assert got is not None and expected is not None
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        if isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
        else:
            assert got[key] == value, key


@pytest.fixture(scope="session")
def same_metrics():
    """Compares two metric tables (a long run's and the same run's in memory)."""
    return _same_metrics


#: one run of every lab, as its command line (the fixture lab_runs makes them)
LAB_RUNS = [
    ["step-p", "--duration", "1.5s"],
    ["tune-pd", "--duration", "1.5s"],
    ["tune-pd", "--input", "sine", "--duration", "3s"],
    ["calibrate-encoder", "--trials", "2", "--duration", "4s"],
    ["place-poles", "--duration", "1.5s"],
    ["observer", "--duration", "1.5s"],
    ["lqr", "--duration", "3s"],
    ["swingup", "--duration", "9s"],
]


@pytest.fixture(scope="session")
def lab_runs(tmp_path_factory):
    """One real simulator run of every lab (made once for the session)."""
    from labcli.cli.main import main

    folder = tmp_path_factory.mktemp("labruns")
    paths = []
    for i, args in enumerate(LAB_RUNS):
        out = folder / f"{i:02d}-{args[0]}.h5"
        try:
            main([*args, "--out", str(out), "--json"])
        except SystemExit as exc:
            assert exc.code == 0, args
        paths.append(out)
    return paths
