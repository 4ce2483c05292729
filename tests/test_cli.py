"""The CLI as a user meets it: outputs, JSON keys, exit codes and one-line errors."""

import json
import re
import subprocess

import pytest
from conftest import IDEAL

STEP_KEYS = {
    "rise_time",
    "settling_time",
    "overshoot",
    "peak",
    "peak_time",
    "final_value",
    "steady_state_error",
    "undershoot",
    "settling_min",
    "settling_max",
    "settled",
}


def test_step_p_no_run_json_reports_the_lab_book_prediction(cli):
    r = cli("step-p", "--k", "16.2", "--step", "0.15m", "--no-run", "--json")
    assert r.code == 0 and r.err == ""
    doc = r.json
    assert {"lab", "design", "predicted", "measured", "run", "status", "reason"} <= set(doc)
    assert doc["lab"] == "step-p" and doc["measured"] is None and doc["run"] is None
    assert set(doc["predicted"]) == STEP_KEYS
    assert doc["predicted"]["rise_time"] == pytest.approx(0.4195, abs=0.002)
    assert doc["predicted"]["overshoot"] == pytest.approx(4.44, abs=0.02)
    assert doc["status"] == "complete" and doc["reason"] is None


def test_step_p_runs_saves_and_prints_a_table(cli, tmp_path):
    r = cli("step-p", "--k", "16.2", "--step", "15cm", "--duration", "2s")
    assert r.code == 0
    assert "rise time" in r.out and "predicted (model)" in r.out and "measured (sim)" in r.out
    saved = list((tmp_path / "runs").glob("*-step-p.h5"))
    assert len(saved) == 1 and f"run saved to runs/{saved[0].name}" in r.out
    shown = cli("show", str(saved[0]))
    assert shown.code == 0 and "complete" in shown.out and "rise_time" in shown.out


def test_json_run_names_its_file(cli, tmp_path):
    r = cli("step-p", "--json", "--out", "a/b.h5", "--duration", "1s")
    doc = r.json
    assert r.code == 0 and doc["run"] == "a/b.h5" and (tmp_path / "a" / "b.h5").exists()
    assert set(doc["measured"]) == STEP_KEYS


def test_plot_option_writes_a_figure(cli, tmp_path):
    r = cli("step-p", "--duration", "1s", "--plot", "fig.png")
    assert r.code == 0 and (tmp_path / "fig.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--step", "0.5furlong"], "Invalid value for '--step': '0.5furlong' is not a length"),
        (
            ["--step", "1m"],
            "--step: a reference of 1 m would take the cart past the software "
            "track limit of 0.37 m",
        ),
        (["--k", "-3"], "--k: the gain must be positive (V/m), got -3"),
        (["--k", "abc"], "Invalid value for '--k': 'abc' is not a number"),
        (["--rate", "0"], "--rate: the loop rate lies in [10 Hz, 20 kHz] (e.g. 1kHz), got 0 Hz"),
        (["--duration", "-1s"], "--duration: the run time lies in (0, 3600] s (e.g. 3s), got -1 s"),
        (["--params", "nope.toml"], "params file nope.toml does not exist"),
        (["--backend", "matlab"], "Invalid value for '--backend'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(cli, args, message):
    r = cli("step-p", *args)
    assert r.code == 2, r.err
    assert r.out == ""
    assert r.err.count("\n") == 1 and message in r.err and "Traceback" not in r.err


def test_params_file_with_unknown_key(cli, tmp_path):
    from labcli.resources import params_path

    (tmp_path / "bad.toml").write_text(params_path().read_text() + "\n[extra]\nx = 1\n")
    r = cli("step-p", "--params", "bad.toml")
    assert (
        r.code == 2
        and r.err == "labcli: error: bad.toml: unknown table [extra] (known: plant, rig, sim)\n"
    )
    (tmp_path / "bad2.toml").write_text(
        params_path().read_text().replace("[rig]\n", "[rig]\nspeed = 2\n")
    )
    r = cli("step-p", "--params", "bad2.toml")
    assert r.code == 2 and "bad2.toml: unknown key rig.speed" in r.err


def test_show_refuses_files_that_are_not_runs(cli, tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    r = cli("show", "notes.txt")
    assert (
        r.code == 2 and r.err == "labcli: error: notes.txt: not an HDF5 file, so not a labcli run\n"
    )
    cli("step-p", "--out", "good.h5", "--duration", "2s")
    data = (tmp_path / "good.h5").read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 3])
    r = cli("show", "cut.h5")
    assert r.code == 2 and r.err.count("\n") == 1
    assert r.err.startswith("labcli: error: cut.h5: ") and "Traceback" not in r.err


