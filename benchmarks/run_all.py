"""labcli's performance figures, each beside the obvious python-control way of doing the
same work, in the same process and on the same inputs, with the answers checked.

    python benchmarks/run_all.py            # every figure (a few minutes)
    python benchmarks/run_all.py --quick    # skip the memory runs (an hour's run), shorter
                                            # hardware-loop runs (10 s and 5 s)

Prints one block per figure with the measured value, its target, and the ratio against
python-control where there is one. Timings are medians of repeated runs.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
LABCLI = str(BIN / "labcli")


def median_time(fn, repeat: int = 5) -> float:
    """Median wall time of ``fn()`` over ``repeat`` calls [s]."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def line(name: str, value: str, target: str, ok: bool | None = None) -> None:
    mark = "" if ok is None else ("  met" if ok else "  NOT MET")
    print(f"  {name:58s} {value:>14s}   target {target}{mark}")


def bench_sweep() -> None:
    """401 PD designs with full step metrics: labcli's batch against step_response+step_info."""
    import control

    from labcli.design import pd_loop, step_sweep
    from labcli.params import load_params

    plant = load_params().plant
    kd = np.round(np.arange(2.0, 6.0 + 1e-9, 0.01), 6)
    step_sweep(pd_loop(plant, kd[:3], 12.0, 200.0), 0.15)  # warm imports

    def ours():
        return step_sweep(pd_loop(plant, kd, 12.0, 200.0), 0.15)

    t = np.arange(0, 2.0 + 1e-9, 1e-3)

    def theirs():
        out = []
        for k in kd:
            loop = pd_loop(plant, k, 12.0, 200.0)
            sys_ = control.ss(loop.A[0], loop.B[0], loop.C[0, :1], loop.D[0, :1, None])
            y = control.step_response(sys_, t).outputs * 0.15
            out.append(control.step_info(y, t, yfinal=0.15))
        return out

    t_ours = median_time(ours, 5)
    t_theirs = median_time(theirs, 1)
    a, b = ours(), theirs()
    d_tr = max(abs(a["rise_time"][i] - b[i]["RiseTime"]) for i in range(len(kd)))
    d_os = max(abs(a["overshoot"][i] - b[i]["Overshoot"]) for i in range(len(kd)))
    print("model sweep: tune-pd Kd 2.00..6.00 step 0.01 (401 designs), full step metrics")
    line(
        "labcli (exact ZOH + vectorised filtering)",
        f"{t_ours * 1e3:.1f} ms",
        "<= 200 ms",
        t_ours <= 0.2,
    )
    line("python-control step_response + step_info, 2 s at 1 ms", f"{t_theirs * 1e3:.0f} ms", "-")
    line("ratio", f"{t_theirs / t_ours:.0f}x", ">= 40x", t_theirs / t_ours >= 40)
    line(
        "agreement: max |tr| difference (one sample = 1 ms)",
        f"{d_tr * 1e3:.3f} ms",
        "<= 1 ms",
        d_tr <= 1e-3,
    )
    line("agreement: max |overshoot| difference", f"{d_os:.4f} %", "<= 0.05 %", d_os <= 0.05)


def _lqr_rig(params, n: int = 1, seeds=None):
    from labcli.backends.sim import SimBackend, Start
    from labcli.labs.kit import pendulum
    from labcli.labs.lqr import weights_from
    from labcli.state_feedback import design_lqr

    K, _ = design_lqr(params.plant, weights_from({}))
    poles = pendulum.poles_from(None, ["-10+15j", "-10-15j", "-12+17j", "-12-17j"], "x")
    ctl = pendulum.controller(params.plant, K, "observer", poles)
    backend = SimBackend(params, n=n, start=Start(pendulum="upright", theta=0.05), seeds=seeds)
    return backend, ctl, K


LOAD_PROBE = """
import resource, sys, time
def rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
import labcli.runner, labcli.backends.sim
base, start = rss(), time.perf_counter()
from labcli import jit
jit.start()
from labcli.backends.sim_fast import block_loop
block_loop()
print(time.perf_counter() - start, rss() - base)
"""


