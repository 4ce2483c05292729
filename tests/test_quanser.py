"""The Quanser HIL backend, proven against the stand-in ``quanser.hardware`` in
tests/quanser_standin (the real SDK is not available to the tests)."""

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import IDEAL, run_in_pty

from labcli.backends.quanser import QuanserBackend
from labcli.controllers import ProportionalController
from labcli.errors import LabcliError
from labcli.resources import params_path
from labcli.runner import RunSpec, run_loop, tick_statistics
from labcli.storage import RunPlan, RunWriter, read_run

STANDIN = Path(__file__).resolve().parent / "quanser_standin"
#: a scripted run on the board of a cart its test put where it wants it
ON_BOARD = ("--backend", "quanser", "--yes", "--no-centre")
#: the bring-up check, scripted, without its closing 10 s timing test (tested on its own)
CHECK = ("hardware", "check", "--timing", "0s", "--yes")


@pytest.fixture
def standin(monkeypatch, tmp_path):
    """Put the stand-in on the path; return a function that configures it."""
    monkeypatch.syspath_prepend(str(STANDIN))
    for name in [m for m in sys.modules if m == "quanser" or m.startswith("quanser.")]:
        monkeypatch.delitem(sys.modules, name)
    log = tmp_path / "hil.json"

    def configure(**cfg):
        cfg.setdefault("log", str(log))
        monkeypatch.setenv("QUANSER_STANDIN", json.dumps(cfg))
        return log

    configure()
    return configure


def _log(path):
    return json.loads(Path(path).read_text())


def _board_runs():
    """Every lab of the registry, by its short run and by each of its runs that store
    several runs in one file (the sheet's ``quick`` and ``multi``)."""
    from labcli.labs.registry import all_labs

    cases = []
    for lab in all_labs():
        cases.append(pytest.param(lab.pose, [lab.name, *lab.quick], id=lab.name))
        for i, options in enumerate(lab.multi):
            cases.append(pytest.param(lab.pose, [lab.name, *options], id=f"{lab.name}-multi{i}"))
    return cases


@pytest.mark.slow
@pytest.mark.parametrize(("pose", "args"), _board_runs())
def test_every_lab_runs_on_the_standin_and_writes_the_same_kind_of_file(
    cli, standin, tmp_path, pose, args, request
):
    log = standin(
        pose=pose,
        hand={"channel": "cart", "distance": 0.2794} if args[0] == "calibrate-encoder" else None,
    )
    # a loose lag limit: this is about the board's rules, not this machine's scheduler
    r = cli(*args, *ON_BOARD, "--json", "--out", "hw.h5", "--max-lag", "200ms")
    assert r.code == 0, (r.err, r.out and (r.json["reason"], r.json.get("timing")))
    doc = r.json
    assert doc["status"] == "complete" and doc["run"] == "hw.h5"
    assert {"compute_p50", "compute_p99", "compute_max", "late_ticks", "missed_samples"} <= set(
        doc["timing"]
    )
    assert doc["timing"]["missed_samples"] == 0
    run = read_run(tmp_path / "hw.h5")
    assert run.attrs["backend"] == "quanser" and run.status == "complete"
    first = run.runs[0] if run.runs else run
    assert {"t", "x", "theta", "u", "u_cmd", "ref", "counts", "compute_time"} <= set(first.signals)
    if "-multi" in request.node.callspec.id:
        # every run of the file was made on the board, and the board's notes of each run
        # merged into one: counts added, the largest lag the largest, one watchdog set-up
        assert len(run.runs) >= 2 and all(sub.status == "complete" for sub in run.runs)
        assert all("compute_time" in sub.signals for sub in run.runs)
        assert isinstance(doc["timing"]["watchdog"], dict)
    report = _log(log)
    assert report["violations"] == [] and report["zeroed"] and report["last_volts"] == 0.0
    assert report["reloads"] > 0
    # every output of the Q4 returns to 0 V (tristate) on expiry, set before the watchdog
    assert report["analog_expiration"] == {str(c): 0.0 for c in range(4)}
    assert set(report["digital_expiration"]) == {str(c) for c in range(16)}
    calls = report["calls"]
    assert calls.index("watchdog_set_analog_expiration_state") < calls.index("watchdog_start")
    assert calls.index("watchdog_start") < calls.index("task_start")  # just before the reads
    assert calls[-4:] == ["task_stop", "task_delete", "watchdog_stop", "watchdog_clear"]
    # the largest lag is this shared machine's longest pause (40-60 ms have been seen),
    # well inside the 200 ms allowed here; the lag rule itself is tested below
    assert doc["timing"]["max_lag"] < 0.15


@pytest.mark.parametrize("pause", [0.2, 0.3])
def test_a_stalled_loop_lets_the_watchdog_expire_and_says_it_fell_behind(
    cli, standin, tmp_path, pause
):
    """Issue 40 point 2: the program held up 200 or 300 ms (past the 100 ms watchdog):
    the board's watchdog puts 0 V on the motor, and the run says why: it fell behind,
    the board is not to blame."""
    log = standin(stall_at=300, stall_seconds=pause)
    r = cli(
        "step-p",
        *ON_BOARD,
        "--json",
        "--out",
        "w.h5",
        "--duration",
        "2s",
        "--max-lag",
        "1s",
    )
    doc = r.json
    assert r.code == 1 and doc["status"] == "aborted"
    assert re.fullmatch(
        r"fell behind: no fresh sample for \d+ ms at t = 0\.30\d s \(the loop was held up "
        r"longer than the 100 ms watchdog allows\): the board's watchdog put 0 V on the motor",
        doc["reason"],
    ), doc["reason"]
    gap = int(re.search(r"for (\d+) ms", doc["reason"]).group(1))
    assert pause * 1000 - 5 <= gap < pause * 1000 + 50
    run = read_run(tmp_path / "w.h5")
    assert run.status == "aborted" and run.reason == doc["reason"]
    assert 290 < len(run.signals["t"]) < 320
    report = _log(log)
    assert report["expired"] and report["last_volts"] == 0.0 and report["violations"] == []
    assert "watchdog_clear" in report["calls"]  # cleared in the teardown, then 0 V


def test_a_loop_that_stops_keeping_up_acts_on_no_stale_sample_and_the_watchdog_ends_it(
    cli, standin, tmp_path
):
    # from sample 200 every read is 22 ms late: each sample is older than the 20 ms
    # allowed, so none is acted on; after the watchdog's 100 ms without a fresh sample
    # labcli ends the run itself, at 0 V, saying it fell behind (issue 40 point 2)
    log = standin(slow_from=200, slow_seconds=0.022)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--out", "s.h5", "--duration", "2s",
        "--max-lag", "20ms",
    )  # fmt: skip
    doc = r.json
    assert r.code == 1 and doc["status"] == "aborted"
    assert re.fullmatch(
        r"fell behind: no fresh sample for 1\d\d ms at t = 0\.2\d\d s \(every sample "
        r"was older than --max-lag 20 ms; the loop was up to \d+ ms late\): 0 V written",
        doc["reason"],
    ), doc["reason"]
    report = _log(log)
    assert report["max_acted_age"] <= 0.02  # no voltage went out on a stale sample
    assert not report["expired"]  # labcli ended it before the board had to
    assert report["last_volts"] == 0.0 and report["violations"] == []
    run = read_run(tmp_path / "s.h5")
    acted = run.signals["acted"]
    assert acted[:200].all() and not acted[-1]  # the late samples recorded, not acted on
    assert run.signals["sample_age"][-1] > 0.02
    assert doc["timing"]["stale_ticks"] >= 1 and doc["timing"]["max_lag"] > 0.02


