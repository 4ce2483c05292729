"""Saved runs as a user meets them: analyze, runs, plot, export, import, report."""

import csv
import json
import shutil
import subprocess

import numpy as np
import pytest
from conftest import LAB_RUNS
from scipy.io import loadmat

from labcli.analysis import step_metrics
from labcli.storage import read_run


def test_analyze_200_mixed_runs_with_two_broken_files(cli, lab_runs, tmp_path, capsys):
    folder = tmp_path / "semester"
    folder.mkdir()
    for i in range(198):
        shutil.copy(lab_runs[i % len(lab_runs)], folder / f"run{i:03d}.h5")
    (folder / "notes.h5").write_text("not a run")
    good = (folder / "run000.h5").read_bytes()
    (folder / "cut.h5").write_bytes(good[: len(good) // 3])
    r = cli("analyze", str(folder), "--csv", "rows.csv", "--jobs", "2")
    assert r.code == 1
    lines = r.err.splitlines()  # each failed file on stderr, the table on stdout
    assert f"{folder / 'notes.h5'}: not an HDF5 file, so not a labcli run" in lines
    assert any(line.startswith(f"{folder / 'cut.h5'}: ") for line in lines)
    assert "notes.h5:" not in r.out and "rise time" in r.out  # headlines by label
    assert r.out.strip().splitlines()[-1] == "analysed 198 file(s), 2 failed"
    with open(tmp_path / "rows.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 198 and {row["lab"] for row in rows} >= {"step-p", "swingup", "lqr"}


def test_analyze_json_matches_the_lab_commands_metrics(cli, lab_runs):
    r = cli("analyze", *map(str, lab_runs), "--json")
    assert r.code == 0
    rows = r.json
    assert [row["lab"] for row in rows] == [a[0] for a in LAB_RUNS]
    assert all(set(row) >= {"path", "lab", "status", "metrics", "error"} for row in rows)
    for row, path in zip(rows, lab_runs, strict=True):
        stored = read_run(path, load_signals=False).metrics
        for key in ("rise_time", "overshoot", "counts_per_rev", "theta_max", "catch_time"):
            if stored.get(key) is not None:
                assert row["metrics"][key] == pytest.approx(stored[key], rel=1e-9), key


def test_analyze_limits_and_per_run(cli, tmp_path):
    cli("step-p", "--sweep", "20,40", "--run-sweep", "--duration", "1.5s", "--out", "s.h5")
    r = cli("analyze", "s.h5", "--per-run", "--tr-max", "0.3s", "--json")
    rows = r.json
    assert [row["run"] for row in rows] == [0, 1]
    assert [row["pass"] for row in rows] == [False, True]  # K=20 rises in 0.35 s, K=40 in 0.21
    r = cli("analyze", "s.h5", "--settling-band", "5%", "--json")
    assert len(r.json) == 1 and r.json[0]["metrics"]["runs"] == 2


def test_analyze_yinit_measures_from_the_value_given_as_matlab_does(cli, lab_runs):

    step_run = str(lab_runs[0])  # step-p
    signals = read_run(step_run).signals
    default = cli("analyze", step_run, "--json").json[0]["metrics"]
    first = cli("analyze", step_run, "--yinit", "first", "--json").json[0]["metrics"]
    below = cli("analyze", step_run, "--yinit", "-5cm", "--json").json[0]["metrics"]
    assert first == default
    expected = step_metrics(signals["t"], signals["x"], reference=0.15, initial=-0.05)
    assert below["rise_time"] == pytest.approx(expected.rise_time, rel=1e-12)
    assert below["undershoot"] == pytest.approx(expected.undershoot, abs=1e-12)
    assert below["rise_time"] != pytest.approx(default["rise_time"], rel=1e-3)


def test_analyze_yfinal_keeps_the_steady_state_error_of_the_record(cli, lab_runs):
    step_run = str(lab_runs[0])  # step-p on the realistic rig: friction stops it short
    plain = cli("analyze", step_run, "--json").json[0]["metrics"]
    aimed = cli("analyze", step_run, "--yfinal", "0.15m", "--json").json[0]["metrics"]
    assert plain["steady_state_error"] > 0.001
    assert aimed["steady_state_error"] == pytest.approx(plain["steady_state_error"], rel=1e-12)
    assert aimed["final_value"] == 0.15


def test_runs_lists_and_filters(cli, lab_runs):
    folder = lab_runs[0].parent
    r = cli("runs", str(folder), "--json")
    assert r.code == 0 and len(r.json) == len(lab_runs)
    assert {it["lab"] for it in r.json} == {a[0] for a in LAB_RUNS}
    r = cli("runs", str(folder), "--lab", "swingup", "--json")
    assert [it["lab"] for it in r.json] == ["swingup"] and r.json[0]["headline"] == "catch_time"
    r = cli("runs", str(folder), "--since", "2999-01-01", "--json")
    assert r.json == []


@pytest.mark.parametrize("index", range(len(LAB_RUNS)))
def test_every_labs_figure(cli, lab_runs, tmp_path, index):
    out = tmp_path / f"fig{index}.png"
    r = cli("plot", str(lab_runs[index]), "-o", str(out))
    assert r.code == 0 and out.stat().st_size > 20_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_overlays_and_default_location(cli, lab_runs, tmp_path):
    a = tmp_path / "a.h5"
    shutil.copy(lab_runs[0], a)
    r = cli("plot", str(a), str(lab_runs[1]), "-o", "both.svg")
    assert r.code == 0 and (tmp_path / "both.svg").stat().st_size > 10_000
    r = cli("plot", str(a))
    assert r.code == 0 and f"figure saved to {tmp_path / 'a.png'}" in r.out


def test_mat_export_loads_with_scipy(cli, lab_runs, tmp_path):
    r = cli("export", str(lab_runs[0]), "--mat", "run.mat")
    assert r.code == 0
    m = loadmat(tmp_path / "run.mat")
    run = read_run(lab_runs[0])
    assert np.allclose(m["x"].ravel(), run.signals["x"])
    assert np.allclose(m["t"].ravel(), run.signals["t"])
    assert m["counts"].shape == (len(run.signals["t"]), 2)
    assert m["meta"]["lab"][0, 0][0] == "step-p"
    multi = cli("export", str(lab_runs[3]), "--mat", "cal.mat")
    assert multi.code == 0
    cal = loadmat(tmp_path / "cal.mat")
    # several runs are one struct array, runs(i).signals.counts: no flat variable per run
    assert sorted(k for k in cal if not k.startswith("__")) == ["meta", "runs"]
    stored = read_run(lab_runs[3])
    assert cal["runs"].size == len(stored.runs)
    counts = cal["runs"].ravel()[1]["signals"][0, 0]["counts"]
    assert np.array_equal(counts, stored.runs[1].signals["counts"])


def test_poles_are_exported_to_matlab_as_complex_numbers(cli, tmp_path):
    r = cli("place-poles", "--duration", "2s", "--out", "pp.h5")
    assert r.code == 0, r.err
    assert cli("export", "pp.h5", "--mat", "pp.mat").code == 0
    design = loadmat(tmp_path / "pp.mat", squeeze_me=True)["meta"]["design"][()]
    stored = read_run(tmp_path / "pp.h5").attrs["design"]
    for key in ("requested_poles", "closed_loop_poles", "open_loop_poles"):
        poles = design[key][()]
        assert np.iscomplexobj(poles) and poles.shape == (4,)
        want = np.array([complex(re, im) for re, im in stored[key]])
        assert np.allclose(poles, want)
    assert (
        np.iscomplexobj(design["requested_poles"][()])
        and (np.abs(design["requested_poles"][()].imag) > 0).any()
    )


def test_csv_export_round_trips_through_import(cli, lab_runs, tmp_path):
    r = cli("export", str(lab_runs[0]), "--csv", "out")
    (metrics,) = (tmp_path / "out").glob("*-metrics.csv")
    (csvfile,) = set((tmp_path / "out").glob("*.csv")) - {metrics}
    head = metrics.read_text().splitlines()[0]
    assert head.startswith("run,label,status,") and "rise_time" in head
    header = csvfile.read_text().splitlines()[0]
    assert header.startswith("t [s],x [m],theta [rad]")
    r = cli("import", str(csvfile), "--lab", "step-p", "--out", "back.h5")
    assert r.code == 0
    back = read_run(tmp_path / "back.h5")
    orig = read_run(lab_runs[0])
    assert np.allclose(back.signals["x"], orig.signals["x"], rtol=1e-9)
    for key in ("rise_time", "overshoot", "settling_time", "final_value"):
        assert back.metrics[key] == pytest.approx(orig.metrics[key], rel=1e-6)


@pytest.mark.parametrize("index", range(len(LAB_RUNS)), ids=lambda i: " ".join(LAB_RUNS[i]))
def test_every_labs_exported_run_imports_back_with_the_same_analysis(
    cli, lab_runs, tmp_path, index
):
    lab = LAB_RUNS[index][0]
    orig = read_run(lab_runs[index])
    r = cli("export", str(lab_runs[index]), "--csv", "out")
    assert r.code == 0, r.err
    imported = sorted(p for p in (tmp_path / "out").glob("*.csv") if "-metrics" not in p.name)
    assert len(imported) == max(1, len(orig.runs))
    r = cli("import", str(imported[0]), "--lab", lab, "--out", "back.h5")
    assert r.code == 0, r.err
    back = read_run(tmp_path / "back.h5")
    first = orig.runs[0] if orig.runs else orig
    assert set(back.signals) == set(first.signals)  # every signal, mode and counts too
    for name, values in first.signals.items():
        assert back.signals[name].shape == values.shape, name
    analysed = cli("analyze", "back.h5", "--json").json[0]
    assert analysed["error"] is None
    expected = first.metrics if orig.runs else orig.metrics
    if lab == "calibrate-encoder":  # a recording does not say how far the cart moved:
        expected = {k: expected[k] for k in ("counts", "direction")}  # the count alone
        assert "counts_per_m" not in analysed["metrics"]
    for key, value in expected.items():
        if isinstance(value, float):
            assert analysed["metrics"][key] == pytest.approx(value, rel=1e-5, abs=1e-9), key
        elif isinstance(value, bool | int | str):
            assert analysed["metrics"][key] == value, key


def test_an_import_without_a_signal_the_analysis_reads_writes_nothing(cli, tmp_path):
    t = np.arange(0, 3, 1e-3)
    np.savetxt(
        tmp_path / "noisy.csv",
        np.column_stack([t, np.sin(t), np.cos(t), np.zeros_like(t)]),
        delimiter=",",
        header="t,x,theta,u",
        comments="",
    )
    r = cli("import", "noisy.csv", "--lab", "swingup", "--out", "sw.h5")
    assert r.code == 2
    assert r.err.strip() == (
        "labcli: error: noisy.csv: the swingup analysis reads mode, which it does not have "
        "(it has t, x, theta, u); name the column with --map mode=COLUMN"
    )
    assert not (tmp_path / "sw.h5").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["noisy.csv"]
    # an analysis that fails on what was recorded leaves no file either, so the
    # corrected command is not refused as "exists"
    x = np.where(t > 1, np.nan, 0.1)
    np.savetxt(tmp_path / "gap.csv", np.c_[t, x], delimiter=",", header="t,x", comments="")
    r = cli("import", "gap.csv", "--lab", "step-p", "--out", "gap.h5")
    assert r.code == 1 and r.err.count("\n") == 1, r.err
    assert "gap.csv: the step-p analysis of it failed: " in r.err and "not finite" in r.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gap.csv", "noisy.csv"]


def test_imported_response_gives_the_same_metrics_as_the_lab_command(cli, tmp_path):
    t = np.arange(0, 3, 1e-3)
    x = 0.15 * (1 - np.exp(-4 * t) * (np.cos(5 * t) + 0.8 * np.sin(5 * t)))
    np.savetxt(tmp_path / "rig.csv", np.column_stack([t, x, np.full_like(t, 0.15)]), delimiter=",")
    r = cli("import", "rig.csv", "--lab", "step-p", "--columns", "t,x,ref", "--out", "rig.h5")
    assert r.code == 0 and "imported rig.csv as rig.h5" in r.out
    ours = step_metrics(t, x, reference=0.15).to_dict()
    stored = read_run(tmp_path / "rig.h5").metrics
    for key, value in ours.items():
        assert stored[key] == pytest.approx(value, rel=1e-9), key
    analysed = cli("analyze", "rig.h5", "--json").json[0]["metrics"]
    assert analysed["rise_time"] == pytest.approx(ours["rise_time"], rel=1e-9)


def test_import_from_mat(cli, tmp_path):
    from scipy.io import savemat

    t = np.arange(0, 2, 1e-3)
    savemat(tmp_path / "old.mat", {"time": t, "pos": 0.1 * (1 - np.exp(-5 * t))})
    r = cli("import", "old.mat", "--lab", "step-p", "--columns", "t,x")
    assert r.code == 2 and r.err == "labcli: error: old.mat: no variable 'x' (it has time, pos)\n"
    r = cli("import", "old.mat", "--lab", "step-p", "--map", "x=pos")  # time is t
    assert r.code == 0 and "rise time (10-90 %): " in r.out


def test_report_is_self_contained_and_renders_its_figures(cli, lab_runs, tmp_path):
    r = cli("report", *map(str, lab_runs), "-o", "report.html")
    assert r.code == 0
    page = (tmp_path / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(lab_runs)
    assert 'src="http' not in page and "Lab 6d: swing-up" in page
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's chromium)")
    shot = tmp_path / "shot.png"
    subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--window-size=1200,2400",
            f"--screenshot={shot}",
            (tmp_path / "report.html").as_uri(),
        ],
        capture_output=True,
        timeout=120,
        check=True,
    )
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)[..., :3]
    # the figures' lines are matplotlib's tab:blue and tab:orange; count such pixels
    blue = np.all(np.abs(img - np.array([31, 119, 180]) / 255) < 0.08, axis=-1).sum()
    orange = np.all(np.abs(img - np.array([255, 127, 14]) / 255) < 0.08, axis=-1).sum()
    assert blue > 500 and orange > 500, (blue, orange)


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["analyze", "empty"], 2, "empty: no run files (*.h5) in this folder"),
        (["analyze", ""], 2, "PATH: an empty name names no file (it is not the current folder)"),
        (["analyze", "x.h5", "--csv", "out.csv", "--yinit", "low"], 2, "--yinit: "),
        (["analyze", "nothing-*.h5"], 2, "nothing-*.h5: the pattern matches no file"),
        (["analyze", "x.h5", "--jobs", "0"], 2, "--jobs: at least one process, got 0"),
        (["runs", ".", "--lab", "lab9"], 2, "--lab: 'lab9' is not a lab"),
        (["import", "no-time.csv", "--lab", "step-p"], 2, "no-time.csv: no time column t"),
        (["import", "no-time.csv", "--lab", "lab9"], 2, "--lab: 'lab9' is not a lab"),
        (["plot", "notes.h5"], 2, "notes.h5: not an HDF5 file"),
        (["export", "x.h5"], 2, "give --csv FOLDER or --mat FILE"),
        (["analyze", "x.h5", "--yinit", "low"], 2, "--yinit: "),
    ],
)
def test_bad_input_on_saved_runs(cli, tmp_path, args, code, message):
    (tmp_path / "empty").mkdir()
    (tmp_path / "x.h5").write_text("x")
    (tmp_path / "notes.h5").write_text("notes")
    (tmp_path / "no-time.csv").write_text("pos,ref\n0.1,0.15\n0.2,0.15\n")
    r = cli(*args)
    assert r.code == code, (r.out, r.err)
    assert r.err.count("\n") == 1 and message in r.err and "Traceback" not in r.err


