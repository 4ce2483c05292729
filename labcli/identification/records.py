"""The recorded runs identify fits to: the voltage written, and what the encoders read.

Any labcli run file will do (from the rig, the simulator or ``labcli import``; one run or
several): each stored run becomes one :class:`Record`. Only the signals are trusted; the
parameters a file stores are what the software was told, not what the rig is, so only the
wiring sign it ran with is read from them (to turn the direction a run moved in into a
``rig.motor_sign``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from labcli.errors import UsageError

#: the smallest travel [m] a run must show to say anything about the cart
MIN_TRAVEL = 0.002
#: or the smallest swing [rad] of a run with the pendulum mounted
MIN_SWING = 0.02
#: a pendulum this close to hanging [rad] at a run's start was mounted, hanging
HANGING = 0.6


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to [-pi, pi)."""
    return (np.asarray(angle, float) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Record:
    """One recorded run: its name, lab, pose and signals.

    Attributes
    ----------
    name
        ``file.h5``, or ``file.h5#3`` for the third stored run of a file (with its label).
    pose
        ``absent`` (the cart alone), ``hanging`` or ``upright``: where the pendulum
        encoder was zeroed.
    rate
        Sample rate [Hz].
    u, x, theta
        The voltage written [V], the cart position [m] and the pendulum's true angle
        [rad] (0 upright, wrapped to (-pi, pi] for a run zeroed hanging), one sample per
        tick.
    motor_sign
        The ``rig.motor_sign`` the run was made with (+1 when the file does not say).
    """

    name: str
    lab: str
    pose: str
    rate: float
    u: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    motor_sign: int = 1
    #: the stored run itself (its lab's analysis reads it), when read from a file
    run: Any = None

    @property
    def pendulum(self) -> bool:
        """True if the pendulum was mounted."""
        return self.pose != "absent"

    @property
    def swing(self) -> np.ndarray:
        """The pendulum's angle from hanging [rad], in (-pi, pi] (``theta`` is the true
        angle, 0 upright, as every labcli run records it)."""
        return wrap(self.theta - np.pi)

    def head(self, seconds: float) -> Record:
        """The first ``seconds`` of the run (at least ten samples)."""
        k = max(10, int(round(seconds * self.rate)))
        return replace(self, u=self.u[:k], x=self.x[:k], theta=self.theta[:k])

    def until_angle(self, limit: float) -> Record:
        """The run up to the first sample whose angle from hanging passes ``limit``
        [rad] (a swing-up's pumping, before the pendulum leaves the small angles)."""
        over = np.flatnonzero(np.abs(self.swing) > limit)
        return self.head((over[0] if len(over) else len(self.u)) / self.rate)


def _pose(lab: str, attrs: dict, theta: np.ndarray) -> str:
    """The run's pose: as its settings say, else its lab's; a run of a cart lab whose
    pendulum angle starts near hanging had the pendulum mounted, hanging (an imported
    stage of the identification experiment's free swing)."""
    from labcli.labs.registry import get_lab

    settings = attrs.get("settings") or {}
    if isinstance(settings, dict) and settings.get("pose") in ("absent", "hanging", "upright"):
        return str(settings["pose"])
    pose = get_lab(lab, option="a run's lab").pose
    if pose == "absent" and len(theta) and abs(float(wrap(theta[:1] - np.pi)[0])) < HANGING:
        return "hanging"
    return pose


def _motor_sign(attrs: dict) -> int:
    params = attrs.get("params")
    try:
        sign = int(params["rig"]["motor_sign"])
    except (TypeError, KeyError, ValueError):
        return 1
    return -1 if sign < 0 else 1


def rig_of(attrs: dict) -> tuple[Any, ...] | None:
    """Which rig a run was recorded on, as far as its file says (the backend decides what
    makes a rig: the simulator's physics, a real rig's board); None for an imported run
    (or a file that does not say)."""
    from labcli.backends import rig_identity

    return rig_identity(attrs.get("backend"), attrs.get("params"))


def load_records(
    paths: Sequence[str | Path],
    option: str = "RUNS",
    rigs: dict[tuple[Any, ...], str] | None = None,
) -> list[Record]:
    """Every stored run of the files ``paths``, checked: each has the time, voltage and
    cart position, a known lab, the same sample rate as the others, and enough motion
    to fit to (a cart that moves, or a pendulum that swings).

    ``rigs`` (which rig each earlier file was recorded on) carries the check that every
    run is of one rig across calls (the fitted runs, then ``--validate``).

    Raises
    ------
    UsageError
        A file without a run the fit can use, a damaged file, runs at different rates or
        of different rigs, a lab labcli does not know, a signal that is not finite, or a
        run whose cart never moved (one line naming the file).
    """
    from labcli.backends import rig_difference
    from labcli.errors import RunFileError
    from labcli.storage import read_run

    records: list[Record] = []
    rigs = {} if rigs is None else rigs  # the rig of each run read so far, with its file
    for path in paths:
        try:
            run = read_run(path)
        except RunFileError as exc:  # a damaged input is bad input here: one line, exit 2
            raise UsageError(str(exc)) from None
        rig = rig_of(run.attrs)
        if rig is not None:
            rigs.setdefault(rig, str(path))
            if len(rigs) > 1:
                first_rig, first = next(iter(rigs.items()))
                raise UsageError(
                    f"{option}: {first} and {path} were recorded on different rigs ("
                    f"{rig_difference(first_rig, rig)}); identify fits one rig at a time: give "
                    "runs of one rig"
                )
        subs = run.runs or [run]
        for i, sub in enumerate(subs):
            name = str(path) if not run.runs else f"{path}#{i + 1}"
            label = (sub.attrs.get("label") or "") if run.runs else ""
            name = f"{name} ({label})" if label else name
            missing = [s for s in ("t", "x", "u") if s not in sub.signals]
            if missing:
                raise UsageError(
                    f"{name}: no signal {missing[0]} recorded; identify needs the voltage "
                    "written (u) and the cart position (x) of each run"
                )
            lab = sub.lab or run.lab
            rate = float(sub.attrs.get("sample_rate") or 0.0)
            if not rate > 0:
                t = np.asarray(sub.signals["t"], float)
                rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 0.0
            u = np.asarray(sub.signals["u"], float)
            x = np.asarray(sub.signals["x"], float)
            theta = np.asarray(sub.signals.get("theta", np.zeros_like(x)), float)
            pose = _pose(lab, sub.attrs, theta)
            signals = {"u": u, "x": x, **({"theta": theta} if pose != "absent" else {})}
            for signal, values in signals.items():
                bad = np.flatnonzero(~np.isfinite(values))
                if len(bad):
                    raise UsageError(
                        f"{name}: {signal} holds {len(bad)} value(s) that are not finite "
                        f"(NaN or inf), the first at sample {bad[0]}; identify fits runs "
                        "whose voltage and positions are numbers throughout"
                    )
            if len(u) < 10:
                raise UsageError(f"{name}: {len(u)} sample(s); identify needs a run of 10 or more")
            travel = float(np.ptp(x))
            swing = float(np.ptp(np.unwrap(theta))) if pose != "absent" else 0.0
            still = travel < MIN_TRAVEL or float(np.max(np.abs(u))) == 0.0
            if still and swing < MIN_SWING:
                raise UsageError(
                    f"{name}: the cart never moved (travel {travel * 1000:.2g} mm, at most "
                    f"{np.max(np.abs(u)):.2g} V): a run with no excitation says nothing about "
                    "the rig; use runs where the cart moves"
                )
            records.append(Record(name, lab, pose, rate, u, x, theta, _motor_sign(sub.attrs), sub))
    rates = sorted({round(r.rate, 6) for r in records})
    if len(rates) > 1:
        raise UsageError(
            "RUNS: the runs were recorded at different rates ("
            + ", ".join(f"{r:g} Hz" for r in rates)
            + "); identify fits runs of one rate at a time"
        )
    return records
