"""A frequency response, the model's or a measured one, as one object.

After python-control's ``FrequencyResponseData``: the data (frequencies, gain, phase,
which points are left out of a comparison and why, a label) and a ``.plot()`` that hands
it to :mod:`labcli.plotting.bode`. A model's response comes from a design's closed loop
(:meth:`labcli.design.Loop.frequency_response`); a measured one from the sine fits of
one run per frequency (:meth:`FrequencyResponse.from_points`) or from a chirp run
(:func:`chirp_response`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: a chirp's estimate at a frequency is left out when the coherence of x with the
#: reference falls below this (noise or a non-linearity, not the loop's response)
COHERENCE_MIN = 0.8


@dataclass(frozen=True)
class FrequencyResponse:
    """Gain and phase of a response against its input at each frequency.

    Attributes
    ----------
    omega
        Frequencies [rad/s], increasing.
    gain
        Amplitude ratio (output / input), NaN where no value was found.
    phase_deg
        Phase [deg], negative for a lag.
    excluded
        Per point, why it is left out of a comparison with a linear model (the loop
        saturated, no sinusoid, low coherence), or None for a point that counts.
    label
        What the response is (``model``, ``measured``, ``K = 16.2 V/m``).
    measured
        True for a response measured on a run, False for a model's.
    """

    omega: NDArray
    gain: NDArray
    phase_deg: NDArray
    excluded: tuple[str | None, ...] = ()
    label: str = ""
    measured: bool = False
    extra: tuple[dict[str, Any], ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        omega = np.asarray(self.omega, dtype=float).reshape(-1)
        gain = np.asarray(self.gain, dtype=float).reshape(-1)
        phase = np.asarray(self.phase_deg, dtype=float).reshape(-1)
        if not len(omega) == len(gain) == len(phase):
            raise ValueError("omega, gain and phase_deg must have the same length")
        excluded = tuple(self.excluded) or (None,) * len(omega)
        if len(excluded) != len(omega):
            raise ValueError("excluded must have one entry per frequency")
        order = np.argsort(omega, kind="stable")
        object.__setattr__(self, "omega", omega[order])
        object.__setattr__(self, "gain", gain[order])
        object.__setattr__(self, "phase_deg", phase[order])
        object.__setattr__(self, "excluded", tuple(excluded[i] for i in order))
        if self.extra:
            object.__setattr__(self, "extra", tuple(self.extra[i] for i in order))

    def __len__(self) -> int:
        return len(self.omega)

    @property
    def gain_db(self) -> NDArray:
        """The gain in decibels (20 log10 of the ratio)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return 20.0 * np.log10(self.gain)

    @property
    def included(self) -> NDArray:
        """True for each point that counts in a comparison (found and not excluded)."""
        found = np.isfinite(self.gain) & np.isfinite(self.phase_deg)
        return found & np.array([e is None for e in self.excluded], dtype=bool)

    def bandwidth(self) -> float | None:
        """The -3 dB bandwidth [rad/s], as MATLAB's ``bandwidth``: the first frequency,
        interpolated on a log scale, where the gain falls 3 dB (to 70.79 %) below its
        value at the lowest frequency (the DC gain of a model drawn from low enough);
        None when the response never falls that far within its frequencies.

        Examples
        --------
        >>> w = np.logspace(-1, 2, 301)
        >>> h = 1 / (1j * w / 10 + 1)
        >>> fr = FrequencyResponse(w, abs(h), np.degrees(np.angle(h)))
        >>> round(fr.bandwidth(), 2)  # 10 sqrt(10^0.3 - 1) = 9.976: -3 dB, not -3.01 dB
        9.98
        """
        ok = self.included
        w, g = self.omega[ok], self.gain[ok]
        if len(w) < 2:
            return None
        level = g[0] * 10 ** (-3 / 20)
        below = np.flatnonzero(g < level)
        if len(below) == 0 or below[0] == 0:
            return None
        i = below[0]
        # interpolate log10(w) against gain in dB between the two points that bracket it
        db = 20 * np.log10(g[i - 1 : i + 1])
        target = 20 * math.log10(level)
        lw = np.log10(w[i - 1 : i + 1])
        return float(10 ** (lw[0] + (target - db[0]) * (lw[1] - lw[0]) / (db[1] - db[0])))

    def peak(self) -> tuple[float, float] | None:
        """``(omega, gain)`` of the largest gain among the points that count (the
        resonant peak of an underdamped loop), None when none counts."""
        ok = self.included
        if not ok.any():
            return None
        i = int(np.flatnonzero(ok)[np.argmax(self.gain[ok])])
        return float(self.omega[i]), float(self.gain[i])

    def at(self, omega: float) -> tuple[float, float]:
        """Gain and phase [deg] at ``omega`` [rad/s], interpolated on a log scale (gain
        in dB, unwrapped phase) among the points that count."""
        ok = self.included
        lw = np.log10(self.omega[ok])
        db = np.interp(math.log10(omega), lw, self.gain_db[ok])
        phase = np.interp(
            math.log10(omega), lw, np.degrees(np.unwrap(np.radians(self.phase_deg[ok])))
        )
        return float(10 ** (db / 20)), float(phase)

    def points(self) -> list[dict[str, Any]]:
        """One JSON-ready dict per frequency: ``omega``, ``gain``, ``phase_deg``,
        ``excluded`` and what the measurement added (``residual``, ``coherence``)."""
        out = []
        for i in range(len(self)):
            point: dict[str, Any] = {
                "omega": float(self.omega[i]),
                "gain": _finite_or_none(self.gain[i]),
                "phase_deg": _finite_or_none(self.phase_deg[i]),
            }
            if self.extra:
                point.update(self.extra[i])
            if self.measured:
                point["excluded"] = self.excluded[i]
            out.append(point)
        return out

    def summary(self) -> dict[str, float | None]:
        """The bandwidth [rad/s] and the peak (``peak_omega`` [rad/s], ``peak_gain`` and
        ``peak_db`` [dB]) of the response."""
        peak = self.peak()
        return {
            "bandwidth": self.bandwidth(),
            "peak_omega": peak[0] if peak else None,
            "peak_gain": peak[1] if peak else None,
            "peak_db": 20 * math.log10(peak[1]) if peak and peak[1] > 0 else None,
        }

    @classmethod
    def from_points(
        cls, points: Iterable[dict[str, Any] | None], label: str = "measured", measured: bool = True
    ) -> FrequencyResponse:
        """The response of a list of point dicts (as :meth:`points` or a sine run's
        analysis give them; a None or a point without a gain is kept as not found)."""
        rows = [p for p in points if p is not None and p.get("omega") is not None]
        omega = [float(p["omega"]) for p in rows]
        gain = [_nan_if_none(p.get("gain")) for p in rows]
        phase = [_nan_if_none(p.get("phase_deg")) for p in rows]
        excluded = tuple(
            p.get("excluded") or (None if p.get("gain") is not None else "no fit") for p in rows
        )
        extra = tuple(
            {k: v for k, v in p.items() if k not in ("omega", "gain", "phase_deg", "excluded")}
            for p in rows
        )
        return cls(omega, gain, phase, excluded, label, measured, extra)

    def plot(self, *others: FrequencyResponse, title: str = "", path: Any = None) -> Any:
        """The Bode figure of this response and ``others`` (see
        :func:`labcli.plotting.bode.bode_figure`); saved to ``path`` if given."""
        from labcli.plotting.bode import bode_figure

        model = [r for r in (self, *others) if not r.measured]
        measured = [r for r in (self, *others) if r.measured]
        fig = bode_figure(model[0] if model else None, measured, title=title, others=model[1:])
        if path is not None:
            from labcli.plotting.common import save

            save(fig, path)
        return fig


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _nan_if_none(value: Any) -> float:
    return float("nan") if value is None else float(value)


