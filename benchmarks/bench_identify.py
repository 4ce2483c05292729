"""labcli identify: the fit of 10 runs of 5 s, a refit of two keys, and a 50-replicate
bootstrap, against the obvious way (one scipy.integrate.solve_ivp per run and parameter
set) on the same runs.

The runs are made on the simulator with a secret rig (gain +30 %, viscous damping -30 %,
Coulomb friction +30 %, static friction 0.7 N, 3 ms delay); the figures printed are the
seconds, the number of candidate rigs replayed, and the error of each fitted key. The
obvious way's cost is measured on a few evaluations and scaled to the same number of
evaluations (running it whole would take hours).

    .venv/bin/python benchmarks/bench_identify.py [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from labcli.identification.fit import Replayer
from labcli.identification.procedure import identify
from labcli.params import load_params

TRUTH = {
    "sim.actuator_gain": 1.375 * 1.3,
    "sim.cart_viscous_damping": 1.4,
    "sim.cart_coulomb_friction": 0.585,
    "sim.actuation_delay": 3,
    "sim.amplifier_limit": 5.0,
}


def secret():
    p = load_params()
    return p.replace(
        sim=dataclasses.replace(
            p.sim,
            actuator_gain=TRUTH["sim.actuator_gain"],
            cart_viscous_damping=TRUTH["sim.cart_viscous_damping"],
            cart_coulomb_friction=TRUTH["sim.cart_coulomb_friction"],
            cart_static_friction=0.7,
            actuation_delay=0.003,
        )
    )


def make_runs(folder: Path, count: int, seconds: float) -> list[Path]:
    """``count`` closed-loop steps of the secret rig, of several gains, sizes and signs
    (made by the CLI, as a student would)."""
    from labcli.cli.main import main as labcli
    from labcli.params import dump_params

    rig = folder / "secret.toml"
    rig.write_text(dump_params(secret()))
    gains = [8, 12, 16.2, 20, 25, 30, 35, 10, 18, 28, 22]
    paths = []
    for i in range(count):
        path = folder / f"run{i}.h5"
        step = "0.15m" if i % 2 == 0 else "-0.1m"
        args = [
            "step-p", "--k", str(gains[i % len(gains)]), "--step", step, "--params", str(rig),
            "--duration", f"{seconds:g}s", "--seed", str(i), "--out", str(path), "--json",
        ]  # fmt: skip
        try:
            labcli(args)
        except SystemExit as exc:
            assert not exc.code, exc.code
        paths.append(path)
    return paths


def solve_ivp_cost(params, record) -> float:
    """One candidate scored the obvious way: solve_ivp over the run, the recorded voltage
    interpolated as a zero-order hold (no stick-slip logic beyond a smooth tanh)."""
    from scipy.integrate import solve_ivp

    plant, sim = params.plant, params.sim
    u = np.minimum(
        np.maximum(record.u * sim.actuator_gain, -sim.amplifier_limit), sim.amplifier_limit
    )
    dt = 1.0 / record.rate
    mass = plant.M + plant.rotor_mass

    def f(t, s):
        V = u[min(int(t / dt), len(u) - 1)]
        force = (
            plant.force_per_volt * V - (plant.back_emf_damping + sim.cart_viscous_damping) * s[1]
        )
        force -= sim.cart_coulomb_friction * np.tanh(s[1] / 1e-3)
        return [s[1], force / mass]

    t = np.arange(len(u)) * dt
    sol = solve_ivp(f, (0, t[-1]), [0.0, 0.0], t_eval=t, max_step=dt)
    return float(np.mean((sol.y[0] - record.x) ** 2))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip the bootstrap")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):
            paths = make_runs(folder, 11, 5.0)
        print(f"made 11 runs of 5 s on the secret rig in {time.perf_counter() - t0:.1f} s")
        fit, held = paths[:10], paths[10:]
        t0 = time.perf_counter()
        full = identify(fit, validate=held, jobs=2)
        t_full = time.perf_counter() - t0
        print(f"\nfit of 10 runs of 5 s (auto keys): {t_full:.1f} s (target 60 s)")
        for k, f in full.keys.items():
            if k in TRUTH and f.identifiable:
                err = (f.value - TRUTH[k]) / TRUTH[k] * 100
                print(f"  {k:27s} {f.value:8.4g}  truth {TRUTH[k]:8.4g}  error {err:+.2f} %")
            elif not f.identifiable:
                print(f"  {k:27s} kept at {f.value:.4g}: {f.why}")
        t0 = time.perf_counter()
        identify(fit, validate=held, fit=["sim.actuator_gain", "sim.cart_viscous_damping"], jobs=2)
        t_two = time.perf_counter() - t0
        print(f"\nrefit of two keys: {t_two:.1f} s (target 10 s)")
        if not args.quick:
            t0 = time.perf_counter()
            boot = identify(fit, validate=held, bootstrap_count=50, jobs=2)
            t_boot = time.perf_counter() - t0
            print(f"\n--bootstrap 50: {t_boot:.1f} s (target 300 s)")
            for k in TRUTH:
                f = boot.keys[k]
                if f.identifiable and f.low is not None:
                    print(f"  {k:27s} [{f.low:.4g}, {f.high:.4g}]  truth {TRUTH[k]:.4g}")
        # the obvious way, per candidate: one solve_ivp per run
        from labcli.identification.records import load_records

        records = load_records(fit)
        base = secret()
        t0 = time.perf_counter()
        for rec in records[:2]:
            solve_ivp_cost(base, rec)
        per_candidate = (time.perf_counter() - t0) / 2 * len(records)
        replayer = Replayer(base, records, jobs=2)
        t0 = time.perf_counter()
        replayer.cost({}, 90)
        ours = (time.perf_counter() - t0) / 90
        print(
            f"\none candidate scored on the 10 runs: solve_ivp {per_candidate * 1000:.0f} ms, "
            f"the batch replay {ours * 1000:.2f} ms ({per_candidate / ours:.0f}x)"
        )
        evals = full.evaluations  # the candidates the auto fit's searches replayed
        print(
            f"the auto fit's {evals} candidates the obvious way: about "
            f"{evals * per_candidate / 60:.0f} min, against {t_full:.0f} s"
        )


if __name__ == "__main__":
    main()
