"""The table of backends, their protocol, the board descriptions, and the wall that
keeps the rest of labcli from naming a backend."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from labcli.backends import BACKENDS, backend_class, batch_backends, create_backend
from labcli.backends.base import BackendRequest, Push
from labcli.backends.boards import BOARDS, board, supported
from labcli.errors import UsageError

PACKAGE = Path(__file__).resolve().parent.parent / "labcli"


@pytest.mark.parametrize("name", list(BACKENDS))
def test_every_backend_says_what_the_loop_needs(name, params):
    backend = create_backend(name, BackendRequest(params, pose="upright"))  # not opened
    assert backend.name == name and backend.n == 1 and backend.zero_pose == "upright"
    for attribute in ("batch", "paced", "attended"):
        assert isinstance(getattr(backend, attribute), bool), (name, attribute)
    assert backend.counts_dtype in ("i8", "f8")
    for method in ("open", "read", "write_volts", "advance", "safe_stop", "close"):
        assert callable(getattr(backend, method)), (name, method)


def test_the_simulator_batches_and_the_board_does_not():
    assert batch_backends() == ["sim"]
    with pytest.raises(UsageError, match="use one of sim, quanser"):
        backend_class("q8")


def test_a_request_makes_a_simulator_zeroed_in_its_pose(params):
    request = BackendRequest(
        params, n=2, pose="hanging", theta=0.1, seeds=(3, 4), pushes=(Push(1.0, 0.5),)
    )
    sim = create_backend("sim", request)
    assert sim.n == 2 and sim.zero_pose == "hanging" and sim.seeds == [3, 4]
    assert sim.paced is False and sim.diagnostics() is None
    sim.open(1000.0)
    reading = sim.read()
    # zeroed hanging and released 0.1 rad away: theta is measured from upright
    assert np.allclose(np.abs(reading.theta), np.pi - 0.1, atol=2e-3)
    assert reading.counts.shape == (2, 2) and reading.x.shape == (2,)


def test_the_board_refuses_more_than_one_rig(params):
    with pytest.raises(UsageError, match="one rig at a time"):
        create_backend("quanser", BackendRequest(params, n=3))


def test_the_board_table_holds_each_supported_board_once():
    assert list(BOARDS) == ["q2_usb", "q4", "q8", "q8_usb", "qpid", "qpid_e"]
    outputs = {name: (b.analog_outputs, b.digital_outputs) for name, b in BOARDS.items()}
    assert outputs == {
        "q2_usb": (2, 8),
        "q4": (4, 16),
        "q8": (8, 32),
        "q8_usb": (8, 8),
        "qpid": (8, 56),
        "qpid_e": (8, 56),
    }
    assert [n for n, b in BOARDS.items() if b.q8_series] == ["q8", "q8_usb"]
    assert board("Q8-USB").name == "q8_usb" and board("q8_usb").normal_rate == 1000.0
    assert board("no_such_board") is None and board("../x") is None
    assert supported() == "q2_usb, q4, q8, q8_usb, qpid, qpid_e"


def test_no_module_outside_the_backends_names_a_backend_or_reads_its_text():
    offenders = []
    pattern = re.compile(
        r"late_ticks|fell behind|name != \"sim\"|backend == \"(sim|quanser)\"|"
        r"SimBackend|QuanserBackend|backends\.(sim|quanser)\b"
    )
    for path in PACKAGE.rglob("*.py"):
        if "backends" in path.relative_to(PACKAGE).parts:
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if pattern.search(line):
                offenders.append(f"{path.relative_to(PACKAGE)}:{i}: {line.strip()}")
    assert offenders == []