def _tick_cost(how: str, law: bool, ticks: int = 3000) -> float:
    """Seconds per tick of one simulated rig at full speed, every kernel ``how``
    (compiled or interpreted): an LQR on an observer (a linear law: the block loop), or a
    controller in Python (the Python loop, the integrator a kernel)."""
    from labcli.controllers import ZeroController
    from labcli.params import load_params
    from labcli.runner import MemorySink, RunSpec, run_loop

    class PythonZero(ZeroController):  # its own step: it runs in Python
        def step(self, meas, ref):
            return np.zeros(1)

    keep = os.environ.get("LABCLI_JIT")
    os.environ["LABCLI_JIT"] = how
    params = load_params()
    spec = RunSpec(rate=1000.0, duration=ticks / 1000.0, balancing=law)

    def run():
        backend, ctl, _ = _lqr_rig(params)
        if not law:
            ctl = PythonZero()
        run_loop(backend, ctl, lambda t: 0.0, spec, params.rig, MemorySink())

    try:
        run()
        return median_time(run, 3) / ticks
    finally:
        os.environ["LABCLI_JIT"] = keep or "auto"


def bench_tiers() -> None:
    """What labcli.jit weighs: loading numba's kernels against what compiling saves."""
    from labcli import jit

    loads = []
    for _ in range(3):
        out = subprocess.run(
            [sys.executable, "-c", LOAD_PROBE], capture_output=True, text=True, check=True
        )
        loads.append([float(v) for v in out.stdout.split()])
    load, memory = statistics.median(v[0] for v in loads), statistics.median(v[1] for v in loads)
    print("compiled or interpreted (labcli.jit): what loading numba costs, what it saves")
    line("import numba, load the cached kernels (fresh process)", f"{load:.2f} s", "-")
    line("  its peak resident memory", f"{memory:.0f} MB", "-")
    line("  labcli.jit.LOAD_COST", f"{jit.LOAD_COST:.2f} s", "-")
    for law, name, const in (
        (True, "a linear law (LQR + observer)", "RIG_TICK"),
        (False, "a law in Python", "INTEGRATOR_TICK"),
    ):
        slow, fast = _tick_cost("interpreted", law), _tick_cost("compiled", law)
        line(f"one rig-tick, {name}, interpreted", f"{slow * 1e6:.1f} us", "-")
        line(f"one rig-tick, {name}, compiled", f"{fast * 1e6:.1f} us", "-")
        line("  saved by compiling", f"{(slow - fast) * 1e6:.1f} us", "-")
        line(f"  labcli.jit.{const}", f"{getattr(jit, const) * 1e6:.1f} us", "-")
        line("  break-even: rig-ticks worth loading numba", f"{load / (slow - fast):.0f}", "-")


