"""The Python API: docs/api.md's examples run, and a lab function returns exactly what
its command's --json prints."""

from __future__ import annotations

import doctest
import shutil
from pathlib import Path

import pytest

import labcli

REPO = Path(__file__).resolve().parent.parent


def test_the_examples_of_docs_api_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shutil.copytree(REPO / "data", tmp_path / "data")
    failures, tests = doctest.testfile(
        str(REPO / "docs" / "api.md"), module_relative=False, optionflags=doctest.ELLIPSIS
    )
    assert tests > 10 and failures == 0
    assert (tmp_path / "k16.h5").exists() and (tmp_path / "k16.png").exists()


def test_a_lab_function_returns_what_its_command_prints(cli):
    by_cli = cli("tune-pd", "--kd", "5", "--zero", "12", "--no-save", "--json").json
    by_api = labcli.tune_pd(kd=5, zero=12, save=False)
    assert by_api == by_cli


def test_every_lab_has_its_function():
    from labcli.labs.registry import lab_names

    for name in lab_names():
        function = getattr(labcli, name.replace("-", "_"))
        assert function.__name__ == name.replace("-", "_") and name in function.__doc__


def test_an_unknown_option_names_the_lab_s_options():
    with pytest.raises(TypeError, match="step-p takes no option 'kd'; its options are K, step"):
        labcli.step_p(kd=5, no_run=True)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        labcli.nope  # noqa: B018


def test_import_labcli_is_light():
    import subprocess
    import sys

    probe = (
        "import sys, labcli\n"
        "print(sorted(m for m in ('numpy', 'scipy', 'h5py', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert out.stdout.strip() == "[]", out.stderr
