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