def test_a_pause_shorter_than_the_watchdog_is_ridden_out(cli, standin, tmp_path):
    # the program stops for 40 ms at sample 300 (a scheduler's hiccup): at the default
    # 5 ms the run goes on; the samples that waited too long are recorded, not acted on
    log = standin(stall_at=300, stall_seconds=0.04)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--out", "p.h5", "--duration", "1s",
    )  # fmt: skip
    doc = r.json
    assert r.code == 0 and doc["status"] == "complete", doc["reason"]
    report = _log(log)
    assert report["max_acted_age"] <= 0.005 and report["violations"] == []
    timing = doc["timing"]
    assert timing["late_ticks"] >= 30 and 30 <= timing["stale_ticks"] <= timing["late_ticks"]
    # the stall starts in the read, a little before the sample is due
    assert 0.035 <= timing["max_lag"] < 0.1 and timing["max_acted_lag"] <= 0.005
    assert re.match(r"\d+ late ticks, worst \d+(\.\d+)? ms; \d+ not acted on", timing["summary"])
    run = read_run(tmp_path / "p.h5")
    skipped = np.flatnonzero(run.signals["acted"] == 0)
    # the samples the stall left waiting more than 5 ms (less the 1 ms margin) are
    # recorded and not acted on (this machine may pause on its own too)
    assert set(range(300, 330)) <= set(skipped) and len(skipped) == timing["stale_ticks"]
    # every sample older than 5 ms less the 1 ms margin when read was not acted on (a
    # write is also withheld for a younger one when the PC held it up before the write)
    old = run.signals["sample_age"] > 0.004
    assert old.any() and not run.signals["acted"][old].any()
    assert len(run.signals["t"]) == 1000  # every sample recorded
    r = cli("step-p", *ON_BOARD, "--no-save", "--duration", "1s")
    assert "tick timing" in r.out


def test_a_slow_panel_delays_no_tick(standin, tmp_path):
    from labcli.cli.panel_process import PanelProcess
    from labcli.experiment import RunOptions
    from labcli.labs.step_p import run_step_p
    from labcli.params import load_params

    drawn = tmp_path / "drawn"
    # the panel's process, each of its draws made 50 ms slower (busy): a slow terminal
    slow = [
        sys.executable, "-c",
        "import sys; from labcli.cli.panel_process import main; "
        "open(sys.argv[1], 'w').write(str(main(draw_delay=0.05)))", str(drawn),
    ]  # fmt: skip
    timings = {}
    for name, panel in (("none", None), ("slow", PanelProcess(slow))):
        if panel is not None:
            panel.start()  # as the CLI does, before the run
        standin(log=str(tmp_path / f"{name}.json"))
        opts = RunOptions(
            params=load_params(), backend="quanser", yes=True, duration=2.0,
            out=tmp_path / f"{name}.h5", monitor=panel, centre=False,
        )  # fmt: skip
        r = run_step_p(opts)
        if panel is not None:
            panel.close()
        assert r.status == "complete", r.reason
        timings[name] = r.extra["timing"]
        assert _log(tmp_path / f"{name}.json")["max_acted_age"] <= 0.005
    assert int(drawn.read_text()) >= 5  # it drew, slowly, a few times a second
    slow, none = timings["slow"], timings["none"]
    # drawn by the loop (or by a thread beside it) each 50 ms draw stalled it for tens of
    # ms (36 ms worst seen from a thread); drawn by a process of its own, the worst is
    # this machine's own pauses, as without a panel
    assert slow["max_lag"] <= none["max_lag"] + 0.015, (slow["summary"], none["summary"])
    assert slow["stale_ticks"] <= none["stale_ticks"] + 100  # 5 % of the run at most


@pytest.mark.parametrize("rate", ["100Hz", "1kHz", "2kHz"])
def test_a_first_sample_one_period_after_the_start_is_fresh(cli, standin, rate):
    log = standin(first_sample_after=1)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--no-save", "--duration", "1s",
        "--rate", rate,
    )  # fmt: skip
    assert r.code == 0 and r.json["status"] == "complete", r.json["reason"]
    assert _log(log)["max_acted_age"] <= 0.005


