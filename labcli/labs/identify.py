"""The identification experiment (``labcli identify --run``): runs that determine every
key ``labcli identify`` fits, as one multi-run file of labelled stages.

Each stage is one stored run, starting from rest at the centre: slow voltage ramps both
ways (static and Coulomb friction), braked steps of several sizes both ways with one at
the voltage limit (gain, viscous damping, amplifier limit), a PRBS inside a weak position
loop (delay), and with ``--pendulum`` a free swing from a small angle with the cart held
(length, pivot damping). A stage drives the cart until it is ``guard`` from the centre
(or its drive time is over), then a clipped PD loop brakes it and brings it back; the
supervisor of every lab keeps it inside the track and voltage limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from labcli.experiment import LabResult, RunOptions, execute, fan_out, rig_request
from labcli.labs.registry import MetricRow
from labcli.runner import RunSpec
from labcli.sheets import load_sheet
from labcli.storage import RunPlan, SignalSpec

if TYPE_CHECKING:
    from labcli.analysis import AnalysisOptions
    from labcli.controllers import Measurement
    from labcli.storage import Run

LAB = "identify"
SIGNALS = ("t", "x", "u")
HEADLINES = ("travel",)
ROWS = [
    MetricRow("travel", "travel", "m"),
    MetricRow("peak_speed", "peak speed", "m/s"),
    MetricRow("peak_volts", "largest voltage", "V"),
]

#: stage kinds
RAMP, STEP, PRBS, HOLD = 0, 1, 2, 3
#: the return loop: PD gains [V/m, V s/m] and its voltage clip [V]
RETURN_KP, RETURN_KD, RETURN_CLIP = 25.0, 5.0, 2.5
#: the loop that holds the cart for the free swing
HOLD_KP, HOLD_KD = 60.0, 6.0


@dataclass(frozen=True)
class Stage:
    """One stage: what drives the cart, and what it determines."""

    label: str
    kind: int
    sign: float
    volts: float
    purpose: str
    pose: str = "absent"


#: the kinds of stage ``--stages`` picks from
KINDS = ("ramp", "step", "prbs", "swing")


def parse_stages(text: str | None, pendulum: bool) -> tuple[str, ...]:
    """``--stages``: some of :data:`KINDS` (default all; ``swing`` with ``--pendulum``).

    Examples
    --------
    >>> parse_stages("ramp, prbs", False)
    ('ramp', 'prbs')
    >>> parse_stages(None, True)
    ('ramp', 'step', 'prbs', 'swing')
    """
    from labcli.errors import UsageError

    if text is None:
        return KINDS if pendulum else KINDS[:-1]
    kinds = tuple(dict.fromkeys(k.strip() for k in text.split(",") if k.strip()))
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise UsageError(
            f"--stages: {bad[0] if bad else text!r} is not a stage; use some of {', '.join(KINDS)}"
        )
    if "swing" in kinds and not pendulum:
        raise UsageError("--stages: swing is the pendulum's free swing; it goes with --pendulum")
    return kinds


def stages(
    sheet: dict[str, Any], vmax: float, pendulum: bool, kinds: tuple[str, ...] | None = None
) -> list[Stage]:
    """The experiment's stages of ``kinds`` (default all), in order."""
    kinds = kinds or (KINDS if pendulum else KINDS[:-1])
    d = sheet["defaults"]
    out = [
        Stage(f"ramp {s}", RAMP, 1.0 if s == "+" else -1.0, d["ramp_volts"],
              "slow ramp from rest: static and Coulomb friction")
        for s in "+-"
    ]  # fmt: skip
    for v in [*d["step_volts"], vmax]:
        for s in "+-":
            what = "at the voltage limit: the amplifier limit" if v == vmax else "gain, damping"
            out.append(
                Stage(
                    f"step {s}{v:g} V", STEP, 1.0 if s == "+" else -1.0, v, f"braked step, {what}"
                )
            )
    out.append(Stage("prbs", PRBS, 1.0, d["prbs_volts"], "PRBS in a weak position loop: delay"))
    if pendulum:
        out.append(
            Stage(
                "free swing",
                HOLD,
                1.0,
                0.0,
                "free swing, cart held: length, pivot damping",
                "hanging",
            )
        )
    kind_of = {RAMP: "ramp", STEP: "step", PRBS: "prbs", HOLD: "swing"}
    return [st for st in out if kind_of[st.kind] in kinds]


