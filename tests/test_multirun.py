"""Every kind of multi-run file (calibration trials, a run sweep, a Monte Carlo) through
every saved-run command, with the outputs' contents checked."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from scipy.io import loadmat

from labcli.storage import read_run

KINDS = {
    "trials": (["calibrate-encoder", "--trials", "3", "--duration", "4s"], 3),
    "sweep": (["step-p", "--sweep", "10:30:5", "--run-sweep", "--duration", "1s"], 5),
    "monte-carlo": (["swingup", "--monte-carlo", "12", "--duration", "3s"], 12),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from labcli.cli.main import main

    folder = tmp_path_factory.mktemp("multi")
    out = {}
    for kind, (args, _) in KINDS.items():
        path = folder / f"{kind}.h5"
        try:
            main([*args, "--out", str(path), "--json"])
        except SystemExit as exc:
            assert exc.code in (0, None, 1)  # a Monte Carlo's rigs may stop early
        out[kind] = path
    return out


@pytest.mark.parametrize("kind", list(KINDS))
def test_the_file_holds_its_runs_in_order(files, kind):
    run = read_run(files[kind])
    n = KINDS[kind][1]
    assert len(run.runs) == n
    with h5py.File(files[kind], "r") as f:
        assert list(f["runs"]) == [f"{i:03d}" for i in range(n)]  # zero-padded: in order
        if kind == "monte-carlo":
            table = f["monte_carlo"][()]
            assert len(table) == n and list(table["run"]) == list(range(n))
            assert "catch_time" in table.dtype.names and "balanced" in table.dtype.names
            pd = pytest.importorskip("pandas")
            frame = pd.DataFrame(table)  # pandas reads the table as it is
            assert len(frame) == n and frame["balanced"].isin([0.0, 1.0]).all()


@pytest.mark.parametrize("kind", list(KINDS))
def test_show_analyze_per_run_and_runs(cli, files, kind):
    n = KINDS[kind][1]
    r = cli("show", str(files[kind]), "--json")
    assert r.code == 0 and len(r.json["runs"]) == n
    r = cli("analyze", str(files[kind]), "--per-run", "--json")
    assert r.code == 0, r.err
    rows = r.json
    assert [row["run"] for row in rows] == list(range(n)) and all(not row["error"] for row in rows)
    stored = read_run(files[kind])
    assert [row["metrics"] for row in rows] == json.loads(
        json.dumps([sub.metrics for sub in stored.runs])
    )
    r = cli("runs", str(files[kind].parent), "--json")
    assert r.code == 0 and str(files[kind]) in {row["path"] for row in r.json}


@pytest.mark.parametrize("kind", list(KINDS))
def test_plot_draws_the_family(cli, files, kind, tmp_path):
    import matplotlib.image

    r = cli("plot", str(files[kind]), "-o", "family.png")
    assert r.code == 0, r.err
    image = matplotlib.image.imread(tmp_path / "family.png")[..., :3]
    assert image.std() > 0.05
    colours = {tuple(np.round(p, 1)) for p in image.reshape(-1, 3)[::37]}
    assert len(colours) > 6  # several colours: one run each, or a colour map


@pytest.mark.parametrize("kind", list(KINDS))
def test_export_writes_a_csv_per_run_a_metrics_table_and_a_struct_array(cli, files, kind, tmp_path):
    n = KINDS[kind][1]
    r = cli("export", str(files[kind]), "--csv", "csv", "--mat", "all.mat")
    assert r.code == 0, r.err
    table = (tmp_path / "csv" / f"{kind}-metrics.csv").read_text().splitlines()
    assert len(table) == n + 1 and table[0].startswith("run,label,status,")
    per_run = sorted((tmp_path / "csv").glob(f"{kind}-run*.csv"))
    stored = read_run(files[kind])
    with_signals = [sub for sub in stored.runs if "t" in sub.signals]
    assert len(per_run) == len(with_signals)  # a Monte Carlo keeps its metrics only
    m = loadmat(tmp_path / "all.mat", squeeze_me=True, struct_as_record=False)
    assert len(m["runs"]) == n and m["runs"][0].status == stored.runs[0].status
    first = stored.runs[0].metrics
    key = next(k for k, v in first.items() if isinstance(v, float))
    assert getattr(m["runs"][0].metrics, key) == pytest.approx(first[key])


@pytest.mark.parametrize("kind", list(KINDS))
def test_to_pandas_has_a_run_level(files, kind):
    pytest.importorskip("pandas")
    run = read_run(files[kind])
    df = run.to_pandas()
    n = KINDS[kind][1]
    if kind == "monte-carlo":  # stored without signals: a row of metrics per run
        assert len(df) == n and df.index.name == "run" and "catch_time" in df.columns
    else:
        assert df.index.names == ["run", "t"]
        assert sorted(set(df.index.get_level_values("run"))) == list(range(n))
        assert df.attrs["units"]["x"] == "m"


def test_report_has_each_file(cli, files, tmp_path):
    r = cli("report", *map(str, files.values()), "-o", "multi.html")
    assert r.code == 0, r.err
    page = (tmp_path / "multi.html").read_text()
    for path in files.values():
        assert path.name in page