def test_a_board_clock_one_percent_slow_or_fast(labcli_exe, tmp_path):
    # 5 s at 1 % apart is 50 ms between the board's clock and the PC's, ten times the
    # 5 ms a sample may age: a loop paced by the PC's clock would act on stale samples.
    # The two runs at once: five seconds of run time, not ten
    runs = {}
    for name, drift in (("slow", 0.01), ("fast", -0.01)):
        cfg = {"clock_drift": drift, "log": str(tmp_path / f"{name}.json")}
        env = {**os.environ, "PYTHONPATH": str(STANDIN), "QUANSER_STANDIN": json.dumps(cfg)}
        runs[name] = subprocess.Popen(
            [labcli_exe, "step-p", *ON_BOARD, "--json", "--no-save",
             "--duration", "5s"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
        )  # fmt: skip
    for name, proc in runs.items():
        out, err = proc.communicate(timeout=240)
        doc = json.loads(out)
        assert proc.returncode == 0 and doc["status"] == "complete", (name, doc["reason"], err)
        report = _log(tmp_path / f"{name}.json")
        # every voltage went out on a sample no older than --max-lag, by the board's clock
        assert report["max_acted_age"] <= 0.005, name
        assert report["samples"] == 5_000 and report["violations"] == []


def test_a_failure_while_the_board_starts_closes_it(cli, standin, tmp_path):
    log = standin(refuse=["set_encoder_counts"])
    r = cli("step-p", *ON_BOARD, "--out", "f.h5")
    assert r.code == 1 and r.err.count("\n") == 1
    assert r.err.startswith("labcli: error: the q4 board 0 failed to start: this board does not")
    report = _log(log)  # written at close
    assert report["violations"] == [] and report["last_volts"] == 0.0
    assert not (tmp_path / "f.h5").exists()


def test_an_older_binding_without_hil_infinite_runs(cli, standin):
    log = standin(old_binding=True)
    r = cli(
        "step-p",
        *ON_BOARD,
        "--no-save",
        "--duration",
        "0.5s",
        "--max-lag",
        "200ms",
    )
    assert r.code == 0, r.err
    assert _log(log)["violations"] == []


def test_optional_settings_a_board_refuses_are_one_line_of_note(cli, standin):
    standin(refuse=["set_analog_output_ranges", "set_encoder_quadrature_mode"])
    r = cli(
        "step-p",
        *ON_BOARD,
        "--json",
        "--no-save",
        "--duration",
        "0.5s",
        "--max-lag",
        "200ms",
    )
    assert r.code == 0, r.err
    warnings = r.json["timing"]["warnings"]
    assert any("+/-10 V analog output range" in w for w in warnings)
    assert any("4X quadrature" in w for w in warnings)


def test_an_exception_in_the_controller_still_ends_with_0_V_and_a_valid_file(
    standin, params, tmp_path
):
    log = standin()

    class Failing(ProportionalController):
        def step(self, meas, ref):
            if meas.t >= 0.2:
                raise ZeroDivisionError("gain blew up")
            return super().step(meas, ref)

    path = tmp_path / "e.h5"
    writer = RunWriter(path, {"lab": "step-p"}, [RunPlan()])
    backend = QuanserBackend(params, max_lag=0.2)  # this machine, loaded, is not a rig PC
    out = run_loop(backend, Failing(50.0), lambda t: 0.1, RunSpec(1000.0, 1.0), params.rig, writer)
    writer.finish(out.status, out.reason, {})
    assert out.status == "aborted" and "ZeroDivisionError: gain blew up" in out.reason
    run = read_run(path)
    assert run.status == "aborted" and len(run.signals["t"]) == 200
    report = _log(log)
    assert report["last_volts"] == 0.0 and report["violations"] == []
    assert backend.card is None  # closed


def test_a_hil_error_at_open_is_one_line_with_quansers_message(cli, standin, tmp_path):
    standin(fail_open=-1)
    r = cli("step-p", *ON_BOARD)
    # the design block was printed before the run was tried; no result table follows
    assert r.code == 1 and r.out.startswith("loop ") and "metric" not in r.out
    assert r.err == (
        "labcli: error: cannot open the q4 board 0: the board could not be found: "
        "no such card type or identifier (HIL error -1)\n"
    )
    assert not list(tmp_path.glob("runs/*.h5"))


def test_board_options_override_the_rig(cli, standin, tmp_path):
    log = standin()
    # about the options reaching the board, not this machine's scheduler: the lag rule
    # has tests of its own, and a pause of a loaded machine must not fail this one
    r = cli(
        "step-p",
        *ON_BOARD,
        "--board",
        "q8_usb",
        "--board-id",
        "1",
        "--duration",
        "1s",
        "--no-save",
        "--max-lag",
        "200ms",
    )
    assert r.code == 0, r.err
    assert _log(log)["card"] == ["q8_usb", "1"]


def test_the_track_limit_stops_the_motor(cli, standin, tmp_path):
    short = tmp_path / "short.toml"
    short.write_text(params_path().read_text().replace("value = 0.37, unit", "value = 0.05, unit"))
    log = standin(params=str(short))
    r = cli(
        "step-p",
        *ON_BOARD,
        "--json",
        "--params",
        str(short),
        "--step",
        "0.05m",
        "--k",
        "100",
        "--duration",
        "3s",
        "--no-save",
        "--max-lag",
        "200ms",
    )
    assert r.code == 1 and "software track limit" in r.json["reason"]
    assert _log(log)["last_volts"] == 0.0


def test_a_fallen_pendulum_stops_the_motor(cli, standin, tmp_path):
    touchy = tmp_path / "touchy.toml"
    touchy.write_text(IDEAL.read_text().replace("value = 0.4363, unit", "value = 0.01, unit"))
    log = standin(pose="upright", theta0=0.05, params=str(touchy))
    r = cli(
        "place-poles",
        *ON_BOARD,
        "--json",
        "--params",
        str(touchy),
        "--duration",
        "2s",
        "--no-save",
        "--max-lag",
        "200ms",
    )
    assert r.code == 1 and r.json["reason"].startswith("pendulum fell")
    assert _log(log)["last_volts"] == 0.0


def test_a_buffer_overrun_ends_the_run_cleanly(cli, standin):
    log = standin(overrun_at=100)
    r = cli("step-p", *ON_BOARD, "--json", "--no-save", "--duration", "1s")
    assert r.code == 1
    assert re.fullmatch(
        r"fell behind: more than \d+ samples \(\d+ ms\) waited in the board's buffer at "
        r"t = 0\.100 s \(the task buffer overflowed: .* \(HIL error -111\)\)",
        r.json["reason"],
    ), r.json["reason"]
    assert _log(log)["last_volts"] == 0.0


def test_a_pulled_cable_is_named_and_the_samples_before_it_are_kept(cli, standin, tmp_path):
    log = standin(unplug_at=500)
    r = cli("step-p", *ON_BOARD, "--out", "u.h5", "--duration", "2s")
    assert r.code == 1 and "Traceback" not in r.err
    # the write of the 500th sample is the first call to fail
    assert r.err.splitlines()[-1] == (
        "run aborted: board disconnected at t = 0.499 s: the device is no longer connected "
        "(HIL error -1029: the board is disconnected): its watchdog puts 0 V on the motor; "
        "check the board's cable and power"
    )
    run = read_run(tmp_path / "u.h5")
    assert run.status == "aborted" and run.reason.startswith("board disconnected")
    assert len(run.signals["t"]) == 499  # every tick before the failed write, kept
    report = _log(log)
    assert report["unplugged"] and report["last_volts"] == 0.0


@pytest.mark.parametrize(
    ("call", "what"), [("watchdog_start", "watchdog"), ("task_start", "sampling clock")]
)
def test_a_board_that_refuses_to_start_says_so_and_keeps_no_file(
    cli, standin, tmp_path, call, what
):
    log = standin(fail_start=call)
    r = cli("step-p", *ON_BOARD, "--out", "f.h5", "--duration", "1s")
    assert r.code == 1 and r.err.count("\n") == 1, r.err
    assert r.err == (
        f"labcli: error: the q4 board 0 refused to start its {what}: this board does not "
        "support that operation (HIL error -1101)\n"
    )
    assert not (tmp_path / "f.h5").exists()
    report = _log(log)
    assert report["violations"] == [] and report["last_volts"] == 0.0


def test_after_an_expiry_the_watchdog_is_cleared_before_the_task_is_stopped(cli, standin):
    log = standin(stall_at=300, stall_seconds=0.3)
    r = cli("step-p", *ON_BOARD, "--no-save", "--duration", "2s")
    assert r.code == 1
    calls = _log(log)["calls"]
    # [hil.h] the board refuses every access until hil_watchdog_clear
    assert calls.index("watchdog_clear") < calls.index("task_stop") < calls.index("task_delete")
    assert _log(log)["violations"] == []


def test_a_task_refused_by_its_handle_is_stopped_with_every_task(cli, standin):
    log = standin(refuse=["task_stop"])
    r = cli("step-p", *ON_BOARD, "--no-save", "--duration", "0.5s")
    assert r.code == 0, r.err
    report = _log(log)
    assert report["calls"][-5:] == [
        "task_stop", "task_stop_all", "task_delete_all", "watchdog_stop", "watchdog_clear"
    ]  # fmt: skip
    assert report["violations"] == []


def test_a_board_whose_watchdog_cannot_zero_the_motor_is_refused(cli, standin):
    standin(no_expiration_state=True)
    r = cli("step-p", *ON_BOARD, "--no-save", "--duration", "1s")
    assert r.code == 1 and r.err.count("\n") == 1
    assert "cannot arm its watchdog to put 0 V on the motor" in r.err
    assert "(--no-watchdog runs without that protection)" in r.err
    r = cli(
        "step-p",
        *ON_BOARD,
        "--no-save",
        "--duration",
        "1s",
        "--no-watchdog",
        "--max-lag",
        "200ms",
    )
    assert r.code == 0, r.err
    assert "labcli: warning: --no-watchdog: the watchdog is not armed" in r.err


def test_without_the_sdk_one_line_says_what_to_install(cli, monkeypatch):
    monkeypatch.setitem(sys.modules, "quanser", None)
    monkeypatch.setitem(sys.modules, "quanser.hardware", None)
    r = cli("step-p", *ON_BOARD)
    assert r.code == 1 and r.err.count("\n") == 1
    assert "needs Quanser's HIL SDK for Python (module quanser.hardware)" in r.err


HAND = {"cart": 0.1, "pendulum": 0.3}  # toward +x, and the pendulum's top toward +x


def test_hardware_check_passes_a_correct_rig_without_driving_the_motor(cli, standin):
    log = standin(hand=HAND)
    r = cli(*CHECK, "--json")
    assert r.code == 0, r.err
    doc = r.json
    assert set(doc) >= {"board", "watchdog", "encoders", "pulse", "centre", "status"}
    assert doc["status"] == "pass" and doc["pulse"] is None and doc["problems"] == []
    assert doc["watchdog"]["analog"] == [0, 1, 2, 3] and doc["watchdog"]["armed"]
    cart, pend = doc["encoders"]["cart"], doc["encoders"]["pendulum"]
    assert cart["direction"] == "up" and cart["direction_ok"]
    assert pend["direction"] == "down" and pend["direction_ok"]  # LABBOOK: counts down
    report = _log(log)
    assert report["max_abs_volts"] == 0.0 and report["violations"] == []


def test_hardware_check_pulse_moves_a_correct_rig_toward_plus_x(cli, standin):
    log = standin(hand=HAND, hand_sessions=[0])  # the person's hand, before the pulse
    r = cli(*CHECK, "--json", "--pulse", "1V")
    assert r.code == 0, r.err
    pulse = r.json["pulse"]
    assert pulse["volts"] == 1.0 and pulse["duration"] == 0.05 and pulse["direction_ok"]
    assert pulse["moved"] > 0
    assert _log(log)["max_abs_volts"] == pytest.approx(1.0)
    # pulses of 1 V and 0.5 V both ways: a correct rig's gain is the parameters' to a few
    # per cent, though its Coulomb friction takes 0.45 N off every move
    gain = pulse["gain"]
    assert gain["ok"] and gain["ratio"] == pytest.approx(1.0, abs=0.05)
    assert pulse["gain_ratio"] == gain["ratio"]
    assert gain["friction_offset"] < 0  # friction shortens each move: fitted, not ignored
    assert [p["volts"] for p in pulse["pulses"]] == [1.0, -1.0, 0.5, -0.5]
    # identify's cart stage on the same pulses: the file's gain and wiring
    ident = pulse["identified"]
    assert ident["ok"] and ident["ratio"] == pytest.approx(1.0, abs=0.05)
    assert ident["motor_sign"] == 1


class _Person:
    """A person at the rig: answers each prompt once it is on the screen, ``pause`` [s]
    after reading it (a responder for :func:`conftest.run_in_pty`)."""

    def __init__(self, pause: float = 0.0) -> None:
        self.pause, self.answered = pause, 0

    def __call__(self, seen, write):
        import time

        if seen.count(b"press Enter to start") > self.answered:
            time.sleep(self.pause)  # the person reads the instruction
            write(b"\n")
            self.answered += 1


def _standin_env(cfg):
    return {**os.environ, "PYTHONPATH": str(STANDIN), "QUANSER_STANDIN": json.dumps(cfg)}


def _check_at_a_person_s_pace(tmp_path, cfg):
    """``labcli hardware check --pulse 1V`` in a terminal, without --yes, each prompt
    answered once it is on the screen and a person's 0.3 s later (three watchdog
    timeouts); returns the terminal's text and the exit status."""
    exe = str(Path(sys.executable).parent / "labcli")
    person = _Person(pause=0.3)
    seen, _, code = run_in_pty(
        [exe, "hardware", "check", "--timing", "0s", "--pulse", "1V"],
        tmp_path,
        _standin_env(cfg),
        answer=person,
    )
    return seen.decode(errors="replace"), person.answered, code


def test_hardware_check_answered_by_a_person_passes_a_correct_rig(tmp_path):
    log = tmp_path / "hil.json"
    cfg = {"hand": HAND, "hand_sessions": [0], "log": str(log)}
    text, answered, code = _check_at_a_person_s_pace(tmp_path, cfg)
    assert answered == 2 and code == 0, text
    assert "WatchdogExpired" not in text and "internal error" not in text
    report = _log(log)  # the pulse's session: its watchdog started after the answer
    assert report["violations"] == [] and not report["expired"]
    assert report["max_abs_volts"] == pytest.approx(1.0)


def test_hardware_check_answered_by_a_person_names_a_reversed_motor(tmp_path):
    cfg = {"hand": HAND, "hand_sessions": [0], "reverse_motor": True}
    text, answered, code = _check_at_a_person_s_pace(tmp_path, cfg)
    assert answered == 2 and code == 1, text
    assert "set rig.motor_sign = -1 in the parameters file" in " ".join(text.split())


@pytest.mark.parametrize(
    ("wrong", "ratio", "key", "says"),
    [
        ({"amplifier_gain": 3.0}, 3.0, "rig.amplifier_gain", "set rig.amplifier_gain = 3 "),
        ({"cart_counts_scale": 0.5}, 0.5, "rig.cart_counts_per_m", "off by a factor 2 "),
        ({"cart_counts_scale": 4.0}, 4.0, "rig.cart_counts_per_m", "off by a factor 4 "),
        ({"cart_counts_scale": 0.25}, 0.25, "rig.cart_counts_per_m", "off by a factor 4 "),
        ({"cart_counts_scale": 2.0}, 2.0, "rig.cart_counts_per_m", "off by a factor 2 "),
    ],
)
def test_the_check_fails_a_gain_the_parameters_do_not_have(cli, standin, wrong, ratio, key, says):
    """An amplifier at gain 3 where the file says 1 (a VoltPAQ-X2's switch), or counts per
    metre off by 2 or 4 (an encoder decoded in 2X or 1X): the check fails naming the key."""
    standin(hand=HAND, hand_sessions=[0], **wrong)
    r = cli(
        *CHECK,
        "--json",
        "--pulse",
        "1V",
        "--duration",
        "1.4s",
    )
    assert r.code == 1, r.err
    doc = r.json
    assert doc["status"] == "fail"
    assert doc["pulse"]["gain_ratio"] == pytest.approx(ratio, rel=0.05)
    # identify's cart stage sees the same factor (it cannot tell an amplifier from an
    # encoder either: both scale the move per volt)
    assert doc["pulse"]["identified"]["ratio"] == pytest.approx(ratio, rel=0.1)
    assert not doc["pulse"]["identified"]["ok"]
    (problem,) = [p for p in doc["problems"] if "times as far per volt" in p]
    assert key in problem and says in problem
    if key == "rig.amplifier_gain":
        assert doc["fixes"] == {"rig.amplifier_gain": 3.0}
    else:  # ambiguous between the two: nothing is changed for the person
        assert "rig.amplifier_gain" in problem and doc["fixes"] == {}


def test_the_check_pulse_stops_at_the_track_limit(cli, standin, tmp_path):
    short = tmp_path / "short.toml"
    short.write_text(params_path().read_text().replace("value = 0.37, unit", "value = 0.002, unit"))
    log = standin(hand=HAND, hand_sessions=[0], params=str(short))
    r = cli(
        *CHECK,
        "--json",
        "--pulse",
        "2V",
        "--params",
        str(short),
    )
    assert r.code == 1
    assert any("stopped at the 0.002 m track limit" in p for p in r.json["problems"])
    assert _log(log)["last_volts"] == 0.0 and _log(log)["violations"] == []


def test_hardware_check_finds_a_reversed_motor_and_names_the_key(cli, standin, tmp_path):
    # two checks, each a session for the encoders (moved by hand) and one for the pulse
    standin(hand=HAND, hand_sessions=[0, 2], reverse_motor=True)
    r = cli(
        *CHECK,
        "--pulse",
        "1V",
        "--save-params",
        "fixed.toml",
    )
    assert r.code == 1
    assert "the motor is wired backwards; set rig.motor_sign = -1 in the parameters file" in r.err
    assert "check FAILED" in r.out
    r = cli(
        *CHECK,
        "--pulse",
        "1V",
        "--params",
        "fixed.toml",
        "--json",
    )
    assert r.code == 0 and r.json["status"] == "pass"  # the corrected file passes


@pytest.mark.parametrize(
    ("reverse", "key"),
    [
        ("reverse_cart_encoder", "rig.cart_counts_per_m = -43958.8"),
        ("reverse_pendulum_encoder", "rig.pendulum_counts_per_rad = 651.899"),
    ],
)
def test_hardware_check_finds_a_reversed_encoder_and_names_the_key(cli, standin, reverse, key):
    standin(hand=HAND, **{reverse: True})
    r = cli(*CHECK, "--json")
    assert r.code == 1 and r.json["status"] == "fail"
    (problem,) = r.json["problems"]
    assert f"set {key} in the parameters file" in problem
    assert list(r.json["fixes"]) == [key.split(" = ")[0]]


def test_hardware_check_names_an_encoder_that_did_not_move(cli, standin):
    standin(hand={"cart": 0.1})
    r = cli(*CHECK, "--json")
    assert r.code == 1
    assert "the pendulum encoder (channel 1) counted nothing" in r.json["problems"][0]


def test_hardware_check_refuses_a_large_pulse(cli, standin):
    log = standin(hand=HAND)
    r = cli(*CHECK, "--pulse", "3V")
    assert r.code == 2 and r.err == (
        "labcli: error: --pulse: a check pulse lies in (0, 2] V, got 3 V\n"
    )
    assert not Path(log).exists()  # refused before the board was opened


def test_tick_statistics():
    stats = tick_statistics(np.array([1e-4] * 98 + [5e-4, 2e-3]), 1000.0)
    assert stats["compute_p50"] == pytest.approx(1e-4) and stats["compute_max"] == 2e-3
    assert stats["over_period"] == 1


def test_constructing_the_backend_touches_no_hardware(params, monkeypatch):
    monkeypatch.setitem(sys.modules, "quanser", None)
    monkeypatch.setitem(sys.modules, "quanser.hardware", None)
    backend = QuanserBackend(params)  # no import, no open
    with pytest.raises(LabcliError, match="needs Quanser's HIL SDK"):
        backend.open(1000.0)


def _sessions(log):
    """Every session's report, in order (the stand-in appends one line per session)."""
    return [json.loads(line) for line in Path(f"{log}.all").read_text().splitlines()]


def test_a_runaway_is_stopped_where_it_can_still_brake_before_the_end_stop(cli, standin):
    """A motor wired backwards runs the cart away at full voltage; the supervisor stops it
    where it would still coast to rest inside rig.coast_limit at 0 V, and the cart, coasting
    on after the board let go, never reaches the end stop."""
    log = standin(reverse_motor=True)
    r = cli("step-p", *ON_BOARD, "--json", "--no-save", "--max-lag", "50ms")
    assert r.code == 1 and r.json["status"] == "aborted"
    assert r.json["reason"].startswith("cart stopped short of the end stop")
    report = _log(log)
    assert report["last_volts"] == 0.0 and report["violations"] == []
    assert not report["end_stop_hit"]
    assert report["coast_max_abs_x"] < 0.397 + 0.002  # at the coast limit, one tick at most


def test_judged_on_its_position_alone_the_same_runaway_coasts_into_the_end_stop(
    cli, standin, tmp_path
):
    """The defect the braking rule fixes: stopped at the limit itself, the cart at full
    speed coasts into the end stop after 0 V (the stand-in's cart runs on after the last
    read)."""
    blind = tmp_path / "blind.toml"
    text = params_path("ip02").read_text()
    blind.write_text(text.replace("[rig]\n", "[rig]\nbraking_time = 1e-6\n"))
    log = standin(reverse_motor=True)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--no-save", "--max-lag", "50ms",
        "--params", str(blind),
    )  # fmt: skip
    assert r.code == 1 and r.json["reason"].startswith("cart passed the software track limit")
    assert _log(log)["end_stop_hit"]