def test_to_pandas(lab_runs):
    pd = pytest.importorskip("pandas")
    df = read_run(lab_runs[0]).to_pandas()
    assert isinstance(df, pd.DataFrame) and "counts_1" in df.columns and df.index.name == "t"
    json.dumps(list(df.columns))


def test_runs_fits_80_columns_with_whole_file_names(cli, lab_runs, tmp_path, monkeypatch):
    import shutil as sh

    folder = tmp_path / "runs"
    folder.mkdir()
    names = []
    for i, path in enumerate(lab_runs):
        lab = read_run(path, load_signals=False).lab
        name = f"20261214-1604{i:02d}-{lab}.h5"  # as labcli names a run
        sh.copy(path, folder / name)
        names.append(name)
    sh.copy(lab_runs[0], folder / "my step.h5")
    monkeypatch.setenv("COLUMNS", "80")
    r = cli("runs", str(folder))
    assert r.code == 0, r.err
    lines = r.out.splitlines()
    assert max(len(line) for line in lines) <= 80
    for name in [*names, "my step.h5"]:
        assert any(name in line for line in lines), name  # never cut to 20261214-160…
    # a name labcli did not give says its lab and the date the file records on a second line
    made = read_run(lab_runs[0], load_signals=False).attrs["created"][:10]
    at = next(i for i, line in enumerate(lines) if "my step.h5" in line)
    assert f"step-p, {made}" in lines[at + 1]
    assert "rise time" in r.out and " s" in r.out  # the headline with its unit
    assert "…" not in r.out  # no column cut short (the headline once kept 3 characters)
    for lab in {read_run(p, load_signals=False).lab for p in lab_runs}:
        assert lab in r.out or any(lab in n for n in names)


