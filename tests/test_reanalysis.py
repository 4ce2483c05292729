"""Reanalysis of stored runs, file by file."""

from pathlib import Path

import pytest

from labcli.experiment import RunOptions
from labcli.labs.step_p import run_step_p
from labcli.reanalysis import Limits, analyse_file, finite, headline


def test_step_run_reanalysed_equals_the_lab_and_limits_judge(params, tmp_path):
    path = tmp_path / "s.h5"
    r = run_step_p(RunOptions(params=params, out=path), K=16.2, step=0.15)
    (row,) = analyse_file(path, Limits(os_max=1.0, tr_max=0.5))
    assert row.error is None and row.lab == "step-p" and row.passed is True
    assert row.metrics["rise_time"] == pytest.approx(r.measured["rise_time"], rel=1e-12)
    (row,) = analyse_file(path, Limits(tr_max=0.3))
    assert row.passed is False
    (wide,) = analyse_file(path, Limits(settling_band=0.1))
    assert wide.metrics["settling_time"] < row.metrics["settling_time"]


def test_unreadable_files_are_rows_with_reasons(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    (row,) = analyse_file(bad)
    assert row.error and row.status == "unreadable"
    (row,) = analyse_file(tmp_path / "missing.h5")
    assert "no such file" in row.error


def test_headline_falls_back_to_what_a_run_has():
    assert headline("tune-pd", {"rise_time": 0.1}) == "rise_time"
    assert headline("tune-pd", {"gain": 1.0, "rms_error": 0.1}) == "gain"
    assert headline("nope") is None


def test_finite_turns_missing_values_into_none():
    assert finite(float("nan")) is None and finite(float("inf")) is None
    assert finite(0.25) == 0.25 and finite("x") == "x"


def test_list_runs_says_each_runs_lab_settings_and_headline_and_filters(params, tmp_path):
    from datetime import UTC, datetime, timedelta

    from labcli.reanalysis import list_runs
    from labcli.storage import read_run

    folder = tmp_path / "runs"
    (folder / "week1").mkdir(parents=True)
    run_step_p(RunOptions(params=params, out=folder / "week1" / "a.h5", duration=1.0), K=20.0)
    (folder / "broken.h5").write_text("not a run")
    items = list_runs(folder)
    assert [Path(it["path"]).name for it in items] == ["broken.h5", "a.h5"]
    assert "error" in items[0] and "error" not in items[1]
    a = items[1]
    assert a["lab"] == "step-p" and a["status"] == "complete" and a["backend"] == "sim"
    assert a["settings"].startswith("K=20") and a["headline"] == "rise_time"
    assert (
        a["value"] == read_run(folder / "week1" / "a.h5", load_signals=False).metrics["rise_time"]
    )
    assert list_runs(folder, lab="lqr") == [items[0]]  # an unreadable file is always listed
    made = datetime.fromisoformat(a["created"].replace("Z", "+00:00"))
    assert len(list_runs(folder, since=made - timedelta(seconds=1))) == 2
    assert len(list_runs(folder, since=made + timedelta(days=1))) == 1
    assert made.tzinfo is not None and made <= datetime.now(UTC)