def test_a_cart_started_off_centre_and_pinned_on_the_end_stop_ends_the_run(cli, standin):
    """Nobody centred the cart: 0.3 m off centre, a step toward the near end stop pins it
    there, and the motor pushing hard without motion ends the run at 0 V."""
    log = standin(start_x=0.3)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--no-save", "--max-lag", "50ms",
        "--k", "100",
    )  # fmt: skip
    assert r.code == 1, r.err
    assert r.json["reason"].startswith("cart stalled: end stop or blocked")
    report = _log(log)
    assert report["end_stop_hit"] and report["last_volts"] == 0.0


@pytest.mark.parametrize("start", [-0.35])  # +0.3: the person-paced test below
def test_centre_drives_an_off_centre_cart_to_the_centre_before_the_run(cli, standin, start):
    """--centre: the cart creeps to the -x end stop and back to the centre in a session of
    its own, then the run's session opens (its encoder zeroed at the centre) and the lab
    runs as from a centred cart."""
    log = standin(start_x=start)
    r = cli(
        "step-p", "--backend", "quanser", "--yes", "--centre", "--json", "--out", "c.h5",
        "--max-lag", "50ms", "--duration", "1s",
    )  # fmt: skip
    assert r.code == 0, (r.err, r.json and r.json.get("reason"))
    centring, run = _sessions(log)
    assert centring["start_x"] == pytest.approx(start, abs=1e-9)
    assert centring["end_stop_hit"] and centring["max_abs_volts"] <= 1.2 + 1e-9
    assert run["start_x"] == pytest.approx(0.0, abs=0.005) and not run["end_stop_hit"]
    moved = r.json["timing"]["centring"]  # and in the run file's results
    assert moved["start"] == pytest.approx(start, abs=2e-3)
    assert abs(moved["error"]) < 0.005


