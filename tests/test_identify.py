"""labcli identify: a secret rig recovered from its own runs, passed through CSV so that no
file carries the truth; what the runs cannot determine is said and left at the base."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import h5py
import pytest

from labcli.cli.main import main
from labcli.params import derived_rig_keys, load_params
from labcli.storage import read_run

#: the secret rig: gain +30 %, viscous damping -30 %, Coulomb friction +30 %, 3 ms delay
SECRET = {
    "actuator_gain": 1.375 * 1.3,
    "cart_viscous_damping": 2.0 * 0.7,
    "cart_coulomb_friction": 0.45 * 1.3,
    "cart_static_friction": 0.7,
    "actuation_delay": 0.003,
}


def _labcli(*args: str, cwd: Path) -> int:
    """Run labcli in-process in ``cwd``; its exit code."""
    import os

    here = os.getcwd()
    os.chdir(cwd)
    sys.argv = ["labcli", *args]
    try:
        main(list(args))
        return 0
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(here)


def _secret(folder: Path, noise: float = 0.0) -> Path:
    text = (Path(__file__).parent.parent / "data" / "params" / "ip02.toml").read_text()
    values = {**SECRET, "cart_noise_counts": noise}
    for key, value in values.items():
        text, n = re.subn(
            rf"^{key} = {{ value = [^,]+,", f"{key} = {{ value = {value!r},", text, flags=re.M
        )
        assert n == 1, key
    path = folder / f"secret-{noise:g}.toml"
    path.write_text(text)
    return path


def _through_csv(folder: Path, name: str, lab: str, flip: bool = False) -> str:
    """``name.h5`` exported to CSV and imported back (optionally with the voltage's sign
    flipped: a motor wired backwards): the run file then holds only signals."""
    where = f"{name}-{'flipped' if flip else 'plain'}-csv"
    assert _labcli("export", f"{name}.h5", "--csv", where, cwd=folder) == 0
    csv = folder / where / f"{name}.csv"
    if flip:
        lines = csv.read_text().splitlines()
        head = lines[0].split(",")
        col = head.index("u [V]")
        rows = [line.split(",") for line in lines[1:]]
        for row in rows:
            row[col] = repr(-float(row[col]))
        csv = folder / f"{name}-flipped.csv"
        csv.write_text("\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n")
    out = f"{csv.stem}-imported.h5"
    assert _labcli("import", str(csv), "--lab", lab, "--out", out, cwd=folder) == 0
    return out


RUNS = (
    ("k8", "step-p", ["--k", "8"]),
    ("k16", "step-p", ["--k", "16.2"]),
    ("k30", "step-p", ["--k", "30"]),
    ("neg", "step-p", ["--k", "20", "--step", "-0.1m"]),
    ("pd", "tune-pd", []),
    ("k25", "step-p", ["--k", "25"]),
)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """Runs of the secret rig (clean and with encoder noise), each through CSV."""
    folder = tmp_path_factory.mktemp("identify")
    made = {}
    for noise in (0.0, 3.0):
        secret = _secret(folder, noise)
        for name, lab, args in RUNS:
            stem = f"{name}-n{noise:g}"
            code = _labcli(
                lab, *args, "--params", str(secret), "--duration", "1.5s", "--seed", "3",
                "--out", f"{stem}.h5", "--json", cwd=folder,
            )  # fmt: skip
            assert code == 0
            made[(name, noise)] = _through_csv(folder, stem, lab)
    return folder, made


def _identify(folder: Path, *args: str, capsys) -> tuple[int, dict | None, str]:
    capsys.readouterr()
    code = _labcli("identify", *args, "--json", cwd=folder)
    cap = capsys.readouterr()
    return code, (json.loads(cap.out) if cap.out.strip() else None), cap.err


@pytest.mark.parametrize("noise, tol", [(0.0, 0.03), (3.0, 0.06)])
def test_identify_recovers_a_secret_rig_and_predicts_its_held_out_run(bench, capsys, noise, tol):
    """Gain, damping and Coulomb friction within 3 % (6 % with noise), the delay within a
    tick, the amplifier limit a K = 30 step reaches. The held-out K = 25 step replays far
    closer on the fitted file; and step-p run on the simulator with the fitted file gives
    the secret rig's rise time within 5 % and its overshoot within 1 point, where the
    base file misses both."""
    folder, made = bench
    fit = [made[(n, noise)] for n in ("k8", "k16", "k30", "neg", "pd")]
    code, doc, err = _identify(
        folder, *fit, "--validate", made[("k25", noise)], "--out", f"fit-{noise:g}.toml",
        capsys=capsys,
    )  # fmt: skip
    assert code == 0, err
    f = doc["fitted"]
    for key in ("actuator_gain", "cart_viscous_damping", "cart_coulomb_friction"):
        assert f[f"sim.{key}"]["identifiable"], f[f"sim.{key}"]
        assert f[f"sim.{key}"]["value"] == pytest.approx(SECRET[key], rel=tol), key
    assert abs(f["sim.actuation_delay"]["value"] - 3) <= 1
    # the delay is fitted in ticks and said in its own unit too (issue 39 point 6)
    delay = f["sim.actuation_delay"]
    assert delay["unit"] == "ticks" and f["sim.actuator_gain"]["unit"] == "V/V"
    assert delay["seconds"]["value"] == pytest.approx(delay["value"] / 1000.0)
    assert delay["seconds"]["base"] == pytest.approx(delay["base"] / 1000.0)
    assert f["sim.amplifier_limit"]["value"] == pytest.approx(5.0, rel=tol)
    assert f["rig.motor_sign"]["value"] == 1
    # no hanging pendulum: its keys are named and left at the base
    for key in ("plant.Lp", "sim.pivot_damping"):
        assert not f[key]["identifiable"] and f[key]["value"] == f[key]["base"]
        assert "no run with the pendulum hanging" in f[key]["why"]
    (v,) = doc["validation"]
    assert v["rms_fitted"] < v["rms_base"] / 5
    truth = read_run(folder / f"k25-n{noise:g}.h5").metrics
    predicted, rigs = {}, {}
    for name, params in (("fitted", f"fit-{noise:g}.toml"), ("base", "ip02")):
        capsys.readouterr()
        code = _labcli(
            "step-p", "--k", "25", "--duration", "1.5s", "--seed", "3", "--params", params,
            "--no-save", "--json", cwd=folder,
        )  # fmt: skip
        assert code == 0
        doc_run = json.loads(capsys.readouterr().out)
        predicted[name], rigs[name] = doc_run["measured"], doc_run["predicted_rig"]
    fitted, base = predicted["fitted"], predicted["base"]
    # the lab's own prediction on the fitted file (predicted_rig) says the same
    assert fitted["rise_time"] == pytest.approx(rigs["fitted"]["rise_time"], rel=0.02)
    assert fitted["rise_time"] == pytest.approx(truth["rise_time"], rel=0.05)
    assert abs(fitted["overshoot"] - truth["overshoot"]) < 1.0
    assert abs(base["rise_time"] / truth["rise_time"] - 1) > 0.05
    assert abs(base["overshoot"] - truth["overshoot"]) > 1.0
    written = load_params(folder / f"fit-{noise:g}.toml")
    assert written.sim.actuator_gain == pytest.approx(f["sim.actuator_gain"]["value"])
    # the track-safety stop's braking follows the fitted friction (issue 37 point 2)
    own = derived_rig_keys(written.plant, written.sim)
    for key in ("braking_time", "braking_friction", "coast_limit"):
        assert getattr(written.rig, key) == pytest.approx(own[key], rel=1e-9), key
    assert written.rig.braking_friction != pytest.approx(load_params().rig.braking_friction)
    # each fitted key's 95 % interval is written as its interval (the robust design's)
    low, high = written.intervals["sim.actuator_gain"]
    assert low <= written.sim.actuator_gain <= high
    assert (low, high) == pytest.approx(
        (f["sim.actuator_gain"]["low"], f["sim.actuator_gain"]["high"])
    )
    assert "sim.actuation_delay" not in written.intervals
    assert written.sim.actuation_delay == pytest.approx(f["sim.actuation_delay"]["value"] / 1000)
    text = (folder / f"fit-{noise:g}.toml").read_text()
    assert re.search(
        r'actuator_gain = .*source = "fitted by labcli identify on \d{4}-\d\d-\d\d', text
    )


def test_runs_that_never_reach_the_amplifier_limit_leave_it_at_the_base(bench, capsys):
    """Small steps only (at most 2.4 V asked): sim.amplifier_limit is not identifiable,
    said why, and kept; a reversed motor (the voltage's sign flipped in the CSV) comes back
    as rig.motor_sign = -1."""
    folder, _ = bench
    flipped = [_through_csv(folder, f"{n}-n0", "step-p", flip=True) for n in ("k8", "k16", "neg")]
    code, doc, err = _identify(folder, *flipped, capsys=capsys)
    assert code == 0, err
    f = doc["fitted"]
    assert f["rig.motor_sign"]["value"] == -1 and f["rig.motor_sign"]["identifiable"]
    lim = f["sim.amplifier_limit"]
    assert not lim["identifiable"] and lim["value"] == 5.0 and lim["low"] is None
    assert "no run drove the motor to the amplifier's limit" in lim["why"]
    assert f["sim.actuator_gain"]["value"] == pytest.approx(SECRET["actuator_gain"], rel=0.03)
    assert doc["held_out"] == [flipped[-1]]


def test_a_fit_that_predicts_worse_than_the_base_writes_nothing(bench, capsys, tmp_path):
    """Validated on a run of the book's rig, the secret rig's fit is worse: exit 1, and no
    params file unless --force."""
    folder, made = bench
    assert _labcli("step-p", "--duration", "2s", "--out", "book.h5", "--json", cwd=folder) == 0
    code, doc, err = _identify(
        folder, made[("k8", 0.0)], made[("k30", 0.0)], "--fit", "sim.actuator_gain",
        "--validate", "book.h5", "--out", "worse.toml", capsys=capsys,
    )  # fmt: skip
    assert code == 1 and doc["better"] is False
    assert err.strip().endswith("nothing written (--keep-worse writes it anyway)")
    assert not (folder / "worse.toml").exists()


def _h5_with(folder: Path, source: str, name: str, **attrs) -> str:
    import shutil

    shutil.copy(folder / source, folder / name)
    with h5py.File(folder / name, "r+") as f:
        for k, v in attrs.items():
            f.attrs[k] = v
    return name


@pytest.mark.parametrize(
    "case, message",
    [
        ("still", "the cart never moved"),
        ("lab", "is not a lab"),
        ("rates", "the runs were recorded at different rates (500 Hz, 1000 Hz)"),
        ("key", "--fit: 'sim.nope' is not a key identify fits"),
        ("undetermined", "--fit: plant.Lp cannot be determined from these runs"),
        ("exists", "--out: taken.toml exists; give another name, or --force to overwrite it"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(bench, capsys, case, message):
    folder, made = bench
    run = made[("k8", 0.0)]
    args: list[str] = [run, "--out", f"{case}.toml"]
    if case == "still":
        csv = folder / "still.csv"
        csv.write_text("t,x,u\n" + "".join(f"{k / 1000},0,0\n" for k in range(200)))
        assert (
            _labcli("import", "still.csv", "--lab", "step-p", "--out", "still.h5", cwd=folder) == 0
        )
        args = ["still.h5", "--out", f"{case}.toml"]
    elif case == "lab":
        args = [_h5_with(folder, run, "odd-lab.h5", lab="no-such-lab"), "--out", f"{case}.toml"]
    elif case == "rates":
        assert (
            _labcli(
                "step-p",
                "--rate",
                "500Hz",
                "--duration",
                "1s",
                "--out",
                "r500.h5",
                "--json",
                cwd=folder,
            )
            == 0
        )
        args = [run, "r500.h5", "--out", f"{case}.toml"]
    elif case == "key":
        args += ["--fit", "sim.nope"]
    elif case == "undetermined":
        args += ["--fit", "plant.Lp"]
    elif case == "exists":
        (folder / "taken.toml").write_text("keep me\n")
        args = [run, "--out", "taken.toml"]
    capsys.readouterr()
    code = _labcli("identify", *args, cwd=folder)
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and message in err, err
    if case == "exists":
        assert (folder / "taken.toml").read_text() == "keep me\n"
    else:
        assert not (folder / f"{case}.toml").exists()


def test_the_experiment_then_the_fit_recovers_every_key(tmp_path, capsys):
    """labcli identify --run --pendulum on a simulated secret rig (with a pendulum of
    0.36 m and more pivot damping), its stages through CSV, then labcli identify of
    them: every key within 3 %, the delay within a tick, the static friction from the
    ramps (1.5 s stages)."""
    secret = _secret(tmp_path)
    text = secret.read_text()
    for key, value in (("Lp", 0.36), ("pivot_damping", 0.0032)):
        text = re.sub(
            rf"^{key} = {{ value = [^,]+,", f"{key} = {{ value = {value!r},", text, flags=re.M
        )
    secret.write_text(text)
    code = _labcli(
        "identify", "--run", "--pendulum", "--params", str(secret), "--duration", "1.5s",
        "--out", "ident.h5", "--json", cwd=tmp_path,
    )  # fmt: skip
    assert code == 0
    run = read_run(tmp_path / "ident.h5")
    labels = [r.attrs["label"] for r in run.runs]
    assert labels[:2] == ["ramp +", "ramp -"] and labels[-1] == "free swing" and len(labels) == 10
    assert all(r.status == "complete" for r in run.runs)
    # through CSV, so that no file carries the truth (nor the stages' poses)
    assert _labcli("export", "ident.h5", "--csv", "stages", cwd=tmp_path) == 0
    stages = []
    for i in range(10):
        out = f"stage{i}.h5"
        csv = f"stages/ident-run{i:03d}.csv"
        assert _labcli("import", csv, "--lab", "identify", "--out", out, cwd=tmp_path) == 0
        stages.append(out)
    code, doc, err = _identify(tmp_path, *stages, "--out", "mine.toml", capsys=capsys)
    assert code == 0, err
    f = doc["fitted"]
    truth = {**{f"sim.{k}": v for k, v in SECRET.items()}, "plant.Lp": 0.36,
             "sim.pivot_damping": 0.0032, "sim.amplifier_limit": 5.0}  # fmt: skip
    for key, value in truth.items():
        assert f[key]["identifiable"], (key, f[key])
        if key == "sim.actuation_delay":
            assert abs(f[key]["value"] - 3) <= 1
        else:
            assert f[key]["value"] == pytest.approx(value, rel=0.03), key
    assert f["rig.motor_sign"]["value"] == 1
    assert doc["held_out"] == ["stage3.h5", "stage7.h5"]
    assert all(v["rms_fitted"] < v["rms_base"] / 5 for v in doc["validation"])


def _bad_copy(folder: Path, name: str, signal: str, change) -> str:
    """k8-n0.h5 with its ``signal`` replaced by ``change(signal)``."""
    import shutil

    shutil.copy(folder / "k8-n0.h5", folder / name)
    with h5py.File(folder / name, "r+") as f:
        data = f["signals"][signal][()]
        del f["signals"][signal]
        f["signals"][signal] = change(data)
    return name


_NOT_WITH_FORCE = (
    "which this command reads; labcli never writes over its own input, not even with "
    "--force: give another name"
)


@pytest.mark.parametrize(
    "case, args, message",
    [
        (
            "out over a run",
            ["k8-n0.h5", "k16-n0.h5", "--out", "k8-n0.h5", "--force"],
            f"--out: k8-n0.h5 is the input run, {_NOT_WITH_FORCE}",
        ),
        (
            "report over a run",
            ["k8-n0.h5", "k16-n0.h5", "--report", "k16-n0.h5", "--force"],
            f"--report: k16-n0.h5 is the input run, {_NOT_WITH_FORCE}",
        ),
        (
            "out over the held-out run",
            ["k8-n0.h5", "k16-n0.h5", "--validate", "k30-n0.h5", "--out", "k30-n0.h5", "--force"],
            f"--out: k30-n0.h5 is --validate, {_NOT_WITH_FORCE}",
        ),
        (
            "a link to a run",
            ["k8-n0.h5", "--out", "link.h5", "--force"],
            f"--out: link.h5 is the input run k8-n0.h5, {_NOT_WITH_FORCE}",
        ),
        (
            "./ spelling",
            ["k8-n0.h5", "--out", "./k8-n0.h5", "--force"],
            f"--out: k8-n0.h5 is the input run, {_NOT_WITH_FORCE}",
        ),
        (
            "out over --params",
            ["k8-n0.h5", "--params", "mine.toml", "--out", "mine.toml", "--force"],
            f"--out: mine.toml is --params, {_NOT_WITH_FORCE}",
        ),
        (
            "plot over --base",
            ["k8-n0.h5", "--base", "mine.toml", "--plot", "mine.toml", "--force"],
            f"--plot: mine.toml is --base, {_NOT_WITH_FORCE}",
        ),
        (
            "two outputs on one path",
            ["k8-n0.h5", "--out", "a.toml", "--report", "a.toml"],
            "--report: a.toml is also --out; each output needs a file of its own: give "
            "another name",
        ),
        (
            "a run given twice",
            ["k16-n0.h5", "k16-n0.h5"],
            "k16-n0.h5: this run file is given twice; give each run once (a held-out run, "
            "--validate, is not also fitted)",
        ),
        (
            "a fitted run held out too",
            ["k16-n0.h5", "k8-n0.h5", "--validate", "k16-n0.h5"],
            "k16-n0.h5: this run file is given twice",
        ),
        (
            "two rigs",
            ["k8-n0.h5", "k16-n3.h5"],
            "RUNS: k8-n0.h5 and k16-n3.h5 were recorded on different rigs (the simulator "
            "with other [plant] or [sim] values); identify fits one rig at a time: give "
            "runs of one rig",
        ),
        (
            "a held-out run of another rig",
            ["k8-n0.h5", "--validate", "k16-n3.h5"],
            "--validate: k8-n0.h5 and k16-n3.h5 were recorded on different rigs",
        ),
        (
            "a 303-character name",
            ["k8-n0.h5", "--out", "a" * 298 + ".toml"],
            "--out: the name aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa... is 303 bytes long; "
            "this file system takes names of at most 255 bytes: give a shorter name",
        ),
        (
            "NaN in u",
            ["k16-n0.h5", "nan-u.h5"],
            "nan-u.h5: u holds 1 value(s) that are not finite (NaN or inf), the first at "
            "sample 100; identify fits runs whose voltage and positions are numbers "
            "throughout",
        ),
        ("inf in u", ["inf-u.h5"], "inf-u.h5: u holds 1 value(s) that are not finite"),
        (
            "x shorter than t",
            ["short-x.h5"],
            "short-x.h5: /signals/x has 700 samples but the time axis t has 1500",
        ),
        (
            "x of int8",
            ["int8-x.h5"],
            "int8-x.h5: /signals/x holds int8 values of shape (1500,); a signal holds "
            "floating-point numbers, one row per sample",
        ),
        (
            "--keep-worse without --out",
            ["k8-n0.h5", "--keep-worse"],
            "--keep-worse says to write the fitted file: give --out FILE.toml",
        ),
    ],
)
def test_an_output_never_replaces_an_input_and_bad_runs_are_refused(
    bench, capsys, case, args, message
):
    """Issue 37 points 1 and 6: refused before any work, exit 2, one line, even with
    --force; every file in the folder is as it was and nothing is added."""
    import numpy as np

    folder, _ = bench
    if not (folder / "link.h5").exists():
        (folder / "link.h5").symlink_to("k8-n0.h5")
        (folder / "mine.toml").write_text((folder / "secret-0.toml").read_text())
        nan_at = np.arange(1500) == 100
        _bad_copy(folder, "nan-u.h5", "u", lambda u: np.where(nan_at, np.nan, u))
        _bad_copy(folder, "inf-u.h5", "u", lambda u: np.where(np.arange(1500) == 7, np.inf, u))
        _bad_copy(folder, "short-x.h5", "x", lambda x: x[:700])
        _bad_copy(folder, "int8-x.h5", "x", lambda x: (x * 1000).astype("i1"))
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    capsys.readouterr()
    code = _labcli("identify", *args, cwd=folder)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith(f"labcli: error: {message}"), err
    after = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    assert after == before


def test_force_replaces_a_file_and_only_keep_worse_writes_a_worse_fit(bench, capsys):
    """Issue 37 point 3: --force over an existing file does not consent to a fit worse
    than the base (exit 1, the file as it was); --keep-worse does."""
    folder, made = bench
    assert _labcli("step-p", "--duration", "2s", "--out", "book2.h5", cwd=folder) == 0
    (folder / "good.toml").write_text("# my rig\n")
    fit = [made[("k8", 0.0)], made[("k30", 0.0)], "--fit", "sim.actuator_gain"]
    fit += ["--validate", "book2.h5", "--out", "good.toml", "--force"]
    code, doc, err = _identify(folder, *fit, capsys=capsys)
    assert code == 1 and doc["verdict"] == "worse", err
    assert err.strip().endswith("nothing written (--keep-worse writes it anyway)")
    assert (folder / "good.toml").read_text() == "# my rig\n"
    code, doc, err = _identify(folder, *fit, "--keep-worse", capsys=capsys)
    assert code == 0 and doc["verdict"] == "worse", err
    gain = doc["fitted"]["sim.actuator_gain"]["value"]
    assert load_params(folder / "good.toml").sim.actuator_gain == pytest.approx(gain)


def test_a_fit_within_the_noise_of_the_base_is_a_tie_and_written():
    """Issue 37 point 4: the experiment's own file recorded on the base rig fitted back
    to it differs from the base by 1e-5 mm of RMS: a tie, written without consent."""
    from labcli.identification.procedure import Identification, Validation

    def result(base: float, fitted: float) -> Identification:
        v = Validation("ident.h5#3", "identify", base, fitted, {}, {}, {})
        params = load_params()
        return Identification(params, params, {}, [v], {}, ["ident.h5#3"], ["ident.h5#3"], 1.0)

    tie = result(6.5686e-6, 6.5704e-6)  # the issue's figures [m]
    assert tie.verdict == "tie" and tie.acceptable and not tie.better
    assert result(6.0e-3, 6.004e-3).verdict == "tie"  # within a thousandth of the base
    assert result(6.0e-3, 6.1e-3).verdict == "worse" and not result(6.0e-3, 6.1e-3).acceptable
    assert result(6.0e-3, 3.0e-3).verdict == "better"


def test_outputs_go_in_place_together_or_not_at_all(bench, capsys, monkeypatch):
    """Issue 37 point 5: the params file, its figure and its report are written together;
    when one of them cannot be written, none is left (nor a temporary file)."""
    import labcli.identification.page as page

    folder, made = bench
    fit = [made[("k8", 0.0)], made[("k16", 0.0)], "--fit", "sim.actuator_gain"]
    names = {"--out": "all.toml", "--plot": "all.png", "--report": "all.html"}
    args = [a for option, name in names.items() for a in (option, name)]
    real = page.report_html
    monkeypatch.setattr(page, "report_html", lambda *a: real(*a) + "\ud800")  # unwritable
    code, _, err = _identify(folder, *fit, *args, capsys=capsys)
    assert code == 1, err
    assert not any((folder / name).exists() for name in names.values())
    assert not [p for p in folder.iterdir() if p.name.startswith(".all")]
    monkeypatch.setattr(page, "report_html", real)
    code, doc, err = _identify(folder, *fit, *args, capsys=capsys)
    assert code == 0, err
    assert load_params(folder / "all.toml").sim.actuator_gain == pytest.approx(
        doc["fitted"]["sim.actuator_gain"]["value"]
    )
    assert (folder / "all.png").read_bytes()[:4] == b"\x89PNG"
    assert "<html" in (folder / "all.html").read_text()[:200].lower()


def test_a_fit_of_the_base_rigs_runs_is_no_worse_than_the_base(tmp_path, capsys):
    """Issue 39 point 6: runs recorded on the base rig itself fit back to it: the search
    (once trapped at an actuator gain of 3.97 against 1.375, or a damping of 29.9 N s/m
    that replayed a held-out run 105 mm off) ends no worse than the base on its own
    runs, and the held-out run replays as well as on the base (a tie, written)."""
    for k in ("8", "16.2"):
        assert (
            _labcli("step-p", "--k", k, "--duration", "2s", "--out", f"k{k}.h5", cwd=tmp_path) == 0
        )
    for runs in (["k8.h5"], ["k8.h5", "k16.2.h5"]):
        code, doc, err = _identify(tmp_path, *runs, "--out", f"fit{len(runs)}.toml", capsys=capsys)
        assert code == 0, err
        assert doc["verdict"] in ("tie", "better"), doc["validation"]
        (v,) = doc["validation"]
        assert v["rms_fitted"] <= v["rms_base"] * 1.001 + 1e-6
        f = doc["fitted"]
        assert f["sim.actuator_gain"]["value"] == pytest.approx(1.375, rel=0.03)
        assert f["sim.cart_viscous_damping"]["value"] == pytest.approx(2.0, rel=0.05)


def _drawn_rig(i: int, noise: float):
    """Rig ``i`` of the coverage test: gain, damping and friction drawn about the
    book's, a static friction above the Coulomb, a delay of 0 to 4 ticks."""
    import dataclasses

    import numpy as np

    base = load_params()
    rng = np.random.default_rng(100 + i)
    truth = {
        "actuator_gain": 1.375 * rng.uniform(0.8, 1.3),
        "cart_viscous_damping": 2.0 * rng.uniform(0.7, 1.3),
        "cart_coulomb_friction": 0.45 * rng.uniform(0.7, 1.3),
    }
    static = truth["cart_coulomb_friction"] * rng.uniform(1.0, 1.4)
    sim = dataclasses.replace(
        base.sim,
        **truth,
        cart_static_friction=static,
        cart_noise_counts=noise,
        actuation_delay=0.001 * int(rng.integers(0, 5)),
    )
    return base, base.refitted(sim=sim), truth


@pytest.mark.parametrize("noise, rigs", [(3.0, 30), (0.0, 8)])
def test_the_95_percent_intervals_hold_the_true_rig(tmp_path, noise, rigs):
    """Issue 39 point 6: over simulated rigs (three step-p runs each, one held out), the
    95 % intervals identify gives for the gain, the damping and the Coulomb friction
    hold the true value at least 90 % of the time: with 3 counts of encoder noise, and
    with none, where the encoder's quantisation alone once made intervals a
    hundredth as wide as the error (an actuator gain [1.600022, 1.600026] about 1.6)."""
    import labcli
    from labcli.identification.procedure import identify

    held, total, widths = 0, 0, []
    for i in range(rigs):
        base, rig, truth = _drawn_rig(i, noise)
        runs = []
        for k in (8, 16.2, 30):
            path = tmp_path / f"r{i}-k{k}.h5"
            labcli.run_lab("step-p", params=rig, K=k, duration=1.0, seed=i, out=path)
            runs.append(path)
        fit = identify(runs, base=base, seed=i)
        for name, value in truth.items():
            key = fit.keys[f"sim.{name}"]
            assert key.identifiable, (i, name, key.why)
            total += 1
            held += key.low <= value <= key.high
            widths.append((key.high - key.low) / value)
    print(f"coverage {held} of {total}, widest {max(widths):.3%}")
    assert held / total >= 0.9, f"{held} of {total}"
    # and no wider than a rig needs: each interval within a few per cent of its value
    assert max(widths) < 0.05


def test_a_static_friction_no_run_sees_is_the_fitted_coulomb_and_sources_are_kept(tmp_path):
    """Issue 39 point 6: a rig of 0.2 N Coulomb friction whose runs never stick is
    written with its static friction at the fitted Coulomb's (not the base's 0.45 N),
    so a 1 cm step that moves the rig 4.9 mm moves the fitted file's cart the same; at
    the base's static friction it would not move. Issue 41 point 2: each key the fit
    left alone keeps its file's source, and a fitted key's names its runs once."""
    import dataclasses

    import labcli
    from labcli.identification.procedure import identify

    base = load_params()
    rig = base.refitted(
        sim=dataclasses.replace(base.sim, cart_static_friction=0.2, cart_coulomb_friction=0.2)
    )
    runs = []
    for k in (8, 16.2, 30):
        runs.append(tmp_path / f"k{k}.h5")
        labcli.run_lab("step-p", params=rig, K=k, duration=1.0, out=runs[-1])
    fit = identify(runs, base=base)
    static = fit.keys["sim.cart_static_friction"]
    assert not static.identifiable and static.why.endswith("set to the fitted Coulomb friction")
    coulomb = fit.keys["sim.cart_coulomb_friction"].value
    assert coulomb == pytest.approx(0.2, rel=0.01)
    assert static.value == fit.params.sim.cart_static_friction == coulomb
    written = tmp_path / "fit.toml"
    written.write_text(fit.toml(fit.sources()))
    held = fit.params.refitted(sim=dataclasses.replace(fit.params.sim, cart_static_friction=0.45))
    moved = {}
    for name, params in (("rig", rig), ("fitted", str(written)), ("held", held)):
        doc = labcli.run_lab("step-p", params=params, K=16.2, step=0.01, duration=1.0, save=False)
        moved[name] = doc["measured"]["final_value"]
    assert moved["rig"] == pytest.approx(0.0049, abs=2e-4)
    assert moved["fitted"] == pytest.approx(moved["rig"], abs=2e-4)
    assert moved["held"] == 0.0
    text = written.read_text()
    assert 'M = { value = 0.94, unit = "kg", source = "LABBOOK 1: cart mass with motor" }' in text
    (gain,) = [line for line in text.splitlines() if line.startswith("actuator_gain =")]
    assert gain.count("k8.h5") == 1 and "k16.2.h5" in gain
    (line,) = [line for line in text.splitlines() if line.startswith("cart_static_friction =")]
    assert "set by labcli identify" in line and "set to the fitted Coulomb friction" in line
