"""Gap tolerance of the road classifier input: hold the last valid sample across short gaps.

On a loaded host (realtime SIL) or a real bus, a control cycle now and then has no valid
acceleration sample (frame late, lost or failing its checks). Restarting the 180-360 m
window on every such cycle means a busy system never completes a window. An ECU instead
repeats (holds) the last valid sample for a few cycles and counts it: a zero-order hold of
up to ``hold_max_cycles`` cycles (5 cycles = 10 ms) is a small, counted error on a spectrum
whose fit band ends at 39-80 Hz; a longer outage restarts the window as before.

:class:`SampleHold` is the integer state machine of the one pipeline (whichever kernels it
runs), so back-to-back tests compare numerics and not two readings of the rule.
"""

from __future__ import annotations


class SampleHold:
    """Zero-order hold of the last valid raw sample over at most ``max_cycles`` missing cycles.

    Parameters
    ----------
    max_cycles : int
        Longest run of consecutive missing cycles that is bridged (0: none, every missing
        sample is an outage).

    Attributes
    ----------
    held_total : int
        Samples held since construction (diagnostic counter).
    outages : int
        Gaps longer than ``max_cycles`` (each restarts the classifier window).
    """

    __slots__ = ("max_cycles", "_last", "_run", "held_total", "outages")

    def __init__(self, max_cycles: int) -> None:
        self.max_cycles = int(max_cycles)
        self._last: int | None = None
        self._run = 0
        self.held_total = 0
        self.outages = 0

    def reset(self) -> None:
        """Forget the last sample (after a restart nothing may be held); counters stay."""
        self._last = None
        self._run = 0

    def take(self, acc_raw: int) -> None:
        """A valid sample arrived: remember it and end any gap."""
        self._last = acc_raw
        self._run = 0

    def repeat(self) -> int | None:
        """A missing cycle: the sample to use (the held one), or None for an outage.

        None when nothing valid was seen since the last reset, or when this cycle would make
        the gap longer than ``max_cycles``; an outage also forgets the held sample, so the
        gap stays an outage until a valid sample arrives.
        """
        if self._last is None:
            return None
        if self._run >= self.max_cycles:
            self.outages += 1
            self.reset()
            return None
        self._run += 1
        self.held_total += 1
        return self._last
