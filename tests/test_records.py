"""Long runs: on disk, read in chunks, in memory at a bounded resolution; each lab
measures a long run as it measures the same run held in memory."""

from __future__ import annotations

import tempfile

import h5py
import numpy as np
import pytest

from labcli import records
from labcli.experiment import RunOptions
from labcli.labs.freq_resp import run_freq_resp
from labcli.labs.lqr import run_lqr
from labcli.labs.observer import run_observer
from labcli.labs.place_poles import run_place_poles
from labcli.labs.step_p import run_step_p
from labcli.labs.swingup import run_swingup
from labcli.labs.tune_pd import run_tune_pd
from labcli.records import (
    ScratchSink,
    Window,
    first_at_or_after,
    first_not_finite,
    first_not_increasing,
    is_long,
    read_view,
    stride,
    thinned,
)
from labcli.storage import read_run


def test_the_scratch_sink_keeps_blocks_where_they_belong_and_removes_its_file(tmp_path):
    sink = ScratchSink(tmp_path)
    t = np.arange(300_000) * 1e-3
    for a in range(0, len(t), 250):
        sink.append(0, {"t": t[a : a + 250], "counts": np.ones((250, 2), np.int32)}, a)
    sink.append(0, {"t": t[1000:1250] + 1.0}, 1000)  # handed over again, elsewhere
    sink.append(1, {"t": t[:10]})
    got = sink.signals(0)
    assert len(got["t"]) == len(t) and got["counts"].shape == (len(t), 2)
    assert np.array_equal(got["t"][:1000], t[:1000])
    assert np.array_equal(got["t"][1000:1250], t[1000:1250] + 1.0)
    assert np.array_equal(got["t"][1250:], t[1250:])
    assert np.array_equal(sink.signals(1)["t"][:], t[:10])
    sink.drop(1)
    assert sink.signals(1) == {}
    assert sink.path.exists()
    sink.close()
    assert list(tmp_path.iterdir()) == []


def test_a_window_reads_its_part_by_slices_and_as_an_array():
    w = Window(np.arange(10.0), 3, 8)
    assert len(w) == 5 and w.shape == (5,)
    assert list(w[1:3]) == [4.0, 5.0] and w[-1] == 7.0 and w[0] == 3.0
    assert list(np.asarray(w)) == [3.0, 4.0, 5.0, 6.0, 7.0]
    assert list(w[::2]) == [3.0, 5.0, 7.0]
    with pytest.raises(IndexError):
        w[5]


def test_thinned_keeps_every_kth_sample_and_the_last():
    t = np.arange(1_000_003.0)
    view = thinned({"t": t, "two": np.stack([t, -t], axis=1)}, most=1000)
    k = stride(len(t), 1000)
    assert k == 1001 and len(view["t"]) <= 1001
    assert view["t"][0] == 0 and view["t"][1] == k and view["t"][-1] == t[-1]
    assert np.array_equal(view["two"][:, 1], -view["t"])
    short = thinned({"t": t[:10]}, most=1000)
    assert np.array_equal(short["t"], t[:10])


def test_chunked_checks_find_the_first_bad_sample():
    x = np.zeros(200_000)
    assert first_not_finite(x) is None
    x[150_001] = np.nan
    assert first_not_finite(Window(x)) == 150_001
    t = np.arange(200_000) * 1e-3
    assert first_not_increasing(t) is None
    t[65_536] = t[65_535]  # at a chunk's first sample
    assert first_not_increasing(Window(t)) == 65_536
    t = np.arange(200_000) * 1e-3
    assert first_at_or_after(Window(t), 100.0) == 100_000
    assert first_at_or_after(t, 1e9) == len(t)
    assert not is_long(records.LONG_RECORD) and is_long(records.LONG_RECORD + 1)


@pytest.fixture
def long_runs(monkeypatch, tmp_path):
    """Runs of over 2,000 samples are long and viewed at 500 samples; the scratch files
    go to a folder of their own."""
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))

    def make_long() -> None:
        monkeypatch.setattr(records, "LONG_RECORD", 2000)
        monkeypatch.setattr(records, "VIEW_SAMPLES", 500)

    return make_long, scratch


