"""Road-change detection of the road classifier: a two-sided CUSUM on per-segment estimates.

A long window (180 m on the axle) is the most accurate estimate while the road stays the
same, and the slowest to notice that it has not: after a change it holds old road for a
whole window. At each hop the pipeline (:mod:`ecu.classifier.pipeline`) also fits the
newest Welch segment alone (one segment, ~55-70 m of road, one pass with the table of the
long window's level) and hands :class:`ChangeDetector` the deviation ``d`` of that
one-segment log10 Gd(n0) from the long window's estimate of the previous hop (before the
segment was added), in LSB 2^-10 decades. The two-sided CUSUM

    g+ = max(0, g+ + d - k),   g- = max(0, g- - d - k)

fires when either sum exceeds ``h``; ``k`` (drift) is about half the smallest change worth
seeing quickly minus the one-segment spread, ``h`` (threshold) sets how much evidence a
change needs (docs/model.md#change-detection). When it fires the pipeline drops every
segment but the newest ``change_keep_segments`` from its window, so the estimate is made
again on the new road only: provisionally from the first one or two segments, then by the
long window as it refills.

The state machine is shared by both kernel sets, so back-to-back tests compare the
deviations (integer on the ECU, float on the reference) and not two readings of the rule.
The ECU's deviations are integers and so is its state (int32 sums); the float reference
feeds float deviations through the same code.
"""

from __future__ import annotations


class ChangeDetector:
    """Two-sided CUSUM of per-segment deviations (module docstring).

    Parameters
    ----------
    drift_q10 : int
        ``k``: deviation subtracted per segment [LSB 2^-10 decades].
    threshold_q10 : int
        ``h``: a sum above this fires [LSB 2^-10 decades].

    Attributes
    ----------
    pos_q10, neg_q10 : int or float
        The upward and downward sums (>= 0).
    fired : int
        Detections since construction (diagnostic counter).
    """

    __slots__ = ("drift_q10", "threshold_q10", "pos_q10", "neg_q10", "fired")

    def __init__(self, drift_q10: int, threshold_q10: int) -> None:
        self.drift_q10 = int(drift_q10)
        self.threshold_q10 = int(threshold_q10)
        self.pos_q10: int | float = 0
        self.neg_q10: int | float = 0
        self.fired = 0

    def reset(self) -> None:
        """Both sums to zero (a new reference; the counter stays)."""
        self.pos_q10 = 0
        self.neg_q10 = 0

    def step(self, dev_q10: int | float) -> bool:
        """Add one segment's deviation; True (and both sums reset) when a change is detected."""
        self.pos_q10 = max(0, self.pos_q10 + dev_q10 - self.drift_q10)
        self.neg_q10 = max(0, self.neg_q10 - dev_q10 - self.drift_q10)
        if self.pos_q10 > self.threshold_q10 or self.neg_q10 > self.threshold_q10:
            self.fired += 1
            self.reset()
            return True
        return False
