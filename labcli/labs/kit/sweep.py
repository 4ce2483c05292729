"""One run per frequency of a sine reference, in one file: what place-poles' ``--ref
sine``, tune-pd's ``--input sine`` and freq-resp's ``--omega`` share.

The plan of the runs (their references, labels and settings, one duration for all), the
fit of each run (gain and phase of x against the reference over whole periods after the
transient), the points of the file in the order of the frequencies, and the measured
:class:`~labcli.responses.FrequencyResponse` they make.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from labcli.analysis import frequency_response
from labcli.errors import UsageError
from labcli.labs.kit.runs import vmax_of
from labcli.signals import Sine, sine_omega
from labcli.storage import RunPlan

if TYPE_CHECKING:
    from labcli.responses import FrequencyResponse
    from labcli.storage import Run

#: the most frequencies one file holds
MAX_RUNS = 20


#: the fewest samples a period of a sine the loop tracks and measures
SAMPLES_PER_PERIOD = 20


def max_omega(rate: float) -> float:
    """The highest frequency [rad/s] a loop at ``rate`` [Hz] samples
    :data:`SAMPLES_PER_PERIOD` times a period (314.2 rad/s at 1 kHz)."""
    return 2.0 * math.pi * rate / SAMPLES_PER_PERIOD


def check_omegas(omegas: Sequence[float], rate: float, option: str = "--omega") -> None:
    """Each frequency in (0, :func:`max_omega` of ``rate``] rad/s, at most
    :data:`MAX_RUNS` of them."""
    if not omegas:
        raise UsageError(f"{option}: give at least one frequency, e.g. 1,2,5rad/s")
    top = max_omega(rate)
    for w in omegas:
        if not 0 < w <= top:
            raise UsageError(
                f"{option}: a frequency lies in (0, {top:.4g}] rad/s (the loop samples it "
                f"{SAMPLES_PER_PERIOD} times a period at {rate:g} Hz), got {w:g} rad/s"
            )
    if len(omegas) > MAX_RUNS:
        raise UsageError(f"{option}: at most {MAX_RUNS} frequencies in one file, got {len(omegas)}")


@dataclass(frozen=True)
class SinePlan:
    """The runs of a sweep: one sine reference per frequency, all of one duration."""

    amp: float  # m
    omegas: tuple[float, ...]  # rad/s
    duration: float  # s
    transient: float  # s, left out of each fit

    @property
    def references(self) -> list[Sine]:
        """The sine reference of each run."""
        return [Sine(self.amp, w) for w in self.omegas]

    def plans(self, **per_run: Sequence[dict[str, Any]]) -> list[RunPlan]:
        """The run plans: each labelled by its frequency, with its ``omega`` and ``amp``
        in its settings (``per_run`` adds a list of RunPlan fields, one per run)."""
        out = []
        for i, w in enumerate(self.omegas):
            extra = {k: v[i] for k, v in per_run.items()}
            out.append(
                RunPlan(label=f"omega={w:g} rad/s", settings={"omega": w, "amp": self.amp}, **extra)
            )
        return out


def plan_sweep(
    amp: float,
    omegas: Sequence[float],
    transient: float,
    periods: int,
    rate: float,
    duration: float | None = None,
) -> SinePlan:
    """Check the sweep and plan it: a run lasts the transient, then ``periods`` periods
    of the lowest frequency (or ``duration`` [s] if given); ``rate`` [Hz] is the loop's,
    which bounds the frequencies (:func:`check_omegas`)."""
    check_omegas(omegas, rate)
    if amp == 0:
        raise UsageError("--amp: the amplitude must not be zero")
    longest = 2 * math.pi / min(omegas)
    duration = duration or (transient + periods * longest + 0.2)
    return SinePlan(float(amp), tuple(float(w) for w in omegas), float(duration), transient)


def transient_of(run: Run, default: float) -> float:
    """The part of the run left out of the fit [s]: the design's, else ``default``, at
    most a third of the record."""
    design = run.attrs.get("design") or {}
    if "transient" in design:
        return float(design["transient"])
    t = run.signals.get("t")
    end = float(t[-1]) if t is not None and len(t) else default * 3
    return min(default, end / 3)


def sine_point(
    run: Run, default_transient: float = 4.0, omega: float | None = None
) -> dict[str, Any] | None:
    """The gain and phase of x against the reference of one sine run at ``omega``
    [rad/s] (default: the run's, :func:`labcli.signals.sine_omega`; see
    :func:`labcli.analysis.frequency_response`), None when it has no sine reference or
    too short a record."""
    omega = sine_omega(run.attrs) if omega is None else omega
    s = run.signals
    if omega is None or len(s.get("t", ())) < 2 or "ref" not in s:
        return None
    return frequency_response(
        s["t"],
        s["ref"],
        s["x"],
        omega,
        transient_of(run, default_transient),
        s.get("u"),
        vmax_of(run),
    )


def sweep_points(per_run: list[dict[str, Any]], omegas: Sequence[float | None]) -> list[dict]:
    """The points of a file, one per frequency in the runs' order: each run's own
    (``per_run[i]["frequency_response"]``), or a point with no gain where its fit failed."""
    return [
        m.get("frequency_response")
        or {"omega": w, "gain": None, "phase_deg": None, "residual": None}
        for m, w in zip(per_run, omegas, strict=False)
    ]


def measured_response(points: Sequence[dict[str, Any] | None], label: str = "measured") -> Any:
    """The measured :class:`~labcli.responses.FrequencyResponse` of a file's points."""
    from labcli.responses import FrequencyResponse

    return FrequencyResponse.from_points(points, label)


def excluded_notes(points: Sequence[dict[str, Any] | None]) -> list[str]:
    """A note for each point left out of the comparison with the model, saying why."""
    return [
        f"omega = {p['omega']:g} rad/s: left out of the comparison with the model: " + p["excluded"]
        for p in points
        if p and p.get("excluded")
    ]


def predicted_points(model: FrequencyResponse) -> list[dict[str, Any]]:
    """The model's points at the sweep's frequencies (JSON: ``omega``, ``gain``,
    ``phase_deg``)."""
    return model.points()
