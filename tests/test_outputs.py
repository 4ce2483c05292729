"""Files labcli writes (labcli.outputs): --force replaces a regular file by a rename once
the new one is complete, never removes anything else, and every output is refused if it
exists unless --force."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from labcli.storage import read_run

RUN = ("step-p", "--duration", "0.5s")


def _hold(path, mode):
    """A process holding ``path`` open through h5py (``r``: a reader, ``a``: a writer);
    returns once it says it holds it."""
    code = (
        "import h5py, sys; f = h5py.File(sys.argv[1], sys.argv[2]); print('held', flush=True); "
        "sys.stdin.read()"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(path), mode],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "held"
    return proc


def _release(proc):
    proc.stdin.close()
    proc.wait(timeout=30)


def _created(path):
    return read_run(path, load_signals=False).attrs["created"]


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_force_replaces_a_file_a_reader_holds_open(cli, tmp_path):
    assert cli(*RUN, "--out", "held.h5").code == 0
    before = _created(tmp_path / "held.h5")
    reader = _hold(tmp_path / "held.h5", "r")
    try:
        r = cli(*RUN, "--out", "held.h5", "--force")
        assert r.code == 0, r.err
    finally:
        _release(reader)
    after = read_run(tmp_path / "held.h5")
    assert after.status == "complete" and after.attrs["created"] != before
    assert _leftovers(tmp_path) == []
    assert stat.S_IMODE(os.stat(tmp_path / "held.h5").st_mode) & 0o044  # readable as usual


def test_force_does_not_replace_a_run_file_another_run_is_writing(cli, tmp_path):
    assert cli(*RUN, "--out", "same.h5").code == 0
    before = (tmp_path / "same.h5").read_bytes()
    writer = _hold(tmp_path / "same.h5", "a")
    try:
        r = cli(*RUN, "--out", "same.h5", "--force")
    finally:
        _release(writer)
    assert r.code == 2
    assert r.err.strip() == (
        "labcli: error: --out: same.h5 is being written by another run; give another "
        "name, or wait for that run to end"
    )
    assert (tmp_path / "same.h5").read_bytes() == before
    assert _leftovers(tmp_path) == []


def test_three_force_writers_at_once_leave_one_whole_run(labcli_exe, tmp_path):
    """Issue 37 point 7: of three ``--force`` runs on one name at once, those that overlap
    another are refused (exit 2, "being written by another run"); every one that says
    saved is the file left, whole."""
    (tmp_path / "old.h5").write_bytes(b"an old file")
    procs = [
        subprocess.Popen(
            [labcli_exe, *RUN, "--out", "old.h5", "--force", "--json"],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        for _ in range(3)
    ]
    saved = []
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        if proc.returncode == 0:
            saved.append(out)
        else:
            assert proc.returncode == 2, err.decode()
            assert "--out: old.h5 is being written by another run" in err.decode()
    assert saved
    run = read_run(tmp_path / "old.h5")
    assert run.status == "complete" and len(run.signals["t"]) == 500
    assert _leftovers(tmp_path) == []


def test_a_force_run_is_refused_while_another_replaces_the_same_name(cli, labcli_exe, tmp_path):
    """Deterministic: while one ``--realtime --force`` run is writing its replacement of
    old.h5 (its temporary file beside it is the sign), a second ``--force`` run on the
    name is refused, exit 2, and the first one's file is the one left."""
    import time

    (tmp_path / "old.h5").write_bytes(b"an old file")
    first = subprocess.Popen(
        [labcli_exe, "step-p", "--realtime", "--duration", "2s", "--out", "old.h5", "--force"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 120
    while not _leftovers(tmp_path):  # its temporary .old-*.h5: it holds old.h5
        assert first.poll() is None, first.communicate()
        assert time.monotonic() < deadline, "the first run never started"
        time.sleep(0.02)
    r = cli(*RUN, "--out", "old.h5", "--force")
    assert r.code == 2
    assert r.err == (
        "labcli: error: --out: old.h5 is being written by another run; give another name, "
        "or wait for that run to end\n"
    )
    out, err = first.communicate(timeout=120)
    assert first.returncode == 0, err.decode()
    run = read_run(tmp_path / "old.h5")
    assert run.status == "complete" and len(run.signals["t"]) == 2000
    assert _leftovers(tmp_path) == []


def _make(kind, target, tmp_path):
    """A node of ``kind`` at ``target``; what labcli calls it."""
    if kind == "fifo":
        os.mkfifo(target)
        return "a FIFO (named pipe)"
    if kind == "device":
        try:  # a private node (the null device's numbers), made for this test
            os.mknod(target, 0o600 | stat.S_IFCHR, os.makedev(1, 3))
        except PermissionError:
            pytest.skip("making a device node needs root")
        return "a character device"
    if kind == "folder":
        target.mkdir()
        return "a folder"
    (tmp_path / f"real{target.suffix}").write_bytes(b"the linked file")
    target.symlink_to(f"real{target.suffix}")
    return "a symbolic link"


@pytest.mark.parametrize("kind", ["fifo", "device", "folder", "symlink"])
def test_force_refuses_anything_but_a_regular_file_and_removes_nothing(cli, tmp_path, kind):
    assert cli(*RUN, "--out", "a.h5").code == 0
    for name, args in (
        ("target.h5", (*RUN, "--out", "target.h5", "--force")),
        ("target.png", (*RUN, "--no-save", "--plot", "target.png", "--force")),
        ("target.csv", ("analyze", "a.h5", "--csv", "target.csv", "--force")),
    ):
        target = tmp_path / name
        said = _make(kind, target, tmp_path)
        before = os.lstat(target)
        r = cli(*args)
        assert r.code == 2 and r.err.count("\n") == 1, r.err
        if kind == "folder":
            assert f"{name} is a folder; give a file name" in r.err
        else:
            assert f"{name} is {said}, not a regular file; labcli writes and replaces " in r.err
        after = os.lstat(target)
        assert (after.st_ino, after.st_mode) == (before.st_ino, before.st_mode)
        if kind == "symlink":
            assert (tmp_path / f"real{target.suffix}").read_bytes() == b"the linked file"
    assert _leftovers(tmp_path) == []


def test_every_other_output_is_refused_if_it_exists_unless_force(cli, tmp_path):
    assert cli(*RUN, "--out", "a.h5").code == 0
    for name in ("fig.png", "notes.txt", "m.mat", "report.html", "rig.toml", "rl.png", "b.png"):
        (tmp_path / name).write_text("mine")
    commands = [
        (("step-p", "--duration", "0.5s", "--no-save", "--plot", "fig.png"), "fig.png", "--plot"),
        (("analyze", "a.h5", "--csv", "notes.txt"), "notes.txt", "--csv"),
        (("export", "a.h5", "--mat", "m.mat"), "m.mat", "--mat"),
        (("report", "a.h5", "-o", "report.html"), "report.html", "-o"),
        (("params", "copy", "ip02", "rig.toml"), "rig.toml", "FILE"),
        (("step-p", "--no-run", "--rlocus", "rl.png"), "rl.png", "--rlocus"),
        (("place-poles", "--ref", "sine", "--no-run", "--bode", "b.png"), "b.png", "--bode"),
    ]
    for args, name, option in commands:
        r = cli(*args)
        assert r.code == 2, (args, r.err)
        assert f"{option}: {name} exists; give another name, or --force to overwrite it" in r.err
        assert (tmp_path / name).read_text() == "mine", name
        r = cli(*args, "--force")
        assert r.code == 0, (args, r.err)
        assert (tmp_path / name).read_bytes() != b"mine", name
    assert (tmp_path / "fig.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _leftovers(tmp_path) == []


def _file_size_limit(limit):
    import resource
    import signal

    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_a_full_disk_is_one_line_exit_1_and_leaves_nothing_partial(cli, labcli_exe, tmp_path):
    assert cli(*RUN, "--out", "a.h5").code == 0
    assert cli("export", "a.h5", "--csv", "rows").code == 0
    (csv,) = [p for p in (tmp_path / "rows").glob("*.csv") if "-metrics" not in p.name]
    commands = [  # (arguments, the file, the most bytes a file may have)
        (("export", "a.h5", "--mat", "m.mat"), "m.mat", 1000),
        (("export", "a.h5", "--csv", "out"), "out/a.csv", 1000),
        (("report", "a.h5", "-o", "r.html"), "r.html", 1000),
        (("plot", "a.h5", "-o", "p.png"), "p.png", 1000),
        (("analyze", "a.h5", "--csv", "rows.csv"), "rows.csv", 100),
        (("import", str(csv), "--lab", "step-p", "--out", "back.h5"), "back.h5", 1000),
    ]
    for args, name, limit in commands:
        before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
        proc = subprocess.run(
            [labcli_exe, *args],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
            preexec_fn=_file_size_limit(limit),
        )
        assert proc.returncode == 1, (args, proc.stderr)
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert "the disk is full" in proc.stderr and name.split("/")[-1] in proc.stderr, args
        after = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
        new = sorted(set(after) - set(before) - {"out"})
        assert new == [], (args, new)  # nothing partial, no temporary file


def test_an_unwritable_place_is_one_line_exit_2_before_any_work(cli, tmp_path):
    assert cli(*RUN, "--out", "a.h5").code == 0
    before = sorted(p.name for p in tmp_path.iterdir())
    for args in (
        ("export", "a.h5", "--mat", "/proc/m.mat"),
        ("export", "a.h5", "--csv", "/proc/rows"),
        ("report", "a.h5", "-o", "/proc/r.html"),
        ("plot", "a.h5", "-o", "/proc/p.png"),
        ("analyze", "a.h5", "--csv", "/proc/rows.csv"),
        ("params", "copy", "ip02", "/proc/rig.toml"),
        (*RUN, "--no-save", "--plot", "/proc/fig.png"),
    ):
        r = cli(*args)
        assert r.code == 2 and r.err.count("\n") == 1 and "Traceback" not in r.err, (args, r.err)
        assert "/proc" in r.err, r.err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


#: every command that writes a file other than a run, and what it writes
WRITERS = [
    (("step-p", "--duration", "0.5s", "--no-save", "--plot", "fig.png"), ["fig.png"]),
    (("analyze", "a.h5", "--csv", "rows.csv"), ["rows.csv"]),
    (("export", "a.h5", "--mat", "m.mat"), ["m.mat"]),
    (("export", "a.h5", "--csv", "out"), ["out/a.csv", "out/a-metrics.csv"]),
    (("report", "a.h5", "-o", "r.html"), ["r.html"]),
    (("plot", "a.h5", "-o", "p.png"), ["p.png"]),
    (("params", "copy", "ip02", "rig.toml"), ["rig.toml"]),
    (("import", "old.csv", "--lab", "step-p", "--out", "back.h5"), ["back.h5"]),
    (("calibrate-encoder", "--length", "11in", "--no-save", "--save-params", "c.toml"), ["c.toml"]),
]


@pytest.mark.parametrize("args,outputs", WRITERS, ids=[" ".join(a[:2]) for a, _ in WRITERS])
def test_a_failure_at_the_last_step_leaves_no_partial_output(
    cli, tmp_path, monkeypatch, args, outputs
):
    # the failure is injected at the last thing the command does to its outputs (the
    # rename that makes the last of them visible): one line, exit 1, and none of its
    # outputs is left, whole or partial, nor a temporary file
    from labcli import outputs as out_module

    assert cli(*RUN, "--out", "a.h5").code == 0
    assert cli("export", "a.h5", "--csv", "rows").code == 0
    (csv,) = [p for p in (tmp_path / "rows").glob("*.csv") if "-metrics" not in p.name]
    os.replace(csv, tmp_path / "old.csv")
    real = out_module.install
    calls = []

    def counting(*a, **k):
        calls.append(a[1])
        return real(*a, **k)

    monkeypatch.setattr(out_module, "install", counting)
    assert cli(*args).code == 0  # how many outputs it installs, and that they are its own
    made = len(calls)
    assert sorted(str(Path(p).resolve().relative_to(tmp_path.resolve())) for p in calls) == sorted(
        outputs
    )
    for name in outputs:
        (tmp_path / name).unlink()
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))

    def failing(*a, **k):
        calls.append(a[1])
        if len(calls) == 2 * made:
            raise RuntimeError("injected at the last step")
        return real(*a, **k)

    monkeypatch.setattr(out_module, "install", failing)
    r = cli(*args)
    assert r.code == 1 and "injected at the last step" in r.err, r.err
    assert r.err.count("\n") == 1 and "Traceback" not in r.err
    after = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert sorted(set(after) - set(before)) == []


_OWN_INPUT = (
    "which this command reads; labcli never writes over its own input, not even with "
    "--force: give another name"
)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ("analyze", "a.h5", "b.h5", "--csv", "b.h5"),
            f"--csv: b.h5 is the input run, {_OWN_INPUT}",
        ),
        (("export", "a.h5", "--mat", "a.h5"), f"--mat: a.h5 is the input run, {_OWN_INPUT}"),
        (("report", "a.h5", "-o", "a.h5"), f"-o: a.h5 is the input run, {_OWN_INPUT}"),
        (("plot", "a.h5", "-o", "alias.png"), f"-o: alias.png is the input run a.h5, {_OWN_INPUT}"),
        (
            ("import", "rows/a.csv", "--lab", "step-p", "--out", "rows/a.csv"),
            f"--out: rows/a.csv is the input file, {_OWN_INPUT}",
        ),
        (
            ("step-p", "--params", "mine.toml", "--out", "mine.toml"),
            f"--out: mine.toml is --params, {_OWN_INPUT}",
        ),
        (
            (
                "calibrate-encoder",
                "--length",
                "11in",
                "--params",
                "mine.toml",
                "--save-params",
                "./mine.toml",
            ),
            f"--save-params: mine.toml is --params, {_OWN_INPUT}",
        ),  # fmt: skip
        (
            ("hardware", "check", "--params", "mine.toml", "--save-params", "mine.toml"),
            f"--save-params: mine.toml is --params, {_OWN_INPUT}",
        ),
        (
            ("step-p", "--duration", "0.5s", "--plot", "f.png", "--rlocus", "f.png"),
            "--rlocus: f.png is also --plot; each output needs a file of its own",
        ),
    ],
)
def test_no_command_writes_over_its_own_input_even_with_force(cli, tmp_path, args, message):
    """Issue 37: the one rule, in every command that writes: no output is one of its
    inputs (compared as files: a link, ``./``), nor another of its outputs; refused
    before any work, exit 2, even with --force, and every file as it was."""
    for name in ("a.h5", "b.h5"):
        assert cli(*RUN, "--out", name).code == 0
    assert cli("export", "a.h5", "--csv", "rows").code == 0
    (tmp_path / "mine.toml").write_text(_shipped_text())
    (tmp_path / "alias.png").symlink_to("a.h5")
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    r = cli(*args, "--force")
    assert r.code == 2, r.err
    assert r.err.count("\n") == 1 and r.err.startswith(f"labcli: error: {message}"), r.err
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def _shipped_text() -> str:
    from labcli.resources import params_path

    return params_path("ip02").read_text()
