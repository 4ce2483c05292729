"""Reference signals for the cart position: step, pulse, sine, triangle, sawtooth,
decaying sine and chirp. Each is a small frozen object with ``values(t)`` in metres."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


class _Described:
    """The stored description of a reference: its fields, kind included."""

    def to_dict(self) -> dict[str, Any]:
        """Description stored with the run."""
        return asdict(self)  # type: ignore[call-overload]


@dataclass(frozen=True)
class Step(_Described):
    """``amplitude`` [m] from ``t = start`` [s] on (0 before)."""

    amplitude: float
    start: float = 0.0
    kind: str = "step"

    def values(self, t: ArrayLike) -> NDArray:
        """Reference [m] at times ``t`` [s]."""
        if isinstance(t, float | int):  # the run loop asks one time per tick
            return self.amplitude if t >= self.start else 0.0
        return np.where(np.asarray(t) >= self.start, self.amplitude, 0.0)

    @property
    def final(self) -> float:
        """The value the reference settles to [m]."""
        return self.amplitude


@dataclass(frozen=True)
class Pulse(_Described):
    """A pulse train between 0 and ``amplitude`` [m], ``period`` [s], ``duty`` in (0, 1)."""

    amplitude: float
    period: float
    duty: float = 0.5
    kind: str = "pulse"

    def values(self, t: ArrayLike) -> NDArray:
        """Reference [m] at times ``t`` [s]."""
        phase = np.mod(np.asarray(t), self.period) / self.period
        return np.where(phase < self.duty, self.amplitude, 0.0)


@dataclass(frozen=True)
class Sine(_Described):
    """``amplitude sin(omega t)`` [m], ``omega`` in rad/s."""

    amplitude: float
    omega: float
    kind: str = "sine"

    def values(self, t: ArrayLike) -> NDArray:
        """Reference [m] at times ``t`` [s]."""
        return self.amplitude * np.sin(self.omega * np.asarray(t))


@dataclass(frozen=True)
class Triangle(_Described):
    """A symmetric triangle wave of ``amplitude`` [m] and ``frequency`` [Hz] (zero mean)."""

    amplitude: float
    frequency: float
    kind: str = "triangle"

    def values(self, t: ArrayLike) -> NDArray:
        """Reference [m] at times ``t`` [s]."""
        phase = np.mod(np.asarray(t) * self.frequency + 0.25, 1.0)
        return self.amplitude * (4.0 * np.abs(phase - 0.5) - 1.0) * -1.0


@dataclass(frozen=True)
class Sawtooth(_Described):
    """A rising ramp from ``-amplitude`` to ``+amplitude`` [m] at ``frequency`` [Hz]."""

    amplitude: float
    frequency: float
    kind: str = "sawtooth"

    def values(self, t: ArrayLike) -> NDArray:
        """Reference [m] at times ``t`` [s]."""
        phase = np.mod(np.asarray(t) * self.frequency + 0.5, 1.0)
        return self.amplitude * (2.0 * phase - 1.0)


@dataclass(frozen=True)
class ExpSine(_Described):
    """The decaying sine ``amplitude exp(-decay t) sin(omega t)`` [m]."""

    amplitude: float = 0.15
    decay: float = 0.5
    omega: float = 4.0
    kind: str = "expsine"

    def values(self, t: ArrayLike) -> NDArray:
        """Reference [m] at times ``t`` [s]."""
        t = np.asarray(t)
        return self.amplitude * np.exp(-self.decay * t) * np.sin(self.omega * t)


@dataclass(frozen=True)
class Chirp(_Described):
    """A swept sine ``amplitude sin(phi(t))`` [m] whose frequency rises exponentially
    from ``omega0`` to ``omega1`` [rad/s] over ``sweep`` [s] (the same number of
    periods per decade), then stays at ``omega1``.

    Examples
    --------
    >>> c = Chirp(0.05, 1.0, 10.0, 20.0)
    >>> round(c.frequency(0.0), 6), round(c.frequency(10.0), 4), round(c.frequency(20.0), 4)
    (1.0, 3.1623, 10.0)
    """

    amplitude: float
    omega0: float
    omega1: float
    sweep: float
    kind: str = "chirp"

    def frequency(self, t: float) -> float:
        """The instantaneous frequency at ``t`` [s] [rad/s]."""
        ratio = self.omega1 / self.omega0
        return float(self.omega0 * ratio ** (min(max(t, 0.0), self.sweep) / self.sweep))

    def values(self, t: ArrayLike) -> NDArray:
        """Reference [m] at times ``t`` [s]."""
        tt = np.asarray(t, dtype=float)
        k = np.log(self.omega1 / self.omega0) / self.sweep
        inside = np.clip(tt, 0.0, self.sweep)
        phase = self.omega0 * np.expm1(k * inside) / k + self.omega1 * (tt - inside)
        return self.amplitude * np.sin(phase)


Reference = Step | Pulse | Sine | Triangle | Sawtooth | ExpSine | Chirp


def peak(reference: Reference, duration: float) -> float:
    """Largest |reference| over ``[0, duration]`` [m], sampled at 1 ms (a minute at a
    time: an hour's reference is not held whole)."""
    n = max(0, math.ceil((duration + 1e-3) / 1e-3))  # as np.arange(0, duration + 1e-3, 1e-3)
    most = 0.0
    for a in range(0, n, 60_000):
        t = np.arange(a, min(a + 60_000, n)) * 1e-3
        most = max(most, float(np.max(np.abs(reference.values(t)))))
    return most


def sine_omega(attrs: dict[str, Any]) -> float | None:
    """The frequency [rad/s] of a stored run's sine reference, from its attributes: the
    run's ``settings`` (a run of a sweep), else its one stored ``reference`` of kind
    ``sine``; None for a run of another reference.

    Examples
    --------
    >>> sine_omega({"settings": {"omega": 2.0}})
    2.0
    >>> sine_omega({"reference": [Sine(0.1, 5.0).to_dict()]})
    5.0
    >>> sine_omega({"reference": ExpSine().to_dict()}) is None
    True
    """
    settings = attrs.get("settings") or {}
    if settings.get("omega"):
        return float(settings["omega"])
    refs = attrs.get("reference")
    if isinstance(refs, list) and len(refs) == 1:
        refs = refs[0]
    if isinstance(refs, dict) and refs.get("kind") == "sine" and refs.get("omega"):
        return float(refs["omega"])
    return None


def recorded_reference(t: ArrayLike, ref: ArrayLike) -> dict[str, Any] | None:
    """The description of a reference from its recorded samples (an imported run, which
    has no stored description): a step (its amplitude and start) when it jumps once from
    0 to a constant, a sine (amplitude and frequency, fitted to 1e-6 of its amplitude)
    when it is one, else ``{"kind": "recorded"}``; None for a reference that is 0 all
    through.

    Examples
    --------
    >>> t = np.arange(0, 3, 1e-3)
    >>> recorded_reference(t, Step(0.15, start=1.0).values(t))
    {'amplitude': 0.15, 'start': 1.0, 'kind': 'step'}
    >>> d = recorded_reference(t, Sine(0.1, 2 * np.pi).values(t))
    >>> d["kind"], round(d["amplitude"], 9), round(d["omega"] / (2 * np.pi), 9)
    ('sine', 0.1, 1.0)
    >>> recorded_reference(t, 0.05 * (t % 1.0))
    {'kind': 'recorded'}
    """
    t = np.asarray(t, dtype=float)
    r = np.asarray(ref, dtype=float)
    scale = float(np.abs(r).max()) if len(r) else 0.0
    if len(r) < 4 or scale == 0.0:
        return None
    jumps = np.flatnonzero(np.abs(np.diff(r)) > 1e-9 * scale)
    if len(jumps) == 0:  # constant from the first sample: a step at t[0]
        return Step(float(r[0]), float(t[0])).to_dict()
    if len(jumps) == 1 and abs(r[0]) <= 1e-12 * scale:
        i = int(jumps[0]) + 1
        return Step(float(r[i]), float(t[i])).to_dict()
    fitted = _fitted_sine(t, r)
    if fitted is not None:
        return fitted.to_dict()
    return {"kind": "recorded"}


def _fitted_sine(t: NDArray, r: NDArray) -> Sine | None:
    """``r`` as ``A sin(omega t)`` if it is one (its residual under 1e-6 of A): the
    spectrum's peak, refined by Gauss-Newton on amplitude, phase and frequency."""
    dt = float(np.median(np.diff(t)))
    n = 8 * len(r)  # zero-padded: the peak of the spectrum within an eighth of a bin
    spectrum = np.abs(np.fft.rfft(r - r.mean(), n))
    omega = (int(np.argmax(spectrum[1:])) + 1) * 2 * np.pi / (n * dt)
    for _ in range(50):
        sin, cos = np.sin(omega * t), np.cos(omega * t)
        (a, b), *_ = np.linalg.lstsq(np.column_stack([sin, cos]), r, rcond=None)
        J = np.column_stack([sin, cos, t * (a * cos - b * sin)])
        step, *_ = np.linalg.lstsq(J, r - a * sin - b * cos, rcond=None)
        omega += float(step[2])
        if abs(step[2]) <= 1e-15 * abs(omega):
            break
    sin, cos = np.sin(omega * t), np.cos(omega * t)
    (a, b), *_ = np.linalg.lstsq(np.column_stack([sin, cos]), r, rcond=None)
    amplitude = float(np.hypot(a, b))
    rms = float(np.sqrt(np.mean((r - a * sin - b * cos) ** 2)))
    if amplitude == 0 or rms > 1e-6 * amplitude or abs(b) > 1e-6 * amplitude:
        return None  # not a sinusoid, or one with a phase a Sine does not have
    return Sine(float(a), float(omega))
