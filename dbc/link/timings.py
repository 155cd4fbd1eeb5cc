"""Timing statistics of a node's loop: durations of one kind, summarised in microseconds.

Memory is bounded whatever the run's length (a 1-hour run has 1.8 million cycles and a node
keeps several kinds): the first :data:`EXACT_VALUES` durations are kept as they are, and the
summary's percentiles of a run that short are exact; beyond that they go into a histogram
of logarithmic bins :data:`BIN_REL` wide (a few thousand bins at most, whatever the
durations), and the percentiles are the bins' centres, within half a bin of the truth.
Count, mean and max stay exact.
"""

from __future__ import annotations

import math

#: durations kept one by one before the histogram takes over
EXACT_VALUES = 65_536
#: relative width of a histogram bin (the percentiles' resolution beyond EXACT_VALUES)
BIN_REL = 0.002
_LOG_STEP = math.log1p(BIN_REL)
#: durations below this [us] share the lowest bin (a clock's resolution is coarser)
_FLOOR_US = 1e-3


class Timings:
    """Durations of one kind (per cycle) in microseconds, in bounded memory (module doc)."""

    def __init__(self) -> None:
        self.values: list[float] = []
        self._bins: dict[int, int] | None = None
        self._n = 0
        self._sum = 0.0
        self._max = -math.inf

    def add_s(self, seconds: float) -> None:
        """Record one duration [s]."""
        us = seconds * 1e6
        self._n += 1
        self._sum += us
        if us > self._max:
            self._max = us
        if self._bins is None:
            self.values.append(us)
            if len(self.values) >= EXACT_VALUES:
                self._to_bins()
        else:
            self._bin(us)

    def add_many_s(self, seconds) -> None:
        """Record durations [s] in their order: the state :meth:`add_s` of each in turn leaves
        (a loop that measures every cycle can fold its durations in once per many cycles)."""
        us = [s * 1e6 for s in seconds]
        if not us:
            return
        self._n += len(us)
        total = self._sum
        for u in us:  # one addition after the other, as add_s adds them
            total += u
        self._sum = total
        top = max(us)
        if top > self._max:
            self._max = top
        if self._bins is not None:
            for u in us:
                self._bin(u)
            return
        self.values.extend(us)
        if len(self.values) >= EXACT_VALUES:
            self._to_bins()

    def _to_bins(self) -> None:
        """The kept values into the histogram (:data:`EXACT_VALUES` reached)."""
        self._bins = {}
        for v in self.values:
            self._bin(v)
        self.values = []

    def _bin(self, us: float) -> None:
        k = int(math.floor(math.log(max(us, _FLOOR_US)) / _LOG_STEP))
        bins = self._bins
        bins[k] = bins.get(k, 0) + 1

    @property
    def count(self) -> int:
        """Durations recorded."""
        return self._n

    def total_s(self) -> float:
        """The sum of the durations [s]."""
        return self._sum * 1e-6

    def summary(self) -> dict[str, float]:
        """count, mean, p50, p99, max [us] (nearest-rank percentiles)."""
        n = self._n
        if not n:
            return {"count": 0}
        if self._bins is None:
            v = sorted(self.values)

            def pct(p: float) -> float:
                return v[min(n - 1, max(0, int(math.ceil(p / 100.0 * n)) - 1))]

            mean = math.fsum(v) / n
        else:
            keys = sorted(self._bins)

            def pct(p: float) -> float:
                rank = min(n, max(1, int(math.ceil(p / 100.0 * n))))
                seen = 0
                for k in keys:
                    seen += self._bins[k]
                    if seen >= rank:
                        return min(math.exp((k + 0.5) * _LOG_STEP), self._max)
                return self._max

            mean = self._sum / n
        return {"count": n, "mean_us": round(mean, 1), "p50_us": round(pct(50), 1),
                "p99_us": round(pct(99), 1), "max_us": round(self._max, 1)}
