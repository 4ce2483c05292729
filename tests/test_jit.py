"""Compiled or interpreted (labcli.jit): the same numbers either way, and the choice made
by the work: a short run interprets, a long one or a paced one compiles."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from labcli import jit
from labcli.experiment import RunOptions
from labcli.labs.lqr import run_lqr
from labcli.labs.step_p import run_step_p
from labcli.labs.swingup import run_swingup
from labcli.labs.tune_pd import run_tune_pd


def _signals(result):
    return result.recording.signals


def _each_way(monkeypatch, run):
    """``run()`` with every kernel interpreted, then with every kernel compiled."""
    out = []
    for how in ("interpreted", "compiled"):
        monkeypatch.setenv("LABCLI_JIT", how)
        assert jit.compiled() is (how == "compiled")
        out.append(run())
    return out


LABS = {
    # a P loop (the block loop, cart only)
    "step-p": lambda p: run_step_p(RunOptions(params=p, no_save=True), K=29.3),
    # a lead controller (the block loop's filter state)
    "tune-pd": lambda p: run_tune_pd(RunOptions(params=p, no_save=True)),
    # the pendulum, an observer and the supervisor (the block loop, sin and cos)
    "lqr": lambda p: run_lqr(RunOptions(params=p, no_save=True)),
    # a controller in Python: the Python loop calling the integrator on its own
    # long enough to catch (at about 6 s): the plan, the LQR and the mode switch
    "swingup": lambda p: run_swingup(RunOptions(params=p, no_save=True, duration=8.0)),
}


@pytest.mark.parametrize("lab", list(LABS))
def test_a_lab_run_interpreted_is_the_run_compiled_bit_for_bit(params, monkeypatch, lab):
    interpreted, compiled = _each_way(monkeypatch, lambda: LABS[lab](params))
    a, b = _signals(interpreted), _signals(compiled)
    assert a.keys() == b.keys()
    assert len(a["x"]) > 1000
    for key in a:
        if key != "compute_time":
            assert np.array_equal(a[key], b[key], equal_nan=True), key
    assert interpreted.measured == compiled.measured
    assert interpreted.predicted == compiled.predicted


def test_a_paced_run_interpreted_is_the_run_compiled(params, monkeypatch):
    """The Python loop, tick by tick (the rig's loop, here a simulator paced in real
    time): the interpreted tick and integrator give the compiled ones' samples."""
    from labcli.backends.sim import SimBackend, Start
    from labcli.labs.kit.pendulum import controller as observer_controller
    from labcli.labs.kit.pendulum import poles_from
    from labcli.runner import MemorySink, RunSpec, run_loop
    from labcli.signals import Step
    from labcli.state_feedback import design_place

    K, _ = design_place(
        params.plant, poles_from("-1.9+10j,-1.9-10j,-1.6+1.3j,-1.6-1.3j", (), "--poles")
    )
    p_obs = poles_from("-10+15j,-10-15j,-12+17j,-12-17j", (), "--observer-poles")

    def run():
        backend = SimBackend(params, start=Start(pendulum="upright", theta=0.03), seeds=[2])
        backend.realtime = True
        sink = MemorySink()
        spec = RunSpec(rate=1000.0, duration=0.3, balancing=True)
        ctl = observer_controller(params.plant, K, "observer", p_obs)
        run_loop(backend, ctl, Step(0.1, start=0.1).values, spec, params.rig, sink)
        return sink.signals(0)

    a, b = _each_way(monkeypatch, run)
    assert len(a["x"]) == 300
    for key in a:
        if key != "compute_time":
            assert np.array_equal(a[key], b[key], equal_nan=True), key


def test_work_is_compiled_when_interpreting_it_would_outlast_loading_numba(monkeypatch):
    monkeypatch.setenv("LABCLI_JIT", "auto")
    monkeypatch.setattr(jit, "_on", False)
    assert not jit.use_for(0.5 * jit.LOAD_COST)
    assert not jit.compiled()
    assert jit.use_for(2 * jit.LOAD_COST)
    # once on, it stays on: the kernels are loaded, short work is compiled too
    assert jit.use_for(0.0) and jit.compiled()
    monkeypatch.setenv("LABCLI_JIT", "interpreted")
    assert not jit.use_for(100.0) and not jit.compiled() and not jit.start()


