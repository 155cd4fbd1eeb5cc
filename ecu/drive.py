"""How a stream of received frames becomes ECU app steps in lockstep mode (pure).

The ECU node (:mod:`ecu.node`) and the log replay (``cdc-sil replay``) must call
:meth:`ecu.app.EcuApp.step` with the same frames and the same ``t_ns``, or the replay cannot
reproduce the commands of a recorded run byte for byte. This module is that rule, without a
bus or a clock:

- received frames wait in a pending list, in arrival order;
- a *trigger* (PLANT_AccelAxle, 11-bit ID, not an error frame, the DBC length, a correct E2E
  CRC) steps the app with the pending frames including the trigger; a corrupt or short axle
  frame never triggers (it is still handed to the app with the next step, which counts it);
- ``t_ns`` is the plant's uint16 cycle counter, unwrapped by :class:`CycleClock`, times the
  cycle; a counter that runs back or jumps by more than :data:`MAX_COUNTER_JUMP` (a
  restarted plant) moves time on by one cycle, so time never runs backwards; a repeated
  counter (a duplicated frame) keeps the time, and a stale copy that is followed by the old
  sequence again is taken back as a stale frame, not a restart (else every stale or
  masquerading axle frame would make the ECU's time jump ahead by the copy's age and trip
  its deadlines: found by ``cdc-sil fuzz``);
- the app's time must strictly increase: a ``t_ns`` not after the previous step's becomes
  previous + 1 ns;
- of the app's output, every frame but ECU_DamperCmd goes out first and the command last
  (:func:`send_order`), so on the bus the command closes the cycle.

What a log cannot hold: steps the node takes on wall-clock time without a trigger (the plant
lost for ``peer_timeout_s``, see :meth:`LockstepDriver.free_run`), and the realtime mode's
``t_ns`` from ``time.monotonic_ns()``.
"""

from __future__ import annotations

from typing import Protocol, Sequence

from dbc import FRAME_IDS, MSG_ACCEL_AXLE, MSG_DAMPER_CMD
from dbc.frame import Frame

#: default control cycle [ns] (the node's CYCLE_NS)
CYCLE_NS = 2_000_000
#: a cycle counter step larger than this is a restart, not lost frames
MAX_COUNTER_JUMP = 1000


class EcuAppLike(Protocol):
    def step(self, t_ns: int, frames: Sequence[Frame]) -> list[Frame]: ...


class CycleClock:
    """Simulated time [ns] from the plant's uint16 cycle counter; never runs backwards."""

    def __init__(self, cycle_ns: int = CYCLE_NS) -> None:
        self.cycle_ns = int(cycle_ns)
        self.cycles = -1
        self._last: int | None = None
        self._resume: tuple[int, int] | None = None  # (counter, cycles) before a supposed restart
        self.restarts = 0
        self.stale = 0

    def t_ns(self, counter: int) -> int:
        """Time of the cycle whose PLANT_AccelAxle carries ``counter``."""
        if self._last is None:
            self.cycles = 0 if self.cycles < 0 else self.cycles + 1
            self._resume = None
        else:
            delta = (counter - self._last) & 0xFFFF
            resume, self._resume = self._resume, None
            if delta == 0:  # a duplicate of the last trigger: the same cycle
                self.stale += 1
                return self.cycles * self.cycle_ns
            if resume is not None:
                d_old = (counter - resume[0]) & 0xFFFF
                if 1 <= d_old <= MAX_COUNTER_JUMP and not 1 <= delta <= d_old:
                    # the old sequence goes on: the frame before was stale, not a restart
                    self.cycles = resume[1] + d_old
                    self.restarts -= 1
                    self.stale += 1
                    self._last = counter
                    return self.cycles * self.cycle_ns
            if 1 <= delta <= MAX_COUNTER_JUMP:
                self.cycles += delta
            else:  # backwards or a far jump: the plant restarted (or a stale copy, see above)
                self._resume = (self._last, self.cycles)
                self.cycles += 1
                self.restarts += 1
        self._last = counter
        return self.cycles * self.cycle_ns

    def free_run(self) -> int:
        """One cycle on without a plant frame (the plant is lost); forgets the counter."""
        self.cycles += 1
        self._last = None
        return self.cycles * self.cycle_ns


class TriggerRule:
    """Which received frame starts an ECU step, and the cycle counter it carries."""

    def __init__(self, db=None) -> None:
        from dbc import e2e
        from dbc.codec import RawCodec

        self._axle = RawCodec(db)[MSG_ACCEL_AXLE]
        self._axle_id = FRAME_IDS[MSG_ACCEL_AXLE]
        self._length = self._axle.length
        self._data_id = e2e.DATA_IDS[MSG_ACCEL_AXLE]
        self._check_crc = e2e.check_crc
        self._i_counter = self._axle.index("CycleCounter")

    def is_trigger(self, f: Frame) -> bool:
        """True for a PLANT_AccelAxle of the right length with a correct E2E CRC."""
        return (f.can_id == self._axle_id and not f.is_extended_id and not f.is_error_frame
                and len(f.data) == self._length and self._check_crc(self._data_id, f.data))

    def counter(self, f: Frame) -> int:
        """CycleCounter of a trigger frame."""
        return self._axle.decode_raw(f.data)[self._i_counter]


def send_order(frames: list[Frame], cmd_id: int = FRAME_IDS[MSG_DAMPER_CMD]) -> list[Frame]:
    """The app's output in bus order: everything else first, ECU_DamperCmd last (stable)."""
    if len(frames) <= 1:
        return frames
    return [f for f in frames if f.can_id != cmd_id] + [f for f in frames if f.can_id == cmd_id]


class LockstepDriver:
    """Feeds an ECU app from received frames exactly as the lockstep ECU node does.

    Parameters
    ----------
    app : object with ``step(t_ns, frames) -> frames``
    cycle_ns : int
        Control cycle [ns] of the cycle clock.
    db : cantools Database, optional

    Attributes
    ----------
    steps : int
        App steps so far.
    last_t_ns : int
        ``t_ns`` of the last step (-1 before the first).
    """

    def __init__(self, app: EcuAppLike, *, cycle_ns: int = CYCLE_NS, db=None) -> None:
        self.app = app
        self.clock = CycleClock(cycle_ns)
        self.rule = TriggerRule(db)
        self.pending: list[Frame] = []
        self.steps = 0
        self.last_t_ns = -1

    def step_at(self, t_ns: int, frames: list[Frame]) -> list[Frame]:
        """Step the app at ``t_ns`` (made strictly increasing); output in :func:`send_order`."""
        if t_ns <= self.last_t_ns:
            t_ns = self.last_t_ns + 1
        self.last_t_ns = t_ns
        self.steps += 1
        return send_order(self.app.step(t_ns, frames))

    def push(self, frame: Frame) -> list[Frame] | None:
        """Take one received frame; the app's output if it triggered a step, else None."""
        self.pending.append(frame)
        if not self.rule.is_trigger(frame):
            return None
        frames, self.pending = self.pending, []
        return self.step_at(self.clock.t_ns(self.rule.counter(frame)), frames)

    def free_run(self) -> list[Frame]:
        """A step without a trigger (the node's plant-lost cycle) with the pending frames."""
        frames, self.pending = self.pending, []
        return self.step_at(self.clock.free_run(), frames)