class ExcitationController:
    """The stages' drive, one rig per stage: a ramp, a step or a PRBS until the cart is
    ``guard`` from the centre or the drive time ends, then the return loop (a PD clipped
    at :data:`RETURN_CLIP`); a hold stage is a stiff PD at the centre throughout."""

    signals: tuple[SignalSpec, ...] = (
        SignalSpec(
            "stage_phase", "", "0 while the stage drives the cart, 1 once it brings it back"
        ),
    )

    def __init__(
        self,
        chosen: list[Stage],
        duration: float,
        guard: float,
        prbs_gain: float,
        prbs_bit: float,
        seed: int,
    ) -> None:
        self.kind = np.array([s.kind for s in chosen])
        self.sign = np.array([s.sign for s in chosen])
        self.volts = np.array([s.volts for s in chosen])
        self.duration, self.guard = duration, guard
        self.prbs_gain, self.prbs_bit = prbs_gain, prbs_bit
        bits = int(np.ceil(duration / prbs_bit)) + 1
        self.bits = np.where(np.random.default_rng(seed).random(bits) < 0.5, -1.0, 1.0)
        self.labels = [s.label for s in chosen]

    def reset(self, n: int, dt: float) -> None:
        """Every stage starts in its drive phase."""
        self.phase = np.zeros(n)

    def step(self, meas: Measurement, ref: NDArray) -> NDArray:
        """The drive, or the return loop once a stage's drive is over."""
        t, x, xd = meas.t, meas.x, meas.xdot
        ramp_time = 0.6 * self.duration
        drive = np.where(
            self.kind == RAMP,
            self.sign * np.minimum(self.volts * t / ramp_time, self.volts),
            self.sign * self.volts,
        )
        bit = self.bits[min(int(t / self.prbs_bit), len(self.bits) - 1)]
        prbs = -self.prbs_gain * x + self.volts * bit
        ends = np.where(self.kind == RAMP, 0.8 * self.duration, 0.5 * self.duration)
        over = (np.abs(x) >= self.guard) | (t >= ends)
        self.phase = np.where((self.kind <= STEP) & over, 1.0, self.phase)
        back = np.clip(-RETURN_KP * x - RETURN_KD * xd, -RETURN_CLIP, RETURN_CLIP)
        hold = -HOLD_KP * x - HOLD_KD * xd
        u = np.where(self.phase > 0, back, drive)
        u = np.where(self.kind == PRBS, prbs, u)
        return np.where(self.kind == HOLD, hold, u)

    def applied(self, volts: NDArray) -> None:
        """No state follows the applied voltage."""

    def record(self) -> dict[str, NDArray]:
        """Each stage's phase."""
        return {"stage_phase": self.phase.copy()}

    def describe(self) -> dict[str, Any]:
        """The stages."""
        return {"type": "identification", "law": "ramps, braked steps, PRBS", "stages": self.labels}

    def linear_law(self, n: int, dt: float) -> None:
        """Runs in Python."""
        return None


#: the shortest stage [s]: a ramp, a drive and a return
MIN_STAGE = 1.0


def stage_duration(opts: RunOptions) -> float:
    """Each stage's length [s] (``--duration``, default the sheet's); refused below
    :data:`MIN_STAGE`."""
    from labcli.errors import UsageError

    d = load_sheet(LAB)["defaults"]
    duration = opts.duration if opts.duration is not None else d["duration"]
    if duration < MIN_STAGE:
        raise UsageError(
            f"--duration: each stage of the experiment lasts at least {MIN_STAGE:g} s (a "
            f"ramp, a drive and the way back), got {duration:g} s"
        )
    return duration