def bench_simulation() -> None:
    """One 10 s run at 1 kHz (LQR, observer, realism); 1000 as one batch; python-control."""
    import control

    from labcli.model import derivatives
    from labcli.params import load_params
    from labcli.runner import MemorySink, RunSpec, run_loop

    os.environ["LABCLI_JIT"] = "compiled"  # the compiled figures (numba loaded once)
    params = load_params()
    spec = RunSpec(rate=1000.0, duration=10.0, balancing=True)

    def one():
        backend, ctl, _ = _lqr_rig(params)
        return run_loop(backend, ctl, lambda t: 0.0, spec, params.rig, MemorySink())

    one()
    t_one = median_time(one, 5)

    def one_python():  # the same run by the Python loop, the tick compiled (as on the rig)
        from labcli.backends.sim import SimBackend

        keep = SimBackend.runs_blocks
        SimBackend.runs_blocks = property(lambda self: False)
        try:
            return one()
        finally:
            SimBackend.runs_blocks = keep

    t_python = median_time(one_python, 3)
    os.environ["LABCLI_JIT"] = "interpreted"
    t_interpreted = median_time(one, 3)
    os.environ["LABCLI_JIT"] = "compiled"

    def batch():
        backend, ctl, _ = _lqr_rig(params, n=1000, seeds=list(range(1000)))
        return run_loop(backend, ctl, lambda t: 0.0, spec, params.rig, None)

    t_batch = median_time(batch, 1)

    # python-control: the same plant (the model's nonlinear equations) and LQR, continuous
    ideal = load_params(HERE.parent / "data" / "params" / "ip02-ideal.toml")
    _, _, K = _lqr_rig(ideal)
    plant = ideal.plant

    def rhs(t, x, u, p):
        return derivatives(np.asarray(x), -(K @ np.asarray(x))[0], plant)

    sys_ = control.nlsys(rhs, None, inputs=0, outputs=4, states=4, name="ip02")
    tt = np.arange(0, 10.0, 1e-3)
    x0 = [0.0, 0.0, 0.05, 0.0]

    def theirs():
        return control.input_output_response(sys_, tt, 0, x0)

    t_theirs = median_time(theirs, 3)
    # agreement on the ideal rig: labcli's discrete loop (observer) against the continuous one
    backend, ctl, _ = _lqr_rig(ideal)
    sink = MemorySink()
    run_loop(backend, ctl, lambda t: 0.0, spec, ideal.rig, sink)
    ours_x = sink.signals(0)["theta"]
    theirs_x = theirs().states[2]
    diff = float(np.abs(ours_x - theirs_x).max())
    print("closed-loop simulation: 10 s at 1 kHz, LQR on an observer, default realism")
    line(
        "labcli, one run (N = 1, the compiled loop)",
        f"{t_one * 1e3:.1f} ms",
        "<= 60 ms",
        t_one <= 0.06,
    )
    line("labcli, one run (N = 1, the Python loop, compiled tick)", f"{t_python * 1e3:.0f} ms", "-")
    line("labcli, one run (N = 1, interpreted)", f"{t_interpreted * 1e3:.0f} ms", "-")
    line("labcli, 1000 runs as one batch (total)", f"{t_batch:.2f} s", "<= 5 s", t_batch <= 5)
    line("labcli, per run in the batch", f"{t_batch / 1000 * 1e3:.2f} ms", "-")
    line("python-control input_output_response, one run (ideal)", f"{t_theirs * 1e3:.0f} ms", "-")
    ratio = t_theirs / (t_batch / 1000)
    line("ratio per run (batch against python-control)", f"{ratio:.0f}x", ">= 30x", ratio >= 30)
    one_ratio = t_theirs / t_one
    line("ratio (N = 1 against python-control)", f"{one_ratio:.1f}x", ">= 2x", one_ratio >= 2)
    # the loops differ on purpose (labcli's is sampled at 1 kHz and its observer starts
    # from the first measurement with zero velocities): allow 10 % of the 0.05 rad start
    line(
        "agreement on the ideal rig: max |theta| difference",
        f"{diff * 1e3:.2f} mrad",
        "<= 5 mrad",
        diff <= 5e-3,
    )


def _wall(
    cmd: list[str], cwd: str | None = None, repeat: int = 3, env: dict | None = None
) -> float:
    def run():
        subprocess.run(cmd, cwd=cwd, check=False, capture_output=True, env=_env(env))

    run()
    return median_time(run, repeat)


def _first_line(cmd: list[str], cwd: str) -> float:
    """Seconds from starting ``cmd`` on a pseudo-terminal to its first visible output;
    the command is then stopped (Ctrl-C)."""
    import pty
    import select
    import signal

    master, slave = pty.openpty()
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, cwd=cwd)
    os.close(slave)
    first = float("nan")
    while proc.poll() is None:
        if select.select([master], [], [], 5)[0] and os.read(master, 4096).strip():
            first = time.perf_counter() - start
            break
    proc.send_signal(signal.SIGINT)
    proc.wait()
    os.close(master)
    return first