def log_grid(low: float, high: float, points: int = 400) -> NDArray:
    """``points`` frequencies [rad/s] spaced evenly on a log scale from ``low`` to
    ``high``."""
    return np.logspace(math.log10(low), math.log10(high), points)


def chirp_response(
    t: ArrayLike,
    ref: ArrayLike,
    y: ArrayLike,
    band: tuple[float, float],
    start: float = 0.0,
    points: int = 30,
    label: str = "measured (chirp)",
) -> FrequencyResponse:
    """The response of ``y`` to a swept-sine ``ref`` over ``band`` [rad/s], after
    ``start`` [s], at up to ``points`` frequencies spaced on a log scale.

    The H1 estimate smoothed over frequency: the record's spectra ``R`` and ``Y``
    (one FFT each), and in each band around a frequency ``sum(Y conj(R)) / sum(|R|^2)``;
    its coherence ``|sum(Y conj(R))|^2 / (sum(|R|^2) sum(|Y|^2))`` says how much of the
    response the reference explains there. A frequency whose band holds no bin of the
    record is dropped; one whose coherence is below :data:`COHERENCE_MIN` is kept but
    excluded, with its coherence said.
    """
    t = np.asarray(t, dtype=float)
    keep = t >= start
    r = np.asarray(ref, dtype=float)[keep]
    x = np.asarray(y, dtype=float)[keep]
    if len(r) < 16:
        raise ValueError("too short a record after the start to estimate a response")
    dt = float(np.median(np.diff(t[keep])))
    R = np.fft.rfft(r - r.mean())
    Y = np.fft.rfft(x - x.mean())
    w = 2 * math.pi * np.fft.rfftfreq(len(r), dt)
    grid = log_grid(band[0], band[1], points)
    ratio = math.sqrt(grid[1] / grid[0]) if len(grid) > 1 else 1.05
    omega, gains, phases, excluded, extra = [], [], [], [], []
    for centre in grid:
        bins = (w >= centre / ratio) & (w < centre * ratio)
        if not bins.any():
            continue
        ry = np.sum(Y[bins] * np.conj(R[bins]))
        rr = float(np.sum(np.abs(R[bins]) ** 2))
        yy = float(np.sum(np.abs(Y[bins]) ** 2))
        if rr == 0:
            continue
        h = ry / rr
        coherence = float(abs(ry) ** 2 / (rr * yy)) if yy > 0 else 0.0
        omega.append(float(centre))
        gains.append(abs(h))
        phases.append(math.degrees(np.angle(h)))
        excluded.append(
            None if coherence >= COHERENCE_MIN else f"coherence {coherence:.2f} < {COHERENCE_MIN}"
        )
        extra.append({"coherence": coherence})
    return FrequencyResponse(omega, gains, phases, tuple(excluded), label, True, tuple(extra))
