"""Timing statistics of a node's loop: durations of one kind, summarised in microseconds."""

from __future__ import annotations

import math


class Timings:
    """Durations of one kind (per cycle), kept as floats in microseconds."""

    def __init__(self) -> None:
        self.values: list[float] = []

    def add_s(self, seconds: float) -> None:
        """Record one duration [s]."""
        self.values.append(seconds * 1e6)

    def summary(self) -> dict[str, float]:
        """count, mean, p50, p99, max [us] (nearest-rank percentiles)."""
        v = sorted(self.values)
        n = len(v)
        if not n:
            return {"count": 0}

        def pct(p: float) -> float:
            return v[min(n - 1, max(0, int(math.ceil(p / 100.0 * n)) - 1))]

        return {"count": n, "mean_us": round(math.fsum(v) / n, 1), "p50_us": round(pct(50), 1),
                "p99_us": round(pct(99), 1), "max_us": round(v[-1], 1)}