def bench_commands() -> None:
    """End-to-end commands as a user types them."""
    work = tempfile.mkdtemp()
    firsts = sorted(_first_line([LABCLI, "lqr", "--realtime", "--no-save"], work) for _ in range(5))
    t_help = _wall([LABCLI, "--help"], work, 5)
    t_search = _wall(
        [
            LABCLI,
            "tune-pd",
            "--search",
            "--tr-max",
            "0.2s",
            "--os-max",
            "5%",
            "--zero",
            "12",
            "--no-run",
        ],
        work,
    )
    t_lqr = _wall([LABCLI, "lqr", "--q1", "10", "--no-save"], work)
    t_mc = _wall([LABCLI, "swingup", "--monte-carlo", "50", "--no-save"], work, 1)
    t_step = _wall([LABCLI, "step-p", "--no-save"], work, 5)
    rss_step = _peak_rss([LABCLI, "step-p", "--no-save"])
    compiled = {"LABCLI_JIT": "compiled"}
    t_step_c = _wall([LABCLI, "step-p", "--no-save"], work, 5, compiled)
    rss_step_c = _peak_rss([LABCLI, "step-p", "--no-save"], compiled)
    t_norun = _wall([LABCLI, "step-p", "--no-run"], work, 5)
    t_pp = _wall([LABCLI, "place-poles", "--no-run"], work, 5)
    print("commands, end to end (wall time, median)")
    line("labcli --help", f"{t_help * 1e3:.0f} ms", "<= 250 ms", t_help <= 0.25)
    first = firsts[len(firsts) // 2]
    line(
        "labcli lqr --realtime: first output at a terminal",
        f"{first:.2f} s",
        "<= 0.3 s",
        first <= 0.3,
    )
    line("labcli step-p --no-save (design + 3 s run)", f"{t_step:.2f} s", "<= 0.8 s", t_step <= 0.8)
    line(
        "labcli step-p --no-save, peak resident memory",
        f"{rss_step:.0f} MB",
        "<= 150 MB",
        rss_step <= 150,
    )
    line("  the same, LABCLI_JIT=compiled (as before: numba loaded)", f"{t_step_c:.2f} s", "-")
    line("  the same, LABCLI_JIT=compiled, peak resident memory", f"{rss_step_c:.0f} MB", "-")
    line("labcli step-p --no-run", f"{t_norun:.2f} s", "-")
    line("labcli place-poles --no-run", f"{t_pp:.2f} s", "-")
    line(
        "labcli tune-pd --search ... --no-run (401 designs)",
        f"{t_search:.2f} s",
        "<= 1.5 s",
        t_search <= 1.5,
    )
    line("labcli lqr --q1 10 --no-save (design + 10 s run)", f"{t_lqr:.2f} s", "<= 3 s", t_lqr <= 3)
    line("labcli swingup --monte-carlo 50 (20 s runs)", f"{t_mc:.2f} s", "<= 10 s", t_mc <= 10)
    shutil.rmtree(work, ignore_errors=True)


def bench_reanalysis() -> None:
    """1000 saved 10 s runs at 1 kHz, labcli analyze --jobs 2."""
    work = Path(tempfile.mkdtemp())
    subprocess.run(
        [LABCLI, "step-p", "--duration", "10s", "--out", str(work / "seed.h5")],
        check=True,
        capture_output=True,
    )
    folder = work / "runs"
    folder.mkdir()
    for i in range(1000):
        shutil.copy(work / "seed.h5", folder / f"run{i:04d}.h5")
    t = _wall(
        [LABCLI, "analyze", str(folder), "--jobs", "2", "--csv", str(work / "a.csv")], repeat=3
    )
    print("reanalysis: 1000 saved 10 s runs at 1 kHz (step-p), labcli analyze --jobs 2")
    line("labcli analyze --jobs 2", f"{t:.2f} s", "<= 5 s", t <= 5)
    shutil.rmtree(work, ignore_errors=True)


def _env(extra: dict | None) -> dict:
    """The environment of a command: this one's, labcli choosing its own tier
    (labcli.jit), and ``extra``."""
    return {**os.environ, "LABCLI_JIT": "auto", **(extra or {})}


def _peak_rss(cmd: list[str], env: dict | None = None) -> float:
    probe = (
        "import resource, subprocess, sys; subprocess.run(sys.argv[1:], "
        "capture_output=True); print(resource.getrusage(resource.RUSAGE_CHILDREN)"
        ".ru_maxrss)"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe, *cmd], capture_output=True, text=True, env=_env(env)
    )
    return float(out.stdout.strip()) / 1024.0  # MB (Linux reports kB)


