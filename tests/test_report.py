"""The lab report (labcli.report): figures drawn in worker processes and reused from the
cache for the same run file; a figure that fails does not sink the report."""

from __future__ import annotations

import re

import pytest

from labcli import report
from labcli.report import write_report


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    from labcli.cli.main import main

    folder = tmp_path_factory.mktemp("reportruns")
    paths = []
    for i, k in enumerate(("16.2", "29.3")):
        out = folder / f"{i}.h5"
        try:
            main(["step-p", "--k", k, "--duration", "1s", "--out", str(out), "--json"])
        except SystemExit as exc:
            assert exc.code == 0
        paths.append(out)
    return paths


def _figures(page: str) -> list[str]:
    return re.findall(r'src="data:image/png;base64,([^"]+)"', page)


def test_figures_are_drawn_in_workers_once_and_then_reused(two_runs, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    out, skipped = write_report(two_runs, tmp_path / "a.html", jobs=2, cache=cache)
    assert skipped == []
    first = _figures(out.read_text())
    assert len(first) == 2 and first[0] != first[1]
    assert len(list(cache.glob("*.json"))) == 2

    def no_drawing(*args, **kwargs):
        raise AssertionError("a cached figure was drawn again")

    monkeypatch.setattr("labcli.plotting.plot_runs", no_drawing)
    done = []
    out, _ = write_report(two_runs, tmp_path / "b.html", jobs=1, progress=done.append, cache=cache)
    assert _figures(out.read_text()) == first
    assert sum(done) == 2  # the progress callback saw every figure


def test_a_changed_run_file_is_drawn_again(two_runs, tmp_path):
    import shutil

    import h5py

    cache = tmp_path / "cache"
    copy = tmp_path / "copy.h5"
    shutil.copy(two_runs[0], copy)
    write_report([copy], tmp_path / "a.html", jobs=1, cache=cache)
    with h5py.File(copy, "a") as f:
        f.attrs["note"] = "changed"
    write_report([copy], tmp_path / "b.html", jobs=1, cache=cache)
    assert len(list(cache.glob("*.json"))) == 2


def test_a_figure_that_fails_leaves_a_line_not_a_broken_report(two_runs, tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise ValueError("no such axis")

    monkeypatch.setattr("labcli.plotting.plot_runs", broken)
    out, _ = write_report(two_runs[:1], tmp_path / "a.html", jobs=1, cache=False)
    page = out.read_text()
    assert "(no figure: ValueError: no such axis)" in page
    assert _figures(page) == []


def test_the_cache_folder_follows_labcli_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("LABCLI_CACHE", str(tmp_path))
    assert report.cache_folder() == tmp_path / "figures"


def test_a_sine_run_is_reported_by_its_frequency_table_not_an_empty_metrics_table(cli, tmp_path):
    # a place-poles sine run is measured as a frequency response: the report shows it as
    # the terminal does (each frequency, the model's and the run's gain and phase)
    r = cli("place-poles", "--ref", "sine", "--amp", "0.1m", "--omega", "1,2", "--out", "s.h5")
    assert r.code == 0, r.err
    out, _ = write_report([tmp_path / "s.h5"], tmp_path / "r.html", jobs=1, cache=False)
    page = out.read_text()
    assert (
        "<table><tr><th>metric</th><th>predicted (model)</th><th>measured</th></tr></table>"
        not in page
    )
    heads = re.findall(r"<tr>((?:<th>[^<]*</th>)+)</tr>", page)
    assert "<th>omega</th><th>gain model</th><th>phase model</th><th>gain run</th>" in "".join(
        heads
    )
    rows = re.findall(r"<tr><td>(\d+ rad/s)</td><td>([-\d.]+)</td>", page)
    assert [w for w, _ in rows] == ["1 rad/s", "2 rad/s"]
    from labcli.storage import read_run

    model = read_run(tmp_path / "s.h5").attrs["predicted_metrics"]["frequency_response"]
    assert [float(g) for _, g in rows] == pytest.approx([m["gain"] for m in model], rel=1e-3)


def test_a_file_that_kills_its_worker_is_still_reported_without_its_figure(
    two_runs, tmp_path, monkeypatch
):
    import os

    pngs = report._pngs

    def dies_on_the_second(run):
        if run.path.name == two_runs[1].name:
            os._exit(3)  # the worker dies (as on a file that crashes the HDF5 library)
        return pngs(run)

    monkeypatch.setattr(report, "_pngs", dies_on_the_second)  # the forked workers' too
    out, skipped = write_report(two_runs, tmp_path / "a.html", jobs=2, cache=False)
    page = out.read_text()
    assert skipped == []
    assert page.count("<h3>") == 2  # both runs, with their tables
    assert "(no figure: the process drawing it died)" in page
    assert len(_figures(page)) == 1