def test_version_and_help(cli):
    r = cli("--version")
    assert r.code == 0 and r.out.startswith("labcli ")
    r = cli("step-p", "--help")
    assert r.code == 0 and "--no-run" in r.out and "--backend" in r.out


def test_help_is_fast_and_does_not_import_heavy_libraries(labcli_exe):
    probe = (
        "import sys, runpy; sys.argv=['labcli','--help']\n"
        "from labcli.cli.main import build_app; build_app()\n"
        "print(sorted(m for m in ('numpy','scipy','control','matplotlib','h5py') "
        "if m in sys.modules))"
    )
    import sys

    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
    # how fast it is (about 0.15 s here) is a figure of benchmarks/run_all.py, not a test


def test_the_in_process_cli_leaves_no_signal_handler_behind(cli):
    """A command run from Python (the tests' fixture) puts the caller's SIGTERM and
    SIGHUP handlers back: only SIGKILL stopped pytest otherwise."""
    import signal

    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    assert cli("step-p", "--no-run").code == 0
    assert cli("step-p", "--k", "-1", "--no-run").code == 2
    assert {s: signal.getsignal(s) for s in before} == before


def test_json_is_the_only_thing_on_stdout_for_an_aborted_run(cli, tmp_path):
    text = IDEAL.read_text().replace("value = 0.37, unit", "value = 0.05, unit")
    (tmp_path / "short.toml").write_text(text)
    r = cli("step-p", "--params", "short.toml", "--step", "5cm", "--k", "60", "--json")
    doc = json.loads(r.out)
    assert r.code == 1 and doc["status"] == "aborted"
    assert "software track limit" in doc["reason"] and doc["run"]


def test_step_p_search_finds_16_2(cli):
    r = cli(
        "step-p",
        "--search",
        "--os-max",
        "4.5%",
        "--tr-max",
        "0.5s",
        "--step",
        "1m",
        "--no-run",
        "--json",
    )
    assert r.code == 0 and r.json["design"]["K"] == 16.2


def test_step_p_search_with_no_feasible_gain(cli):
    r = cli(
        "step-p",
        "--search",
        "--os-max",
        "5%",
        "--tr-max",
        "0.2s",
        "--k-range",
        "1:100:1",
        "--no-run",
        "--json",
    )
    d = r.json["design"]
    assert r.code == 0 and d["K"] is None and d["feasible"] is False
    assert d["bounds"]["rise_time"][0] == 39
    assert d["zeta_min"] == pytest.approx(0.6901, abs=1e-3)
    assert d["omega_n_min"] == pytest.approx(10.484, abs=1e-3)
    plain = cli("step-p", "--search", "--os-max", "5%", "--tr-max", "0.2s", "--k-range", "1:100:1")
    assert plain.code == 0 and "no proportional gain on the grid meets both" in plain.out


def test_step_p_sweep_json_and_rlocus(cli, tmp_path):
    r = cli("step-p", "--sweep", "10,20,30,40,50", "--json", "--rlocus", "rl.png")
    sweep = r.json["sweep"]
    assert r.code == 0 and [e["K"] for e in sweep] == [10, 20, 30, 40, 50]
    assert all(e["measured"] is None for e in sweep)
    assert (tmp_path / "rl.png").stat().st_size > 10_000


def test_tune_pd_prediction_and_search(cli):
    r = cli("tune-pd", "--kd", "5.62", "--zero", "12", "--no-run", "--json")
    assert r.json["predicted"]["rise_time"] == pytest.approx(0.1415, abs=0.002)
    assert r.json["predicted"]["overshoot"] == pytest.approx(5.31, abs=0.05)
    r = cli(
        "tune-pd", "--search", "--tr-max", "0.2s", "--os-max", "5%", "--zero", "12,15,25", "--json"
    )
    assert r.code == 0 and set(r.json["design"]["kd_range"]) == {"12", "15", "25"}