def test_show_labels_and_units_the_metrics_in_the_lab_table_order(cli, lab_runs, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    r = cli("show", str(lab_runs[0]))
    assert r.code == 0, r.err
    out = r.out
    assert "sample rate" in out and "1000 Hz" in out
    order = [out.index(label) for label in ("rise time (10-90 %)", "settling time", "overshoot")]
    assert order == sorted(order)
    m = read_run(lab_runs[0], load_signals=False).metrics
    assert f"{m['rise_time']:.4g} s" in out


def test_analyze_csv_headers_carry_units(cli, lab_runs, tmp_path):
    r = cli("analyze", *map(str, lab_runs), "--csv", "rows.csv")
    assert r.code == 0, r.err
    header = (tmp_path / "rows.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["path", "run", "lab", "status", "pass"]
    for column in ("rise_time [s]", "overshoot [%]", "x_max [m]", "theta_max [rad]", "u_max [V]"):
        assert column in header, column
    assert "settled" in header  # no unit: no brackets


def test_the_report_prints_the_design_as_the_terminal_does(cli, lab_runs, tmp_path):
    r = cli("report", str(lab_runs[0]), "-o", "one.html")
    assert r.code == 0, r.err
    page = (tmp_path / "one.html").read_text()
    assert '<td class="name">loop</td><td class="name">u = K (x_ref - x), K = 16.2 V/m</td>' in page
    assert "rise time (10-90 %) [s]" in page


def test_import_of_many_files_imports_each_beside_it_and_names_the_failures(
    cli, lab_runs, tmp_path
):
    r = cli("export", str(lab_runs[0]), "--csv", "out")
    assert r.code == 0, r.err
    (metrics,) = (tmp_path / "out").glob("*-metrics.csv")
    (signals,) = set((tmp_path / "out").glob("*.csv")) - {metrics}
    for name in ("a.csv", "b.csv"):
        shutil.copy(signals, tmp_path / name)
    (tmp_path / "c.csv").write_text("x,ref\n0,0\n")  # no time column
    r = cli("import", "a.csv", "b.csv", "c.csv", "--lab", "step-p")
    assert r.code == 1
    assert "imported a.csv as a.h5" in r.out and "imported b.csv as b.h5" in r.out
    assert r.out.strip().splitlines()[-1] == "imported 2 file(s), 1 failed"
    assert r.err.startswith("c.csv: ") and "no time column t" in r.err
    assert read_run(tmp_path / "a.h5").metrics["rise_time"] > 0
    r = cli("import", "a.csv", "b.csv", "--lab", "step-p", "--out", "one.h5")
    assert r.code == 2 and "--out names one run file, and 2 files were given" in r.err
    r = cli("import", "a.csv", "b.csv", "--lab", "step-p")  # a.h5 exists: nothing written
    assert r.code == 2 and "a.h5" in r.err


def test_analyze_yfinal_last_measures_against_the_last_sample(cli, tmp_path):
    """Issue 41 point 5: ``--yfinal last`` is MATLAB's ``stepinfo(y, t)`` (and
    python-control's ``step_info``): the final value is the last sample."""
    import json

    assert cli("step-p", "--k", "8", "--duration", "2s", "--out", "k8.h5").code == 0
    x = read_run(tmp_path / "k8.h5").signals["x"]
    last = json.loads(cli("analyze", "k8.h5", "--yfinal", "last", "--json").out)[0]["metrics"]
    mean = json.loads(cli("analyze", "k8.h5", "--json").out)[0]["metrics"]
    assert last["final_value"] == float(x[-1]) != mean["final_value"]
    # the steady-state error stays where the record came to rest (its tail mean)
    assert last["steady_state_error"] == mean["steady_state_error"]
    bad = cli("analyze", "k8.h5", "--yfinal", "end")
    assert bad.code == 2 and "or 'ref' for the run's reference step, 'last' for its" in bad.err
