"""The plant's cycle counter as a time base: which step of PLANT_AccelAxle.CycleCounter is a new cycle.

The lockstep ECU takes its time from the counter, the ECU app decides from it which plant
cycle a command answers, the run's logger stamps the log with it, and the run's integrity
verdict counts plant cycles with it. A hostile sender can put any counter on the bus with a
correct CRC, so a counter is a *claim* to be checked, not a new time base. One rule, used by
all of them (:class:`ecu.drive.CycleClock` for the lockstep driver, node, replay and
in-process runs, :class:`ecu.app.EcuApp`, ``tools/sil/logger.py``'s stamper and
``tools/verdicts/integrity.py``), so they cannot drift apart:

- a step of 1..``max_step(n)`` cycles ahead of the last cycle answered is a new cycle (a step
  of ``d`` means ``d - 1`` lost frames). ``max_step(n) =`` :data:`MAX_CYCLE_STEP` ``+ n``
  where ``n`` is the number of PLANT_AccelBody frames heard since the last cycle taken (E2E
  CRC correct and an alive counter other than the previous body frame's counted,
  :class:`BodyTally`): the plant's other per-cycle frame (sent every cycle, before the axle
  frame) counts the cycles the axle frame missed. 64 cycles are 128 ms, more than the
  receive deadline of 20 ms, so 64 alone covers any gap of lost frames that has not timed
  the input out; the body frames extend it for an axle outage of any length while the plant
  goes on (corrupt axle CRCs for 100 cycles: 100 body frames heard, the returning counter
  is last + 101, within 64 + 101). Without them a lockstep ECU that never falls silent (the
  body and speed frames keep coming) refused every later axle frame as a jump, forever;
- the same counter again (REPEAT) is the same cycle: a duplicate, or a second sender when the
  payload differs;
- a counter behind (STALE, up to half the counter's range back) is an old frame replayed or
  delayed: refused, never a step back in time;
- farther ahead (JUMP) is refused: one forged frame with the counter +900 must not move
  time by 1.8 s (with the one body frame of its cycle heard, 65 is the most it may step);
  a burst of ``k`` forged body frames widens the step by ``k`` cycles, no more: a forger
  must send a body frame per cycle it wants to move the clock, and the app still refuses
  those frames' data as a second sender's;
- cycles the ECU answered alone (no plant frame for 1.5 cycles: it stands for the cycles it
  assumes the plant is in) count as answered: a frame for one of them is LATE, refused, not
  a fault.

Only after a silence, no cycle taken for at least the input's receive deadline (a plant that
was lost and restarted from 0, or came back after a hub outage), may any counter start a new
time base (:func:`is_silence`); the callers measure the silence in their own time.
"""

from __future__ import annotations

import enum

__all__ = ["MAX_CYCLE_STEP", "CounterStep", "BodyTally", "max_step", "step_of", "is_silence"]

#: largest forward step of the cycle counter taken as lost frames [cycles] (128 ms at 2 ms)
MAX_CYCLE_STEP = 64
_WRAP = 0x10000
_HALF = 0x8000


class CounterStep(enum.IntEnum):
    """What a new counter is relative to the last cycle taken."""

    NEXT = 0  #: 1..max_step(bodies) ahead of the last cycle answered: a new cycle
    REPEAT = 1  #: the last cycle answered on a plant frame, again
    STALE = 2  #: behind it: an old cycle
    JUMP = 3  #: further ahead than max_step(bodies)
    LATE = 4  #: a cycle the ECU answered alone (after the last plant frame): too late


_NEXT = CounterStep.NEXT


def max_step(bodies: int = 0) -> int:
    """Largest forward step [cycles] taken as lost frames with ``bodies`` PLANT_AccelBody frames
    heard since the last cycle taken (below half the counter's range: never a step back)."""
    return min(MAX_CYCLE_STEP + max(int(bodies), 0), _HALF - 1)


class BodyTally:
    """PLANT_AccelBody frames heard since the last cycle taken (the ``bodies`` of :func:`step_of`).

    A frame counts when its E2E CRC is correct (the caller checks) and its alive counter is
    not the previous counted frame's: a repeated frame stands for no new cycle.

    Attributes
    ----------
    heard : int
        Body frames counted since power-on (monotonic).
    """

    def __init__(self) -> None:
        self.heard = 0
        #: :attr:`heard` when the last cycle was taken
        self.taken_at = 0
        self._last_alive: int | None = None

    def hear(self, alive_counter: int) -> None:
        """One CRC-correct body frame with this E2E alive counter."""
        if alive_counter != self._last_alive:
            self._last_alive = alive_counter
            self.heard += 1

    def since_taken(self, heard: int | None = None) -> int:
        """Body frames counted since the last cycle taken (up to ``heard``, default all)."""
        return (self.heard if heard is None else heard) - self.taken_at

    def taken(self, heard: int | None = None) -> None:
        """A cycle was taken (after ``heard`` body frames, default all): the count starts again."""
        self.taken_at = self.heard if heard is None else heard


def step_of(counter: int, last: int, alone: int = 0, bodies: int = 0) -> tuple[CounterStep, int]:
    """``(kind, delta)`` of ``counter``; ``delta`` is its step ahead of the last cycle answered.

    Parameters
    ----------
    counter : int
        The new counter, 0..65535.
    last : int
        The counter of the last cycle answered on a plant frame, 0..65535.
    alone : int
        Cycles answered alone since (each stands for the next counter), >= 0.
    bodies : int
        PLANT_AccelBody frames heard since the last cycle taken (:class:`BodyTally`), >= 0.
    """
    answered = (last + alone) % _WRAP
    d = (counter - answered) % _WRAP
    if d == 0 and alone == 0:
        return CounterStep.REPEAT, 0
    # max_step(bodies) >= MAX_CYCLE_STEP: the common step of 1 needs no call
    if 0 < d and (d <= MAX_CYCLE_STEP or d <= max_step(bodies)):
        return _NEXT, d
    if d == 0 or _WRAP - d < alone:  # in (last, answered]: answered alone
        return CounterStep.LATE, d
    if d >= _HALF:
        return CounterStep.REPEAT if counter == last else CounterStep.STALE, d
    return CounterStep.JUMP, d


def is_silence(quiet_ns: int, deadline_ns: int) -> bool:
    """True when no cycle was taken for ``quiet_ns`` >= ``deadline_ns`` (the input's receive
    deadline, e.g. ``EcuConfig.sensor_timeout_ns``): any counter may then start a new base."""
    return quiet_ns >= deadline_ns