def test_centre_goes_with_the_board_only(cli):
    r = cli("step-p", "--centre", "--no-save")
    assert r.code == 2
    assert r.err == (
        "labcli: error: --centre drives the cart of a real rig to the track's centre: it goes "
        "with --backend quanser (the simulator starts centred)\n"
    )


def test_an_unknown_board_is_refused_naming_the_supported_ones(cli, standin):
    r = cli("step-p", *ON_BOARD, "--board", "q9", "--no-save")
    assert r.code == 2
    assert r.err == (
        "labcli: error: unknown board type 'q9' (rig.board_type or --board): labcli supports "
        "q2_usb, q4, q8, q8_usb, qpid, qpid_e\n"
    )


def test_every_output_of_every_supported_board_gets_its_expiration_state(params, standin):
    """The board table drives the watchdog's set-up: every analog output 0 V and every
    digital output tristate on expiry, before the watchdog starts (the stand-in refuses the
    watchdog otherwise, as QUARC's start-up code and hil.h require)."""
    from labcli.backends.boards import BOARDS

    log = standin()
    for name, known in BOARDS.items():
        backend = QuanserBackend(params, board_type=name, max_lag=0.05)
        backend.open(500.0)
        try:
            for _ in range(50):  # the watchdog started and reloaded
                backend.read_counts()
                backend.write_volts(np.zeros(1))
                backend.advance()
        finally:
            backend.close()
        report = _log(log)
        assert report["card"][0] == name and report["violations"] == [], name
        assert report["analog_expiration"] == {str(c): 0.0 for c in range(known.analog_outputs)}
        assert report["digital_expiration"] == {str(c): 2 for c in range(known.digital_outputs)}
        assert report["reloads"] >= 50


def test_a_q8_usb_above_1_khz_sets_its_fast_update_rate(cli, standin):
    """The Q8-USB's clock goes to 1 kHz at its normal update rate and to 8 kHz at the fast
    one (its HIL SDK page): at 2 kHz labcli sets update_rate=fast first."""
    log = standin()
    r = cli(
        "step-p", *ON_BOARD, "--json", "--no-save", "--duration", "0.5s",
        "--board", "q8_usb", "--rate", "2kHz", "--max-lag", "50ms",
    )  # fmt: skip
    assert r.code == 0, r.err
    report = _log(log)
    assert report["card_options"] == "update_rate=fast" and report["samples"] == 1000
    calls = report["calls"]
    assert calls.index("set_card_specific_options") < calls.index("task_start")


def test_the_standin_q8_usb_refuses_2_khz_at_its_normal_update_rate(standin):
    standin()
    from quanser.hardware import HIL, Clock, HILError

    card = HIL("q8_usb", "0")
    channels = np.array([0, 1], dtype=np.uint32)
    card.set_encoder_counts(channels, 2, np.zeros(2, dtype=np.int32))
    task = card.task_create_encoder_reader(100, channels, 2)
    with pytest.raises(HILError) as exc:
        card.task_start(task, Clock.HARDWARE_CLOCK_0, 2000.0, HIL.INFINITE)
    assert "too high for the board's update rate" in exc.value.get_error_message()
    card.set_card_specific_options("update_rate=fast", 17)
    card.task_start(task, Clock.HARDWARE_CLOCK_0, 2000.0, HIL.INFINITE)


def _enabled(tmp_path, channel=2):
    file = tmp_path / "enabled.toml"
    text = params_path("ip02").read_text()
    file.write_text(text.replace("[rig]\n", f"[rig]\namplifier_enable_channel = {channel}\n"))
    return str(file)


@pytest.mark.parametrize(("name", "expiry"), [("q4", 0), ("q8_usb", 2)])
def test_the_amplifiers_enable_line_is_high_during_a_run_and_low_after(
    cli, standin, tmp_path, name, expiry
):
    """rig.amplifier_enable_channel (a VoltPAQ-X2/X4's enable): high from just before the
    first sample, low on the way out, and low (tristate on a Q8-series board, which allows
    no other) on the watchdog's expiry."""
    log = standin(enable_channel=2)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--no-save", "--board", name,
        "--params", _enabled(tmp_path), "--max-lag", "50ms", "--duration", "1s",
    )  # fmt: skip
    assert r.code == 0, r.err
    report = _log(log)
    assert report["enabled_writes"] > 100 and report["violations"] == []
    assert report["digital"]["2"] == 0  # low at the end
    assert report["digital_expiration"]["2"] == expiry
    calls = report["calls"]  # enabled (written high) once the watchdog runs
    assert "write_digital" in calls[calls.index("watchdog_start") : calls.index("task_start")]


def test_the_enable_line_goes_low_on_an_aborted_run_too(cli, standin, tmp_path):
    log = standin(enable_channel=2, overrun_at=200)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--no-save",
        "--params", _enabled(tmp_path), "--max-lag", "50ms",
    )  # fmt: skip
    assert r.code == 1 and r.json["reason"].startswith("fell behind")
    assert _log(log)["digital"]["2"] == 0 and _log(log)["last_volts"] == 0.0


def test_an_amplifier_wired_to_an_enable_line_the_file_does_not_name_never_moves(cli, standin):
    """The motor never moves while its amplifier is not enabled: the cart does not follow
    the step, and the motor pushing without motion ends the run as a stall."""
    standin(enable_channel=2)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--no-save", "--k", "100",
        "--max-lag", "50ms",
    )  # fmt: skip
    assert r.code == 1 and r.json["reason"].startswith("cart stalled: end stop or blocked")


def test_an_enable_line_the_board_does_not_have_is_refused(cli, standin, tmp_path):
    standin()
    r = cli(
        "step-p", *ON_BOARD, "--no-save", "--board", "q2_usb",
        "--params", _enabled(tmp_path, channel=9),
    )  # fmt: skip
    assert r.code == 2
    assert r.err == (
        "labcli: error: rig.amplifier_enable_channel = 9: the q2_usb board has digital "
        "outputs 0 to 7\n"
    )