def bench_swingup_robustness() -> None:
    """Swing-up Monte Carlo success (not a timing: how often the swing-up catches and
    balances on scattered virtual rigs): the ideal rig, +/-10 % on seeds 0-3, +/-20 % and
    +/-30 % on seeds 0-9 (issue 26 asks 45 of 50 at 30 % on seeds 0 and 4), 50 rigs each,
    with the widest cart excursion."""
    from labcli.experiment import RunOptions
    from labcli.labs.swingup import run_swingup
    from labcli.params import load_params

    params = load_params()
    print("swing-up Monte Carlo, 50 perturbed noisy rigs per seed: runs that caught and balanced")
    cases = [(0.0, 0, 50), *((0.1, s, 49) for s in range(4))]
    cases += [*((0.2, s, 48) for s in range(10)), *((0.3, s, 45) for s in range(10))]
    limit = params.rig.track_limit
    for spread, seed, target in cases:
        r = run_swingup(
            RunOptions(params=params, no_save=True, seed=seed), monte_carlo=50, perturb=spread
        )
        ok = r.measured["successes"]
        x_max = r.measured.get("x_extreme") or 0.0
        failures = "; ".join(f"{n} {t}" for t, n in (r.measured["failures"] or {}).items())
        line(
            f"--perturb {spread:.0%} --seed {seed} (|x| <= {x_max:.3f} m)",
            f"{ok}/50",
            f">= {target}/50, |x| <= {limit:g} m",
            ok >= target and x_max <= limit,
        )
        if failures:
            print(f"      failed: {failures}")


def bench_hardware(quick: bool) -> None:
    """The hardware loop on the stand-in board at 1 and 2 kHz (bench_hardware_loop.py)."""
    sys.path.insert(0, str(HERE))
    import bench_hardware_loop as hw

    seconds = 10.0 if quick else 60.0
    hw.report(hw.run(1000.0, seconds, 0.1), line)
    hw.report(hw.run(2000.0, seconds / 2, 0.1), line)


def bench_report() -> None:
    """labcli report of 60 and of 300 distinct runs of the seven labs (copies made
    distinct, so that each figure is drawn): cold (an empty figure cache) and cached
    (the report made again); and the 60 the way it was made before (one process, every
    figure drawn)."""
    import h5py

    work = Path(tempfile.mkdtemp())
    labs = [
        ["calibrate-encoder", "--yes"],
        ["step-p"],
        ["tune-pd"],
        ["place-poles"],
        ["observer"],
        ["lqr"],
        ["swingup"],
    ]
    seeds = []
    for i, args in enumerate(labs):
        out = work / f"seed{i}.h5"
        subprocess.run([LABCLI, *args, "--out", str(out)], cwd=work, capture_output=True)
        seeds.append(out)

    def folder_of(count: int) -> Path:
        folder = work / f"runs{count}"
        folder.mkdir()
        for k in range(count):
            target = folder / f"run{k:03d}.h5"
            shutil.copy(seeds[k % len(seeds)], target)
            with h5py.File(target, "a") as f:  # a different file: its figure is drawn anew
                f.attrs["bench_copy"] = k
        return folder

    def report(folder: Path, cache: Path, extra=()):
        start = time.perf_counter()
        subprocess.run(
            [LABCLI, "report", str(folder), "-o", str(work / "r.html"), "--force", *extra],
            env={**os.environ, "LABCLI_CACHE": str(cache)},
            capture_output=True,
            check=True,
        )
        return time.perf_counter() - start

    print("report: distinct runs of the seven labs (2 processes)")
    for count in (60, 300):
        folder = folder_of(count)
        if count == 60:
            t_one = report(folder, work / "none", ["--jobs", "1", "--no-cache"])
            line("60 runs, one process (--jobs 1 --no-cache)", f"{t_one:.1f} s", "-")
        cold = report(folder, work / f"cache{count}")
        cached = report(folder, work / f"cache{count}")
        target = "<= 6 s" if count == 60 else "-"
        line(f"{count} runs cold (every figure drawn)", f"{cold:.1f} s", target,
             cold <= 6.0 if count == 60 else None)  # fmt: skip
        line(f"{count} runs cached (the report made again)", f"{cached:.1f} s", "-")
        if count == 60:
            line("ratio, cold against one process", f"{t_one / cold:.1f}x", "-")
    shutil.rmtree(work, ignore_errors=True)


