"""How old a board's sample is when the program reads it, judged by the board's count.

A hardware-timed task takes sample ``k`` at ``T0 + k P`` on the board's crystal (``P`` its
period); the program's read of it returns at ``t_k`` on the PC's clock. The offset
``t_k - k P`` is the sample's arrival time plus how long it waited in the board's buffer.
Over a short span of samples the two clocks agree to their drift (50-100 ppm on real
boards, 0.5 % at worst), so the smallest offset among the last samples is the arrival
time of a sample read as soon as it came, and

    age_k = (t_k - k P) - min over the last W samples of (t_j - j P)

is how long sample ``k`` waited: 0 for a sample read at once, the length of a pause for
the first sample read after it. Neither the board's start time, nor when it takes its
first sample, nor the drift over the run enters (the old estimate, ``t_k - (t_0 + k P)``,
took all three); the drift enters only over the window, 0.2 s: at most 1 ms at 0.5 %,
20 us at a real board's 100 ppm, and only ever as an age too large (a board slower than
its nominal rate), the safe side.

A PC kept busy for longer than the window reads no sample as it comes, and the window's
smallest offset is then late itself. So the smallest offset of each past window is kept
for :data:`HISTORY` seconds, the clocks' drift is estimated from them (the median of
their slopes over half that span: a few late windows do not move it), and the arrival
time those minima give, carried forward at that drift, is a second reference. The age is
judged against the earlier of the two: it is only ever made larger by it.
"""

from __future__ import annotations

import math
from collections import deque

#: the span of samples the arrival time is judged over [s]: longer than any pause that is
#: ridden out and its catching up (the watchdog ends a longer one at 0.1 s), so that the
#: window always holds a sample read as it came
WINDOW = 0.2
#: how long the smallest offset of each past window is kept for the drift-corrected
#: reference [s]
HISTORY = 5.0
#: the past windows the drift is estimated from, at the fewest
MIN_WINDOWS = 4


class SampleAge:
    """The age of each sample read from a task running at ``rate`` [Hz].

    Examples
    --------
    >>> ages = SampleAge(1000.0)
    >>> [round(ages.read(k, 0.5 + k * 1e-3) * 1e3, 3) for k in range(3)]  # read as they come
    [0.0, 0.0, 0.0]
    >>> round(ages.read(3, 0.5 + 3e-3 + 0.030) * 1e3, 3)  # read 30 ms late: a pause
    30.0
    >>> round(ages.read(4, 0.5 + 3e-3 + 0.0301) * 1e3, 3)  # the next, already waiting
    29.1
    """

    def __init__(self, rate: float, window: float = WINDOW, history: float = HISTORY) -> None:
        self.period = 1.0 / rate
        self.span = max(4, int(round(window * rate)))
        self._low: deque[tuple[int, float]] = deque()  # (k, offset), offsets increasing
        self.worst = 0.0  # the largest age seen [s]
        # the smallest (k, offset) of each past window, and of the one filling
        self._minima: deque[tuple[int, float]] = deque(
            maxlen=max(1, int(round(history / window)))  # history 0: the window alone
        )
        self._filling: tuple[int, float] | None = None
        self._filled_from = 0
        self.drift = 0.0  # the offsets' drift [s per sample]: the clocks' rates apart
        self._base = math.inf  # the long reference at sample 0: min(offset_b - drift k_b)

    def read(self, k: int, t: float) -> float:
        """Note that sample ``k`` (the board's count from 0) was read at ``t`` [s, the
        PC's clock]; return its age [s]."""
        offset = t - k * self.period
        low = self._low
        while low and low[-1][1] >= offset:
            low.pop()
        low.append((k, offset))
        while low[0][0] <= k - self.span:
            low.popleft()
        if self._filling is None or offset < self._filling[1]:
            self._filling = (k, offset)
        if k - self._filled_from >= self.span:
            self._minima.append(self._filling)
            self._filling, self._filled_from = None, k
            self._judge_drift()
        age = offset - min(low[0][1], self._base + self.drift * k)
        if age > self.worst:
            self.worst = age
        return age

    def _judge_drift(self) -> None:
        """The drift from the past windows' minima, and the reference they give."""
        minima = self._minima
        if len(minima) < MIN_WINDOWS:
            return
        h = len(minima) // 2
        slopes = sorted(
            (minima[i + h][1] - minima[i][1]) / (minima[i + h][0] - minima[i][0])
            for i in range(len(minima) - h)
        )
        self.drift = slopes[len(slopes) // 2]
        self._base = min(off - self.drift * k for k, off in minima)