PROBE = (
    "import atexit, sys\n"
    "atexit.register(lambda: sys.stderr.write('numba loaded: %s\\n' % ('numba' in sys.modules)))\n"
    "from labcli.cli.main import main\n"
    "main(sys.argv[1:])\n"
)


def _numba_loaded(args: list[str], env: dict[str, str] | None = None) -> bool:
    import os

    done = subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        capture_output=True,
        text=True,
        env={**os.environ, "LABCLI_JIT": "auto", **(env or {})},
        check=True,
    )
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith("numba loaded: "), done.stderr
    return line == "numba loaded: True"


def test_a_short_lab_never_loads_numba_and_a_long_batch_does():
    # a 3 s run of one rig and its prediction: about 0.2 s interpreted
    assert not _numba_loaded(["step-p", "--no-save", "--json"])
    # 60 perturbed swing-ups of 2 s: 120 000 rig-ticks, 2 s saved by compiling
    assert _numba_loaded(
        ["swingup", "--no-save", "--json", "--monte-carlo", "60", "--duration", "2s"]
    )
    # the user's word goes
    assert _numba_loaded(["step-p", "--no-save", "--json"], {"LABCLI_JIT": "compiled"})


def test_the_kernel_cache_is_a_folder_per_version_of_every_kernel_source(tmp_path, monkeypatch):
    """numba checks only the compiled function's own file; the integrator has model.py
    compiled in. A change to any kernel source must give the kernels a new cache."""
    import shutil
    from pathlib import Path

    import numba

    import labcli

    package = Path(labcli.__file__).parent
    copy = tmp_path / "labcli"
    for name in jit.KERNEL_SOURCES:
        (copy / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(package / name, copy / name)
    same = jit.source_digest(copy, numba.__version__)
    assert same == jit.source_digest(package, numba.__version__)
    model = copy / "model.py"
    model.write_text(model.read_text().replace("0.75", "0.7500001", 1))
    assert jit.source_digest(copy, numba.__version__) != same
    assert jit.source_digest(package, "0.0.1") != same
    # where numba keeps them, after compiling is on
    monkeypatch.setenv("LABCLI_JIT", "compiled")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(jit, "_on", False)
    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)
    assert jit.start()
    assert numba.config.CACHE_DIR == str(tmp_path / "cache" / same)


def test_a_kernel_outside_the_listed_sources_is_refused():
    from labcli import analysis

    with pytest.raises(ValueError, match="analysis.py compiles a kernel and is not in"):
        jit.njit(analysis.savgol)


def test_an_unknown_mode_is_one_line_and_exit_2(cli, monkeypatch):
    monkeypatch.setenv("LABCLI_JIT", "compile")
    r = cli("step-p", "--no-save")
    assert r.code == 2
    assert r.err == (
        "labcli: error: LABCLI_JIT='compile' is not a mode: use auto, compiled or interpreted\n"
    )


def test_the_first_compile_on_a_machine_is_announced_once(tmp_path, monkeypatch):
    from labcli import jit

    said = []
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "fresh"))
    monkeypatch.setattr(jit, "_on", False)
    monkeypatch.setattr(jit, "announce", said.append)
    monkeypatch.delenv("LABCLI_JIT", raising=False)
    import numba

    before = numba.config.CACHE_DIR
    try:
        assert jit.start() and jit.start()
    finally:
        numba.config.CACHE_DIR = before
    assert len(said) == 1 and said[0].startswith("compiling the simulator's and the loop's")
    # a machine whose cache holds the kernels already is told nothing
    said.clear()
    cached = jit.cache_dir(numba.__version__)
    cached.mkdir(parents=True)
    (cached / "kernel.nbi").write_bytes(b"")
    monkeypatch.setattr(jit, "_on", False)
    try:
        assert jit.start()
    finally:
        numba.config.CACHE_DIR = before
    assert said == []
