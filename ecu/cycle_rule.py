"""The plant's cycle counter as a time base: which step of PLANT_AccelAxle.CycleCounter is a new cycle.

The lockstep ECU takes its time from the counter, the ECU app decides from it which plant
cycle a command answers, and the run's logger stamps the log with it. A hostile sender can
put any counter on the bus with a correct CRC, so a counter is a *claim* to be checked, not a
new time base. One rule, used by all three (:class:`ecu.drive.CycleClock`,
:class:`ecu.app.EcuApp`, ``tools/sil/logger.py``'s stamper), so they cannot drift apart:

- a step of 1..:data:`MAX_CYCLE_STEP` cycles ahead of the last cycle answered is a new cycle
  (a step of ``d`` means ``d - 1`` lost frames; 64 cycles are 128 ms, more than a receive
  deadline of 20 ms, so a real gap that long has timed the input out first). Cycles the ECU
  answered alone (no plant frame for 1.5 cycles: it stands for the cycles it assumes the
  plant is in) count as answered: a frame for one of them is LATE, refused, not a fault;
- the same counter again (REPEAT) is the same cycle: a duplicate, or a second sender when the
  payload differs;
- a counter behind (STALE, up to half the counter's range back) is an old frame replayed or
  delayed: refused, never a step back in time;
- farther ahead (JUMP) is refused: one forged frame with the counter +900 must not move
  time by 1.8 s.

Only after a silence, no cycle taken for at least the input's receive deadline (a plant that
was lost and restarted from 0, or came back after a hub outage), may any counter start a new
time base (:func:`is_silence`); the callers measure the silence in their own time.
"""

from __future__ import annotations

import enum

__all__ = ["MAX_CYCLE_STEP", "CounterStep", "step_of", "is_silence"]

#: largest forward step of the cycle counter taken as lost frames [cycles] (128 ms at 2 ms)
MAX_CYCLE_STEP = 64
_WRAP = 0x10000
_HALF = 0x8000


class CounterStep(enum.IntEnum):
    """What a new counter is relative to the last cycle taken."""

    NEXT = 0  #: 1..MAX_CYCLE_STEP ahead of the last cycle answered: a new cycle
    REPEAT = 1  #: the last cycle answered on a plant frame, again
    STALE = 2  #: behind it: an old cycle
    JUMP = 3  #: further ahead than MAX_CYCLE_STEP
    LATE = 4  #: a cycle the ECU answered alone (after the last plant frame): too late


def step_of(counter: int, last: int, alone: int = 0) -> tuple[CounterStep, int]:
    """``(kind, delta)`` of ``counter``; ``delta`` is its step ahead of the last cycle answered.

    Parameters
    ----------
    counter : int
        The new counter, 0..65535.
    last : int
        The counter of the last cycle answered on a plant frame, 0..65535.
    alone : int
        Cycles answered alone since (each stands for the next counter), >= 0.
    """
    answered = (last + alone) % _WRAP
    d = (counter - answered) % _WRAP
    if d == 0 and alone == 0:
        return CounterStep.REPEAT, 0
    if 0 < d <= MAX_CYCLE_STEP:
        return CounterStep.NEXT, d
    if d == 0 or _WRAP - d < alone:  # in (last, answered]: answered alone
        return CounterStep.LATE, d
    if d >= _HALF:
        return CounterStep.REPEAT if counter == last else CounterStep.STALE, d
    return CounterStep.JUMP, d


def is_silence(quiet_ns: int, deadline_ns: int) -> bool:
    """True when no cycle was taken for ``quiet_ns`` >= ``deadline_ns`` (the input's receive
    deadline, e.g. ``EcuConfig.sensor_timeout_ns``): any counter may then start a new base."""
    return quiet_ns >= deadline_ns