def test_calibrate_encoder_json(cli, tmp_path):
    r = cli("calibrate-encoder", "--length", "11in", "--json", "--save-params", "rig.toml")
    m = r.json["measured"]
    assert r.code == 0 and {
        "counts_per_m",
        "counts_per_cm",
        "counts_per_rev",
        "error_percent",
        "trials",
    } <= set(m)
    assert len(m["trials"]) == 2 and (tmp_path / "rig.toml").exists()
    again = cli("step-p", "--params", "rig.toml", "--no-run")
    assert again.code == 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["calibrate-encoder", "--length", "11xyz"], "Invalid value for '--length': '11xyz'"),
        (["calibrate-encoder", "--length", "0in"], "--length: the distance moved must be positive"),
        (["calibrate-encoder", "--trials", "0"], "--trials: from 1 to 100 trials, got 0"),
        (["step-p", "--search", "--k-range", "5:1:0.1"], "'5:1:0.1': the start must not exceed"),
        (["tune-pd", "--zero", "-3"], "--zero: the zero a (at s = -a) must be positive"),
        (["tune-pd", "--pole", "0"], "--pole: the filtering pole p must be positive"),
        (["tune-pd", "--input", "square"], "Invalid value for '--input': 'square' is not one of"),
        (
            ["tune-pd", "--input", "pulse", "--duty", "150%"],
            "--duty: the duty cycle lies strictly between 0 and 100 %, got 150 %",
        ),
        (["step-p", "--search", "--os-max", "5"], "'5' is ambiguous: write 5% for a percentage"),
    ],
)
def test_lab_3_and_4_bad_input_is_one_line_and_exit_2(cli, args, message):
    r = cli(*args)
    assert r.code == 2, (r.out, r.err)
    assert r.err.count("\n") == 1 and message in r.err and "Traceback" not in r.err


def test_place_poles_no_run_json(cli):
    r = cli("place-poles", "--no-run", "--json")
    d = r.json["design"]
    assert r.code == 0 and d["K"] == pytest.approx(
        [-12.9796, -14.7230, -47.8456, -6.5363], abs=0.002
    )
    assert all(len(p) == 2 for p in d["open_loop_poles"] + d["closed_loop_poles"])
    r = cli("place-poles", "--poles=-3,-3,-3,-3", "--no-run", "--json")
    assert r.code == 0  # repeated poles work for Ackermann


def test_observer_and_lqr_json(cli):
    r = cli("observer", "--no-run", "--json")
    assert r.json["design"]["ctrb_rank"] == 4 and r.json["design"]["obsv_rank"] == 4
    assert r.json["predicted"]["convergence_time"] < 1
    r = cli("lqr", "--q1", "1", "--q3", "1", "--r", "1", "--no-run", "--json")
    assert {"x_max", "theta_max", "u_max"} <= set(r.json["predicted"])
    assert len(r.json["design"]["closed_loop_poles"]) == 4


def test_place_poles_sine_json_lists_frequency_response(cli):
    r = cli("place-poles", "--ref", "sine", "--omega", "2,5", "--json", "--no-save")
    fr = r.json["measured"]["frequency_response"]
    assert r.code == 0 and [f["omega"] for f in fr] == [2.0, 5.0]
    assert set(r.json["predicted"]["frequency_response"][0]) >= {"omega", "gain", "phase_deg"}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["place-poles", "--poles=-1+2j,-1+2j,-3,-4"], "has no conjugate"),
        (["place-poles", "--poles=-1,-2,-3"], "3 poles given, the model has 4 states; give 4"),
        (["place-poles", "--poles=1,-2,-3,-4"], "pass --allow-unstable"),
        (["place-poles", "--poles=-1,-2,abc,-4"], "'abc' is not a complex number"),
        (
            ["place-poles", "--ref", "sine", "--omega", "0"],
            "--omega: a frequency lies in (0, 314.2] rad/s (the loop samples it 20 times a period"
            " at 1000 Hz), got 0 rad/s",
        ),
        (["observer", "--poles=-1,-2,-3"], "3 poles given"),
        (["lqr", "--q1", "-1"], "--q1: a state weight must be zero or positive, got -1"),
        (["lqr", "--r", "0"], "--r: the input weight must be positive, got 0"),
    ],
)
def test_lab_6_bad_input_is_one_line_and_exit_2(cli, args, message):
    r = cli(*args)
    assert r.code == 2, (r.out, r.err)
    assert r.err.count("\n") == 1 and message in r.err and "Traceback" not in r.err