def test_the_standins_cart_coasts_on_after_the_last_read(standin):
    """The stand-in's cart does not stop when the program does: after the board closes it
    runs on at the outputs' last voltage (0 V) with its friction, so a stop that comes too
    late shows as an end-stop hit."""
    log = standin(start_x=0.2)
    from quanser.hardware import HIL, Clock

    card = HIL("q4", "0")
    enc, ao = np.array([0, 1], dtype=np.uint32), np.array([0], dtype=np.uint32)
    card.set_encoder_counts(enc, 2, np.zeros(2, dtype=np.int32))
    task = card.task_create_encoder_reader(1000, enc, 2)
    card.task_start(task, Clock.HARDWARE_CLOCK_0, 1000.0, HIL.INFINITE)
    counts = np.zeros(2, dtype=np.int32)
    for _ in range(150):
        card.task_read_encoder(task, 1, counts)
        card.write_analog(ao, 1, np.array([6.0]))
    card.write_analog(ao, 1, np.array([0.0]))
    last = counts[0] / 43958.84
    card.task_stop(task)
    card.task_delete(task)
    card.close()
    report = _log(log)
    assert report["start_x"] == 0.2
    assert report["rest_x"] > 0.2 + last + 0.02  # it coasted on well past the last read
    assert report["coast_max_abs_x"] == pytest.approx(report["rest_x"])


def test_the_standins_amplifier_has_the_gain_it_is_given(standin):
    """A VoltPAQ-X2 set to gain 3 where the file says 1: 1 V from the board is 3 V at the
    motor."""
    standin(amplifier_gain=3.0)
    from quanser.hardware import HIL

    card = HIL("q4", "0")
    motor = []
    card.sim.write_volts = lambda volts: motor.append(float(volts[0]))
    card.write_analog(np.array([0], dtype=np.uint32), 1, np.array([1.0]))
    assert motor == [3.0]


def test_the_loop_raises_its_priority_for_the_run_and_gives_it_back(cli, standin, monkeypatch):
    """Issue 40: as QUARC runs its models: the loop's thread at SCHED_FIFO where the
    system allows it (root, or an rtprio limit), else niced 10 lower; said once, kept in
    the run's timing, and given back when the board closes."""
    import labcli.backends.quanser as quanser

    monkeypatch.setattr(quanser, "_PRIORITY_SAID", False)
    standin()
    policy, nice = os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--no-save", "--duration", "0.5s",
        "--max-lag", "50ms",
    )  # fmt: skip
    assert r.code == 0, r.err
    got = r.json["timing"]["priority"]
    assert got["raised"]
    if os.geteuid() == 0:  # this machine's CI runs as root: the real-time policy is allowed
        assert got["realtime"] and got["policy"] == "SCHED_FIFO" and got["priority"] == 40
        assert not got["memory_locked"]  # only with LABCLI_LOCK_MEMORY=1 (priority.py)
        assert "labcli: real-time priority: yes (SCHED_FIFO 40)" in r.err
    else:
        assert "labcli: real-time priority: " in r.err
    assert os.sched_getscheduler(0) == policy and os.getpriority(os.PRIO_PROCESS, 0) == nice
    r = cli("step-p", *ON_BOARD, "--no-save", "--duration", "0.2s", "--max-lag", "50ms")
    assert "real-time priority" not in r.err  # once per process


def test_a_system_that_does_not_allow_a_raised_priority_gets_a_note(cli, standin, monkeypatch):
    import labcli.backends.quanser as quanser

    monkeypatch.setattr(quanser, "_PRIORITY_SAID", False)
    standin()

    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "setpriority", refuse)
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    r = cli(
        "step-p", *ON_BOARD, "--json", "--no-save", "--duration", "0.5s",
        "--max-lag", "50ms",
    )  # fmt: skip
    assert r.code == 0, r.err
    timing = r.json["timing"]
    got = timing["priority"]
    assert not got["raised"] and not got["realtime"] and got["why"] == "Operation not permitted"
    assert any("ran at the normal priority" in w for w in timing["warnings"])
    assert (
        "labcli: real-time priority: no (Operation not permitted): the loop runs at the "
        "normal priority; allow it with a line '<user> - rtprio 40'"
    ) in r.err


def _lab_at_a_person_s_pace(tmp_path, cfg, *extra):
    """``labcli step-p --backend quanser`` in a terminal, without --yes, the prompt
    answered once it is on the screen; returns the terminal's text and the exit status."""
    exe = str(Path(sys.executable).parent / "labcli")
    seen, _, code = run_in_pty(
        [exe, "step-p", "--backend", "quanser", "--out", "p.h5", "--max-lag", "50ms", *extra],
        tmp_path,
        _standin_env(cfg),
        answer=_Person(),
    )
    return " ".join(seen.decode(errors="replace").split()), code


def test_a_cart_lab_answered_by_a_person_centres_an_off_centre_cart_before_the_run(tmp_path):
    """Nobody centred the cart (0.3 m off centre): a person at the prompt is told labcli
    centres it, answers, and the cart creeps to the -x end stop and back before the run,
    which then runs from the centre; --no-centre leaves it where it is."""
    log = tmp_path / "hil.json"
    text, code = _lab_at_a_person_s_pace(tmp_path, {"start_x": 0.3, "log": str(log)})
    assert code == 0, text
    assert "labcli then centres the cart: it creeps to the -x end stop and back" in text
    centring, run = _sessions(log)
    assert centring["start_x"] == pytest.approx(0.3) and centring["end_stop_hit"]
    assert abs(run["start_x"]) < 0.005 and not run["end_stop_hit"]
    # the prompt came before the motor moved: the centring's session opened after it
    assert read_run(tmp_path / "p.h5").status == "complete"


def test_no_centre_leaves_the_cart_where_the_person_put_it(tmp_path):
    log = tmp_path / "hil.json"
    text, code = _lab_at_a_person_s_pace(
        tmp_path, {"start_x": 0.1, "log": str(log)}, "--no-centre", "--duration", "1s"
    )
    assert code == 0, text
    assert "centres the cart" not in text
    (run,) = _sessions(log)
    assert run["start_x"] == pytest.approx(0.1)


@pytest.mark.parametrize("lab", ["step-p", "tune-pd", "freq-resp"])
def test_a_scripted_cart_lab_on_the_rig_must_say_where_the_cart_starts(cli, standin, tmp_path, lab):
    """With --yes nobody says where the cart is (the encoder zeroes wherever it stands)
    or keeps clear of a centring move: a cart lab is refused before the board opens,
    naming the two choices, and writes nothing."""
    log = standin(start_x=0.1)
    r = cli(lab, "--backend", "quanser", "--yes", "--out", "s.h5", "--duration", "1s")
    assert r.code == 2 and r.out == ""
    assert r.err.strip() == (
        "labcli: error: --yes on a rig: say where the cart starts, --centre (labcli "
        "centres it: keep the track clear) or --no-centre (it is centred already); a cart "
        "left off centre runs into an end stop"
    )
    assert not Path(f"{log}.all").exists() and list(tmp_path.glob("*.h5")) == []


def test_scripted_runs_do_not_move_the_cart_before_the_run(cli, standin):
    """With --yes --no-centre the script says the cart is centred: it is not moved."""
    log = standin(start_x=0.1)
    r = cli("step-p", *ON_BOARD, "--json", "--no-save", "--duration", "1s")
    assert r.code == 0, r.err
    (run,) = _sessions(log)
    assert run["start_x"] == pytest.approx(0.1) and r.json["timing"]["centring"] is None


def test_a_second_ctrl_c_during_the_checks_close_cannot_leave_the_board_open(
    cli, standin, monkeypatch
):
    import signal

    from labcli.backends import quanser

    log = standin(hand=HAND)
    real = quanser._stop_task
    stops = []

    def stop_with_a_ctrl_c(card, task):
        stops.append(True)
        signal.raise_signal(signal.SIGINT)  # the person presses Ctrl-C as the board closes
        return real(card, task)

    monkeypatch.setattr(quanser, "_stop_task", stop_with_a_ctrl_c)
    r = cli(*CHECK)
    assert stops and r.code == 130, (r.code, r.err)
    assert "Traceback" not in r.err and r.err.count("\n") == 1
    report = _log(log)  # the stand-in writes its record as the board closes
    assert report["violations"] == [] and report["last_volts"] == 0.0
    assert "watchdog_stop" in report["calls"] and "watchdog_clear" in report["calls"]


