"""Where on the road the vehicle is, and the true level there (for frames and scoring)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from plant.road import RoadSegment


class RoadTruth:
    """The scenario's road segments by position: true level and log10 Gd(n0) under the front axle.

    Parameters
    ----------
    segments : sequence of RoadSegment
        In driving order.

    Attributes
    ----------
    starts_m : ndarray
        Start of each segment [m] (the first at 0).
    levels : list of int
        True level code of each segment.
    log_gd : list of float
        log10 of each segment's effective Gd(n0) [log10(m^3)].
    """

    def __init__(self, segments: Sequence[RoadSegment]) -> None:
        self.segments = tuple(segments)
        self.starts_m = np.concatenate(([0.0], np.cumsum([s.length_m for s in self.segments])[:-1]))
        self.levels = [s.true_level for s in self.segments]
        self.log_gd = [math.log10(s.effective_gd_n0_m3) for s in self.segments]
        self._starts = self.starts_m.tolist()
        self._i = 0

    def reset(self) -> None:
        """Back to the first segment."""
        self._i = 0

    def segment_index(self, x_m: float) -> int:
        """Segment under the front axle; the position only moves forward, so walk from the last."""
        i = self._i
        starts = self._starts
        if x_m < starts[i]:  # after reset() or a position behind (lead-in): search again
            i = 0
        n = len(starts)
        while i + 1 < n and x_m >= starts[i + 1]:
            i += 1
        self._i = i
        return i

    def window_truth(self, x_end_m: float, window_m: float) -> int | None:
        """True level of the road window ``[x_end - window, x_end]``; None if it spans two levels."""
        lo = max(x_end_m - window_m, 0.0)
        i0 = int(np.searchsorted(self.starts_m, lo, side="right") - 1)
        i1 = int(np.searchsorted(self.starts_m, x_end_m, side="left") - 1)
        i0, i1 = max(i0, 0), max(i1, 0)
        levels = set(self.levels[i0:i1 + 1])
        return levels.pop() if len(levels) == 1 else None

    def level_at(self, x_m: float) -> int:
        """True level of the road at ``x_m`` (the segment under the front axle)."""
        seg = int(np.searchsorted(self.starts_m, x_m, side="right") - 1)
        return self.levels[min(max(seg, 0), len(self.segments) - 1)]