def bench_memory() -> None:
    """Peak memory of an hour's simulator run against a 10 s one (issue 27: within 60 MB;
    the run on disk, analysed a chunk at a time, its predictions at a bounded
    resolution: labcli.records), and of the largest Monte Carlo (within 2 GB)."""
    work = tempfile.mkdtemp()
    print("memory: peak RSS on the simulator")
    for how in (["--no-save"], ["--out", f"{work}/r.h5"]):
        short = _peak_rss([LABCLI, "step-p", "--duration", "10s", *how])
        Path(f"{work}/r.h5").unlink(missing_ok=True)
        long = _peak_rss([LABCLI, "step-p", "--duration", "3600s", *how])
        Path(f"{work}/r.h5").unlink(missing_ok=True)
        line(f"step-p 10 s, {how[0]}", f"{short:.0f} MB", "-")
        line(f"step-p 3600 s, {how[0]}", f"{long:.0f} MB", "-")
        line("growth", f"{long - short:.0f} MB", "<= 60 MB", long - short <= 60)
    for lab in ("tune-pd", "lqr", "place-poles", "observer"):  # the other labs of a long run
        short = _peak_rss([LABCLI, lab, "--duration", "10s", "--no-save"])
        long = _peak_rss([LABCLI, lab, "--duration", "3600s", "--no-save"])
        line(f"{lab} 3600 s against 10 s, --no-save", f"{long:.0f} / {short:.0f} MB", "-")
        line("growth", f"{long - short:.0f} MB", "<= 60 MB", long - short <= 60)
    # the swing-up runs in Python (a mode supervisor): an hour of it takes about 6 minutes
    short = _peak_rss([LABCLI, "swingup", "--duration", "60s", "--no-save"])
    long = _peak_rss([LABCLI, "swingup", "--duration", "3600s", "--no-save"])
    line("swingup 3600 s against 60 s, --no-save", f"{long:.0f} / {short:.0f} MB", "-")
    line("growth", f"{long - short:.0f} MB", "<= 60 MB", long - short <= 60)
    mc = _peak_rss([LABCLI, "swingup", "--monte-carlo", "2000", "--no-save"])
    line("swingup --monte-carlo 2000 (batches of 100)", f"{mc:.0f} MB", "<= 2048 MB", mc <= 2048)
    shutil.rmtree(work, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="skip the 10-minute memory run")
    parser.add_argument(
        "--only",
        metavar="NAME",
        help="run one benchmark: tiers, sweep, simulation, hardware, commands, reanalysis, "
        "report, swingup or memory (e.g. --only swingup)",
    )
    args = parser.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}; "
        f"{time.strftime('%Y-%m-%d')}\n"
    )
    benches = {
        "tiers": bench_tiers,
        "sweep": bench_sweep,
        "simulation": bench_simulation,
        "hardware": lambda: bench_hardware(args.quick),
        "commands": bench_commands,
        "reanalysis": bench_reanalysis,
        "report": bench_report,
        "swingup": bench_swingup_robustness,
    }
    if args.only == "memory":
        bench_memory()
        return
    if args.only is not None:
        if args.only not in benches:
            parser.error(f"--only: no benchmark {args.only!r}; use one of {', '.join(benches)}")
        benches = {args.only: benches[args.only]}
    for bench in benches.values():
        bench()
        print()
    if not args.quick and args.only is None:
        bench_memory()


if __name__ == "__main__":
    main()