@pytest.mark.parametrize(
    "args",
    [("step-p", "--backend", "quanser", "--duration", "1s"), ("hardware", "check")],
    ids=["a lab", "the check"],
)
def test_without_the_sdk_nobody_is_asked_to_ready_the_rig_first(cli, monkeypatch, args):
    monkeypatch.setitem(sys.modules, "quanser", None)
    monkeypatch.setitem(sys.modules, "quanser.hardware", None)
    asked = []
    monkeypatch.setattr("sys.stdin.readline", lambda: asked.append(True) or "\n")
    r = cli(*args)
    assert r.code == 1 and r.err.count("\n") == 1, r.err
    assert r.err.startswith("labcli: error: --backend quanser needs Quanser's HIL SDK")
    assert not asked and "press Enter" not in r.err


@pytest.mark.parametrize(
    ("code", "says"),
    [
        (108, "board not found): check that it is plugged in and powered"),
        (109, "board in use by another program): stop the program that has it"),
        (1073, "the board is already open): another labcli"),
        (599, "the watchdog has expired and must be cleared): an earlier program"),
    ],
)
def test_a_board_that_will_not_open_is_named_with_what_to_do(cli, standin, tmp_path, code, says):
    """Issue 40 point 8: each code met at the open is named in the one line, with what
    to do, and no run file is left."""
    standin(fail_open=code)
    r = cli("step-p", *ON_BOARD, "--out", "o.h5")
    assert r.code == 1 and "Traceback" not in r.err
    (line,) = r.err.strip().splitlines()[-1:]
    assert f"(HIL error -{code}: {says}" in line, line
    assert not (tmp_path / "o.h5").exists()


@pytest.mark.parametrize(
    ("code", "name"), [(1160, "the device is disconnected"), (1164, "device input/output error")]
)
def test_a_board_that_stops_answering_is_named_and_the_run_kept(cli, standin, tmp_path, code, name):
    """Issue 40 point 8: a device gone (1160) or failing (1164) mid-run ends it as a
    disconnection, named, with the samples before it kept and the motor at 0 V."""
    log = standin(fail_at={"sample": 300, "code": code})
    r = cli("step-p", *ON_BOARD, "--out", "g.h5", "--duration", "1s")
    assert r.code == 1 and "Traceback" not in r.err
    line = r.err.splitlines()[-1]
    assert line.startswith("run aborted: board disconnected at t = 0.299 s: ")
    assert f"(HIL error -{code}: {name}): " in line
    run = read_run(tmp_path / "g.h5")
    assert run.status == "aborted" and len(run.signals["t"]) == 299
    assert _log(log)["last_volts"] == 0.0


def test_a_non_finite_voltage_never_reaches_the_board(standin, params):
    """Issue 40 point 7: a NaN (or an infinity) passes a clip; the backend writes 0 V
    instead, and the run ends naming the value. The stand-in refuses a NaN as the board
    does (1360, its output kept), so a NaN written would fail this test."""
    from labcli.backends.quanser import QuanserBackend
    from labcli.errors import RunAborted

    log = standin()
    for bad in (float("nan"), float("inf")):
        backend = QuanserBackend(params)
        backend.open(1000.0)
        try:
            backend.read_counts()
            assert backend.write_volts(np.array([1.0])) is True
            with pytest.raises(RunAborted, match=r"the motor voltage was (nan|inf) \(not a finite"):
                backend.write_volts(np.array([bad]))
        finally:
            backend.close()
        report = _log(log)
        assert report["violations"] == [] and report["last_volts"] == 0.0


def test_a_long_garbage_collection_during_the_centring_and_the_check_changes_nothing(
    cli, standin, tmp_path
):
    """Issue 40 point 1: every board session (the centring's, the check's, the run's)
    runs with the cyclic collector off, collected before the board's watchdog starts. A
    collection made to take 200 ms (a gc callback: twice the watchdog's timeout) whenever
    one starts while a board is open would expire the watchdog; none starts."""
    import gc

    standin(start_x=0.1)
    import quanser.hardware as board

    during: list[str] = []

    def slow(phase, info):
        if phase == "start" and board.OPEN_CARDS:
            during.append(f"generation {info['generation']}")
            time.sleep(0.2)

    gc.callbacks.append(slow)
    try:
        r = cli("step-p", "--backend", "quanser", "--yes", "--centre", "--duration", "1s",
                "--out", "c.h5", "--json")  # fmt: skip
        assert r.code == 0, r.err
        assert r.json["status"] == "complete"
        assert abs(r.json["timing"]["centring"]["error"]) < 0.005
        standin(hand=HAND, hand_sessions=[board._SESSIONS])  # the hand, then the pulse
        r = cli(*CHECK, "--json", "--pulse", "1V")
        assert r.code == 0, r.out[-600:]
        assert r.json["status"] == "pass" and r.json["pulse"]["gain"]["ok"], r.out
    finally:
        gc.callbacks.remove(slow)
    assert during == []
    assert gc.isenabled()  # on again once the sessions closed


@pytest.mark.parametrize("stall", [0.03, 0.06])
def test_the_check_pulse_is_timed_by_the_board_not_by_the_pc(cli, standin, stall):
    """Issue 40 point 5: the program held up 30 or 60 ms just as the first pulse starts
    (the stand-in's motor gets each voltage when it is written, as a converter does).
    The pulse is counted in the board's samples from the period its first volt reached
    the motor, so it stays 50 ms long: the gain is the file's to 8 % (a busy machine's
    own hiccups can misjudge which period a write landed in by one: 4 % of the 25
    samples; a pulse counted from the program's first write lasted 20 ms and measured
    a ratio near 0.4)."""
    standin(hand=HAND, hand_sessions=[0], stall_at=350, stall_seconds=stall)
    r = cli(*CHECK, "--json", "--pulse", "1V")
    assert r.code == 0, r.json["problems"]
    gain = r.json["pulse"]["gain"]
    assert gain["ok"] and gain["ratio"] == pytest.approx(1.0, abs=0.08)
    assert r.json["pulse"]["identified"]["ratio"] == pytest.approx(1.0, abs=0.08)


def test_a_reversed_motor_is_named_by_its_sign_alone(cli, standin):
    """Issue 40 point 5: a motor wired backwards gets the rig.motor_sign fix and
    nothing else (no spurious gain: the moves per volt are the file's, reversed)."""
    standin(hand=HAND, hand_sessions=[0], reverse_motor=True)
    r = cli(*CHECK, "--json", "--pulse", "1V")
    assert r.code == 1
    assert r.json["fixes"] == {"rig.motor_sign": -1}
    (problem,) = r.json["problems"]
    assert "the motor is wired backwards; set rig.motor_sign = -1" in problem
    assert r.json["pulse"]["gain"]["ratio"] == pytest.approx(1.0, abs=0.05)
    assert r.json["pulse"]["identified"]["motor_sign"] == -1


def test_save_params_writes_a_file_labcli_loads_that_never_raises_the_motor_voltage(
    cli, standin, tmp_path
):
    """Issue 40 point 5: an amplifier at 0.4 of the file's gain: the corrected gain would
    need 15 V of a 10 V converter for the file's 6 V, which labcli refuses at load;
    --save-params lowers rig.vmax to the 4 V it can give (never raises it) and writes a
    file labcli loads, which then passes the check."""
    standin(hand=HAND, hand_sessions=[0], amplifier_gain=0.4)
    r = cli(
        *CHECK,
        "--json",
        "--pulse",
        "1V",
        "--save-params",
        "weak.toml",
    )
    assert r.code == 1
    assert r.json["fixes"] == {"rig.amplifier_gain": 0.4}
    from labcli.params import load_params

    saved = load_params(tmp_path / "weak.toml")
    original = load_params()
    assert saved.rig.amplifier_gain == 0.4
    assert saved.rig.vmax == 4.0 <= original.rig.vmax
    assert saved.rig.vmax <= saved.rig.dac_range * saved.rig.amplifier_gain
    text = (tmp_path / "weak.toml").read_text()
    assert "lowered by labcli hardware check" in text
    import quanser.hardware as board

    standin(hand=HAND, hand_sessions=[board._SESSIONS], amplifier_gain=0.4)
    r = cli(
        *CHECK,
        "--json",
        "--pulse",
        "1V",
        "--params",
        "weak.toml",
    )
    assert r.code == 0, (r.err, r.out[-800:])
    assert r.json["status"] == "pass", r.json["problems"]