def run_identification(
    opts: RunOptions, pendulum: bool = False, stages_of: str | None = None
) -> LabResult:
    """Record the identification experiment: every stage (or those of the kinds
    ``stages_of`` names, :func:`parse_stages`), one stored run each."""
    sheet = load_sheet(LAB)
    d = sheet["defaults"]
    duration = stage_duration(opts)
    chosen = stages(sheet, float(opts.params.rig.vmax), pendulum, parse_stages(stages_of, pendulum))
    design = {
        "stages": [s.label for s in chosen],
        "purposes": [s.purpose for s in chosen],
        "duration": duration,
        "guard": d["guard"],
    }
    result = LabResult(LAB, design, None, rows=ROWS)
    if opts.no_run:
        return result
    spec = RunSpec(rate=opts.rate, duration=duration)
    cart = [s for s in chosen if s.pose == "absent"]
    swing = [s for s in chosen if s.pose != "absent"]

    def controller(group: list[Stage]):
        return lambda idx: ExcitationController(
            [group[i] for i in idx], duration, d["guard"], d["prbs_gain"], d["prbs_bit"], opts.seed
        )

    jobs = fan_out(
        opts, len(cart), rig_request(opts, LAB), controller(cart), lambda idx: lambda t: 0.0, spec,
        instruction="the cart alone at the centre of a clear track: the stages drive it both ways",
        centre=True,
    )  # fmt: skip
    if swing:
        from dataclasses import replace

        more = fan_out(
            opts, len(swing), rig_request(opts, LAB, pose="hanging", theta=d["swing_angle"]),
            controller(swing), lambda idx: lambda t: 0.0, spec,
            instruction=(
                "the pendulum mounted and hanging still; hold it about 10 deg out and let go "
                "when the run starts"
            ),
        )  # fmt: skip
        jobs += [replace(j, offset=j.offset + len(cart)) for j in more]
    for job in jobs:  # on the rig, one stage a run: its prompt says what it is for
        if job.backend.n == 1:
            st = chosen[job.offset]
            job.instruction = (
                f"stage {job.offset + 1} of {len(chosen)}, {st.label} ({st.purpose}): "
                f"{job.instruction}"
            )
    plans = [
        RunPlan(label=s.label, settings={"stage": s.label, "purpose": s.purpose, "pose": s.pose})
        for s in chosen
    ]
    result.record(execute(opts, LAB, jobs, {"design": design}, plans))
    return result


def analyse(run: Run, options: AnalysisOptions) -> dict[str, Any]:
    """How far and how fast a stage moved the cart, and the largest voltage it wrote."""
    x, u, t = run.signals["x"], run.signals["u"], run.signals["t"]
    if len(x) < 2:
        return {}
    speed = np.abs(np.diff(x) / np.diff(t))
    return {
        "travel": float(np.ptp(x)),
        "peak_speed": float(np.max(speed)),
        "peak_volts": float(np.max(np.abs(u))),
    }


def rows(design: dict[str, Any]) -> list[MetricRow]:
    """Travel, speed and voltage."""
    return ROWS


def figure(runs: list[Run]) -> Any:
    """Each stage's cart position and voltage."""
    from labcli.plotting.common import lay_out, new_figure, subs_of

    fig, (ax_x, ax_u) = new_figure(2, 6)
    for sub in subs_of(runs):
        label = sub.attrs.get("label") or sub.lab
        t = sub.signals["t"]
        ax_x.plot(t, sub.signals["x"] * 1000, lw=1, label=label)
        ax_u.plot(t, sub.signals["u"], lw=1)
    ax_x.set_ylabel("x [mm]")
    ax_u.set_ylabel("u [V]")
    ax_u.set_xlabel("t [s]")
    ax_x.legend(fontsize=7, ncol=3)
    ax_x.set_title("identification experiment: each stage")
    lay_out(fig)
    return fig


procedure = run_identification