LABS = {
    "step-p": (lambda opts: run_step_p(opts, K=16.2, step=0.15), {}),
    "step-p, rig prediction": (lambda opts: run_step_p(opts), {"predict_rig": True}),
    "tune-pd step": (lambda opts: run_tune_pd(opts), {}),
    "tune-pd sine": (lambda opts: run_tune_pd(opts, input_kind="sine"), {}),
    "lqr": (lambda opts: run_lqr(opts), {}),
    "place-poles": (lambda opts: run_place_poles(opts), {}),
    "observer": (lambda opts: run_observer(opts), {}),
    "swingup": (lambda opts: run_swingup(opts), {}),
}


@pytest.mark.parametrize("saved", [False, True], ids=["no-save", "out"])
@pytest.mark.parametrize("lab", list(LABS))
def test_a_long_run_measures_what_the_same_run_in_memory_measures(
    params, tmp_path, long_runs, lab, saved, same_metrics
):
    make_long, scratch = long_runs

    def run(name: str):
        where = {"out": tmp_path / f"{name}.h5"} if saved else {"no_save": True}
        procedure, more = LABS[lab]
        return procedure(RunOptions(params=params, seed=3, duration=8.0, **where, **more))

    whole = run("whole")
    assert (whole.predicted_rig is not None) == ("rig" in lab)
    make_long()
    long = run("long")
    assert long.status == whole.status == "complete"
    same_metrics(long.measured, whole.measured)
    for which in ("predicted_limited", "predicted_rig"):
        if getattr(whole, which) is not None:
            same_metrics(getattr(long, which), getattr(whole, which))
    # the command keeps the run at a bounded resolution, its first and last sample too
    t, t_whole = long.recording.signals["t"], whole.recording.signals["t"]
    assert len(t) <= 501 < len(t_whole) == 8000
    assert t[0] == t_whole[0] and t[-1] == t_whole[-1]
    assert list(scratch.iterdir()) == []  # no scratch file is left
    if saved:  # the file holds every sample, the prediction at the bounded resolution
        stored, before = read_run(long.run), read_run(whole.run)
        assert np.array_equal(stored.signals["x"], before.signals["x"])
        for group in ("predicted", "predicted_limited", "predicted_rig"):
            thin, full = getattr(stored, group), getattr(before, group)
            if not full:
                continue
            k = np.searchsorted(full["t"], thin["t"])
            assert np.array_equal(full["t"][k], thin["t"])
            assert len(k) <= 501 if len(full["t"]) > 501 else len(k) == len(full["t"])
            for name, values in full.items():
                assert np.allclose(thin[name], values[k], rtol=0, atol=1e-12), (group, name)
        with h5py.File(long.run) as f:  # as any HDF5 reader opens it
            assert f["signals/t"].shape == (8000,)
        view = read_view(long.run)  # what a figure of it reads (plot, report)
        assert len(view.signals["t"]) <= 501 and view.signals["t"][-1] == t_whole[-1]
        assert view.source is None  # the file is closed


@pytest.mark.parametrize("saved", [False, True], ids=["no-save", "out"])
def test_a_file_of_long_runs_is_analysed_a_run_at_a_time(
    params, tmp_path, long_runs, saved, same_metrics
):
    """freq-resp: a sine run per frequency in one file, each of them long."""
    make_long, scratch = long_runs

    def run(name: str):
        where = {"out": tmp_path / f"{name}.h5"} if saved else {"no_save": True}
        opts = RunOptions(params=params, seed=1, duration=8.0, **where)
        return run_freq_resp(opts, omegas=[2.0, 5.0])

    whole = run("whole")
    make_long()
    long = run("long")
    assert long.status == whole.status == "complete"
    same_metrics(long.measured, whole.measured)
    assert [len(r.signals["t"]) for r in whole.recording.runs] == [8000, 8000]
    assert all(len(r.signals["t"]) <= 501 for r in long.recording.runs)
    assert list(scratch.iterdir()) == []
    if saved:
        stored = read_run(long.run)
        assert [len(r.signals["x"]) for r in stored.runs] == [8000, 8000]