def test_a_run_that_writes_only_0_V_is_never_ended_for_lag(cli, standin, tmp_path):
    """Issue 40 point 2: calibrate-encoder writes 0 V throughout; with every sample from
    the 200th on older than --max-lag it still completes (0 V is safe on a sample of any
    age, and its writes keep the watchdog)."""
    log = standin(hand={"channel": "cart", "distance": 0.2794}, behind_from=200,
                  behind_seconds=0.01)  # fmt: skip
    r = cli("calibrate-encoder", "--length", "11in", *ON_BOARD, "--json", "--out", "c.h5",
            "--duration", "2s")  # fmt: skip
    assert r.code == 0, r.json and r.json["reason"]
    assert r.json["status"] == "complete"
    assert r.json["timing"]["stale_ticks"] >= 1790  # every tick from the 200th stale
    report = _log(log)
    assert not report["expired"] and report["max_abs_volts"] == 0.0
    # a lab that drives the motor, as far behind, ends itself at 0 V, saying so
    log = standin(behind_from=200, behind_seconds=0.01)
    r = cli("step-p", *ON_BOARD, "--json", "--out", "s.h5", "--duration", "2s")
    assert r.code == 1 and r.json["reason"].startswith("fell behind: no fresh sample for 1")
    assert not _log(log)["expired"] and _log(log)["last_volts"] == 0.0


def test_a_run_that_acted_on_too_few_ticks_is_marked_everywhere(cli, standin, tmp_path):
    """Issue 40 point 3: a 0.5 s run held up 40 ms completes, but acted on about 92 % of
    its ticks: its file says timing_ok false with one line, printed under its table and
    shown by runs, show, analyze and the report."""
    standin(stall_at=300, stall_seconds=0.04)
    r = cli("step-p", *ON_BOARD, "--json", "--out", "p.h5", "--duration", "0.5s")
    assert r.code == 0 and r.json["status"] == "complete"
    timing = r.json["timing"]
    assert timing["timing_ok"] is False and 0.8 < timing["acted_share"] < 0.95
    assert timing["stale_stretches"] >= 1 and timing["longest_stale"] >= 0.03
    assert timing["timing_note"].startswith("timing not clean: it acted on ")
    assert timing["acted_lag_p99"] <= timing["max_acted_lag"] <= 0.005
    run = read_run(tmp_path / "p.h5")
    assert run.attrs["timing"]["timing_ok"] is False
    standin(stall_at=300, stall_seconds=0.04)
    r = cli("step-p", *ON_BOARD, "--out", "q.h5", "--duration", "0.5s")
    assert "timing not clean: it acted on" in r.out
    r = cli("runs", ".", "--json")
    assert {Path(it["path"]).name: it["timing_ok"] for it in r.json} == {
        "p.h5": False,
        "q.h5": False,
    }
    assert "timing not clean" in cli("runs", ".").out
    assert "timing not clean" in cli("show", "p.h5").out
    r = cli("analyze", "p.h5", "--json")
    (row,) = r.json if isinstance(r.json, list) else r.json["rows"]
    assert row["timing_ok"] is False and row["timing_note"] == timing["timing_note"]
    assert "timing not clean" in cli("analyze", "p.h5").out
    assert cli("report", "p.h5", "--out", "r.html").code == 0
    assert "timing not clean" in (tmp_path / "r.html").read_text()
    # a run that kept its rate says nothing of it
    standin()
    r = cli("step-p", *ON_BOARD, "--json", "--no-save", "--duration", "0.5s")
    assert r.json["timing"]["timing_ok"] is True and "timing_note" not in r.json["timing"]


def test_a_lab_of_several_runs_stops_at_its_first_aborted_run(cli, standin, tmp_path):
    """Issue 40 point 2: step-p --run-sweep on the board, its first run falling behind
    (each sample read 10 ms after the board took it, from the 200th): the lab stops
    there, saying so, where it used to go on to the next run; --keep-going makes them
    all."""
    standin(behind_from=200, behind_seconds=0.01)
    args = ("step-p", "--sweep", "10,16.2", "--run-sweep", "--duration", "1s", *ON_BOARD)
    r = cli(*args, "--json", "--out", "a.h5")
    assert r.code == 1
    assert r.json["reason"].startswith("fell behind: no fresh sample for")
    assert r.json["reason"].endswith("; the runs after it were not made (--keep-going makes them)")
    run = read_run(tmp_path / "a.h5")
    assert [sub.status for sub in run.runs][:1] == ["aborted"]
    assert all(sub.status != "complete" for sub in run.runs)
    standin(behind_from=200, behind_seconds=0.01)
    r = cli(*args, "--json", "--out", "b.h5", "--keep-going")
    run = read_run(tmp_path / "b.h5")
    assert [sub.status for sub in run.runs] == ["aborted", "aborted"]  # both were made


@pytest.mark.parametrize(
    ("case", "cfg", "args"),
    [
        # the encoder's cable cut at the start: the loop sees no motion, the cart runs on
        ("frozen encoder", {"freeze_cart_encoder_at": 1}, ("--step", "0.1m")),
        # nobody centred the cart: 2 cm from the +x stop, a 10 cm step pins it there at
        # 1.3 V, under the 2 V the stall rule once needed
        ("pinned off centre", {"start_x": 0.38}, ("--step", "0.1m")),
    ],
)
def test_a_cart_that_does_not_move_under_the_drive_is_a_stall_within_half_a_second(
    cli, standin, case, cfg, args
):
    """Issue 40 point 6: a cart that does not move while its motor is driven above what
    static friction needs (rig.stall_volts 0.4 V: twice the 0.19 V) is a stall, ended
    within 0.5 s at 0 V; the stand-in measures how long its cart was pinned on an end
    stop with a voltage on the motor (1.0-2.6 s when the rule needed 2 V)."""
    log = standin(**cfg)
    r = cli("step-p", *ON_BOARD, "--json", "--no-save", "--duration", "3s", *args)
    assert r.code == 1, r.err
    assert r.json["reason"].startswith("cart stalled: end stop or blocked"), r.json["reason"]
    stopped = float(re.search(r"for ([\d.]+) s", r.json["reason"]).group(1))
    assert stopped <= 0.5
    report = _log(log)
    assert report["last_volts"] == 0.0 and report["on_stop"] <= 0.5


def test_the_check_ends_with_a_timing_test_at_the_lab_rate(cli, standin):
    """Issue 40: the check closes with a timing test at 1 kHz, the motor at 0 V, that
    says what the PC achieved (the tick's p99, stale ticks, the priority); a PC that
    keeps up with fewer than 95 % of the ticks fails the check, saying how to help it."""
    standin(hand=HAND)
    r = cli("hardware", "check", "--yes", "--json", "--timing", "1s")
    assert r.code == 0, r.json["problems"]
    tm = r.json["timing"]
    assert tm["rate"] == 1000.0 and tm["ticks"] == 1000 and tm["seconds"] == 1.0
    assert 0 < tm["tick_p99"] <= tm["tick_max"] and tm["acted_share"] >= 0.95
    assert tm["priority"]["raised"] in (True, False)
    standin(hand=HAND)
    r = cli("hardware", "check", "--yes", "--timing", "1s")
    assert re.search(
        r"PC timing at 1000 Hz for 1 s \(the motor at 0 V\): tick p99 \d+ us, max \d+ us; "
        r"\d+ stale tick\(s\) of 1000 \(\d+\.\d% acted on\), worst lag [\d.e-]+ ms; "
        r"real-time priority: ",
        " ".join(r.out.split()),
    ), r.out
    # a PC that falls 10 ms behind from the 200th tick: the check fails, naming it
    standin(hand=HAND, behind_from=200, behind_seconds=0.01)
    r = cli("hardware", "check", "--yes", "--json", "--timing", "1s")
    assert r.code == 1
    (problem,) = r.json["problems"]
    assert re.match(r"the PC kept up with only \d+% of the 1000 Hz ticks in 1 s", problem)
    assert r.json["timing"]["acted_share"] < 0.95