def test_swingup_course_law_aborts_in_one_line_with_json(cli):
    r = cli("swingup", "--law", "course", "--params", str(IDEAL), "--json")
    doc = json.loads(r.out)
    assert r.code == 1 and doc["status"] == "aborted"
    assert "end stop" in doc["reason"] and doc["run"]
    plain = cli("swingup", "--law", "course", "--params", str(IDEAL), "--no-save")
    assert plain.code == 1 and plain.err.count("\n") == 1
    assert plain.err.startswith("run aborted: cart stopped short of the end stop")


def test_swingup_no_run_shows_the_filter(cli):
    r = cli("swingup", "--no-run", "--json")
    assert r.code == 0 and r.json["design"]["velocity_filter"]["c"] == pytest.approx(
        0.01605, abs=1e-5
    )


def test_shipped_parameters_by_name_from_any_folder(cli, tmp_path):
    r = cli("params", "list")
    assert r.code == 0 and "ideal" in r.out and "ip02" in r.out
    r = cli("step-p", "--params", "ideal", "--no-run", "--json")
    assert r.code == 0 and r.json["status"] == "complete"
    r = cli("params", "copy", "ip02", "mine.toml")
    assert r.code == 0 and (tmp_path / "mine.toml").read_text().startswith("# Quanser IP02")
    r = cli("params", "copy", "ip02", "mine.toml")
    assert r.code == 2 and "mine.toml exists" in r.err
    r = cli("params", "show", "nope")
    assert r.code == 2 and r.err.startswith("labcli: error: 'nope' is not a shipped parameter")
    r = cli("step-p", "--params", "nope", "--no-run")
    assert r.code == 2 and "params file nope does not exist" in r.err


def test_plain_labcli_prints_the_help(cli):
    r = cli()
    assert r.code == 0 and "Usage: labcli" in r.out and r.err == ""


def _commands() -> list[list[str]]:
    from labcli.labs.registry import all_labs

    labs = [[lab.name] for lab in all_labs()]
    saved = [["analyze"], ["runs"], ["plot"], ["export"], ["import"], ["report"], ["show"]]
    return [[], *labs, *saved, ["params", "copy"], ["hardware", "check"]]


@pytest.mark.parametrize("command", _commands(), ids=lambda c: " ".join(c) or "labcli")
def test_help_shows_defaults_in_one_style_and_no_type_metavars(cli, command, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    r = cli(*command, "--help")
    assert r.code == 0, r.err
    for noise in ("[default:", "<bool>", "<int", "<float>", "<text>"):
        assert noise not in r.out, noise


def test_duration_defaults_come_from_each_lab_sheet(cli, monkeypatch):
    from labcli.labs.registry import all_labs
    from labcli.sheets import load_sheet

    monkeypatch.setenv("COLUMNS", "200")
    for lab in all_labs():
        d = load_sheet(lab.name).get("defaults", {})
        if "duration" not in d:
            continue
        r = cli(lab.name, "--help")
        flat = " ".join(r.out.split())
        assert f"Length of the run (e.g. 3s, 500ms). (default: {d['duration']:g}s)" in flat


_OPTION_LINE = re.compile(r"^\s+(?:-\w, )?(--[a-z0-9-]+)(?: ([A-Z][^ ]*))?(?:\s|$)")


def _shown_defaults(help_text: str) -> list[tuple[str, str]]:
    """(option, default as shown) of each option with a value and a one-word default."""
    entries: list[list[str]] = []
    for line in help_text.splitlines():
        m = _OPTION_LINE.match(line)
        if m:
            entries.append([m.group(1), m.group(2) or "", line])
        elif entries:
            entries[-1][2] += " " + line.strip()
    out = []
    for option, metavar, text in entries:
        found = re.search(r"\(default: ([^ ()]+)\)", " ".join(text.split()))
        if metavar and found:
            out.append((option, found.group(1)))
    return out


@pytest.mark.parametrize("lab", ["step-p", "tune-pd", "place-poles", "lqr", "swingup"])
def test_a_default_as_shown_is_accepted_when_typed(cli, lab, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    r = cli(lab, "--help")
    typed = [
        (option, value)
        for option, value in _shown_defaults(r.out)
        if option not in ("--out", "--params", "--backend", "--board", "--board-id")
    ]
    assert {"--rate", "--max-lag", "--seed"} <= {o for o, _ in typed}, typed
    for option, value in typed:
        run = cli(lab, option, value, "--no-run", "--json")
        assert run.code == 0, (option, value, run.err)
