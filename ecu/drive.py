"""How a stream of received frames becomes ECU app steps in lockstep mode (pure).

The ECU node (:mod:`ecu.node`) and the log replay (``cdc-sil replay``) must call
:meth:`ecu.app.EcuApp.step` with the same frames and the same ``t_ns``, or the replay cannot
reproduce the commands of a recorded run byte for byte. This module is that rule, without a
bus or a clock:

- each received frame goes once through the app's receive front end (``app.receive``, a
  :class:`dbc.intake.FrameIntake`: kind, E2E length and CRC check, named fields), and the
  record waits in a pending list, in arrival order; the app later consumes these records
  (``app.step_received``), so no frame is CRC-checked or decoded twice;
- a *trigger* (PLANT_AccelAxle, 11-bit ID, not an error frame, the DBC length, a correct E2E
  CRC) steps the app with the pending frames including the trigger; a corrupt or short axle
  frame never triggers (it is still handed to the app with the next step, which counts it);
- ``t_ns`` is the plant's uint16 cycle counter, unwrapped by :class:`CycleClock`, times the
  cycle, by the rule of :mod:`ecu.cycle_rule`: a counter 1..64 ahead is a new cycle; a
  repeated, stale (behind) or jumping (further ahead) counter is no cycle at all: the frame
  does not trigger, it waits with the pending frames and the app refuses and counts it with
  the next step. The largest step taken as lost frames grows by one per PLANT_AccelBody
  heard since the last cycle taken (E2E-valid, a fresh alive counter: the clock's
  :class:`ecu.cycle_rule.BodyTally`), so an axle outage of any length while the plant goes on
  ends at the first valid axle frame after it. Time never runs back and a forged counter
  never moves it by more than the body frames heard. Only after a
  silence (the node stepping alone, :meth:`LockstepDriver.free_run`, for at least the app's
  axle deadline) may any counter start a new time base, one cycle on: a restarted plant;
- the pending frames are bounded (:data:`MAX_PENDING_RECORDS`): while no trigger is taken
  (an axle outage) the oldest half is dropped each time the bound is reached and counted
  (:attr:`LockstepDriver.pending_dropped`); the app then counts fewer faults of the outage,
  and its cycle rule still takes the returning cycle (the clock's step of more than
  :data:`MAX_CYCLE_STEP` cycles is longer than the app's axle deadline: a silence to it);
- the app's time must strictly increase: a ``t_ns`` not after the previous step's becomes
  previous + 1 ns;
- of the app's output, every frame but ECU_DamperCmd goes out first and the command last
  (:func:`send_order`), so on the bus the command closes the cycle.

What a log cannot hold: steps the node takes on wall-clock time without a trigger (the plant
lost for ``peer_timeout_s``, see :meth:`LockstepDriver.free_run`), and the realtime mode's
``t_ns`` from ``time.monotonic_ns()``.
"""

from __future__ import annotations

from typing import Callable, Protocol, Sequence

from dbc import FRAME_IDS, MSG_ACCEL_AXLE, MSG_ACCEL_BODY, MSG_DAMPER_CMD, MSG_DAMPER_CMD_SECURED
from dbc.e2e import E2EStatus
from dbc.frame import Frame
from dbc.intake import FrameIntake, Received
from ecu.cycle_rule import MAX_CYCLE_STEP, BodyTally, CounterStep, is_silence, step_of

#: default control cycle [ns] (the node's CYCLE_NS)
CYCLE_NS = 2_000_000
#: a cycle counter step larger than this, plus the body frames heard, is no new cycle (:mod:`ecu.cycle_rule`)
MAX_COUNTER_JUMP = MAX_CYCLE_STEP
#: default silence before a new time base [ns]: the ECU's axle deadline (EcuConfig.sensor_timeout_ns)
SILENCE_NS = 20_000_000
#: most received records waiting for a trigger (the frames of 256 plant cycles of 4 frames);
#: beyond it the oldest half is dropped and counted
MAX_PENDING_RECORDS = 1024


class EcuAppLike(Protocol):
    """An ECU app: ``step(t_ns, frames) -> frames``.

    :class:`ecu.app.EcuApp` also offers ``receive(frame) -> Received`` and
    ``step_received(t_ns, records) -> frames``, which the driver uses so that each frame is
    checked and decoded once; an app with ``step`` only (a test double) gets the driver's
    own front end and the frames themselves.
    """

    def step(self, t_ns: int, frames: Sequence[Frame]) -> list[Frame]: ...


class CycleClock:
    """Simulated time [ns] from the plant's uint16 cycle counter (:mod:`ecu.cycle_rule`).

    Parameters
    ----------
    cycle_ns : int
        Control cycle [ns].
    silence_ns : int
        Cycles stepped without the plant (:meth:`free_run`) for at least this long [ns] let
        the next counter start a new time base (a restarted or returning plant).

    Attributes
    ----------
    cycles : int
        Cycles since the first frame (-1 before it).
    restarts : int
        New time bases taken after a silence.
    repeats, stale, jumps : int
        Counters refused: the same cycle again, an older one, one too far ahead.
    bodies : BodyTally
        PLANT_AccelBody frames heard since the last cycle taken (:meth:`hear_body`): each
        widens the step taken as lost frames by one cycle (:func:`ecu.cycle_rule.max_step`).
    """

    def __init__(self, cycle_ns: int = CYCLE_NS, silence_ns: int = SILENCE_NS) -> None:
        self.cycle_ns = int(cycle_ns)
        self.silence_ns = int(silence_ns)
        self.cycles = -1
        self._last: int | None = None
        self._alone = 0  # cycles stepped without the plant since the last counter taken
        self._gap = False  # the node was off the bus since the last counter taken
        self.restarts = 0
        self.repeats = 0
        self.stale = 0
        self.jumps = 0
        self.late = 0
        self.bodies = BodyTally()

    def hear_body(self, alive_counter: int) -> None:
        """A PLANT_AccelBody with a correct E2E CRC and this alive counter was received."""
        self.bodies.hear(alive_counter)

    def _rebase(self) -> bool:
        return self._last is None or self._gap or is_silence(self._alone * self.cycle_ns, self.silence_ns)

    def bus_gap(self) -> None:
        """The node was off the bus (its connection lost and reopened): what the plant sent
        meanwhile was missed, a silence however short the node's own count of it, so the next
        counter may start a new time base."""
        self._gap = True

    def accepts(self, counter: int) -> bool:
        """True if :meth:`t_ns` would take ``counter`` as a new cycle (no state changes)."""
        return self._rebase() or step_of(counter, self._last, self._alone,
                                         self.bodies.since_taken())[0] is CounterStep.NEXT

    def t_ns(self, counter: int) -> int | None:
        """Time of the cycle whose PLANT_AccelAxle carries ``counter``; None if it is no new cycle."""
        last = self._last
        if last is None and self.cycles < 0:
            self.cycles = 0
        elif last is None or self._gap or is_silence(self._alone * self.cycle_ns, self.silence_ns):  # _rebase
            self.cycles += 1  # a new time base, one cycle on: time never runs back
            self.restarts += 1
        else:
            bodies = self.bodies
            kind, delta = step_of(counter, last, self._alone, bodies.heard - bodies.taken_at)
            if kind is not CounterStep.NEXT:
                if kind is CounterStep.REPEAT:
                    self.repeats += 1
                elif kind is CounterStep.STALE:
                    self.stale += 1
                elif kind is CounterStep.LATE:
                    self.late += 1
                else:
                    self.jumps += 1
                return None
            self.cycles += delta
        self._last = counter
        self._alone = 0
        self._gap = False
        bodies = self.bodies
        bodies.taken_at = bodies.heard  # bodies.taken(), inlined
        return self.cycles * self.cycle_ns

    def rebase(self, counter: int) -> int:
        """Take ``counter`` as a new time base, one cycle on, whatever the rule says (a reader
        of the log that sees the ECU take it: ``tools/sil/logger.py``)."""
        self.cycles = max(self.cycles, 0) + 1 if self._last is not None else max(self.cycles, 0)
        self.restarts += self._last is not None
        self._last = counter
        self._alone = 0
        self._gap = False
        self.bodies.taken()
        return self.cycles * self.cycle_ns

    def free_run(self) -> int:
        """One cycle on without a plant frame (the plant is lost); it stands for the next counter."""
        self.cycles += 1
        self._alone += 1
        return self.cycles * self.cycle_ns


_OK = E2EStatus.OK


class TriggerRule:
    """Which received frame starts an ECU step, and the cycle counter it carries.

    It reads the :class:`dbc.intake.Received` record of the frame (checked once, where it
    entered): a consumed PLANT_AccelAxle whose length and CRC are right.
    """

    def __init__(self, axle_id: int = FRAME_IDS[MSG_ACCEL_AXLE], body_id: int = FRAME_IDS[MSG_ACCEL_BODY]) -> None:
        self.axle_id = axle_id
        self.body_id = body_id

    def body_alive(self, rx: Received) -> int | None:
        """The E2E alive counter of a PLANT_AccelBody with a correct CRC, else None."""
        if rx.integrity is _OK and rx.can_id == self.body_id and rx.fields is not None:
            return rx.fields.E2E_Counter
        return None

    def is_trigger(self, rx: Received) -> bool:
        """True for a PLANT_AccelAxle data frame of the right length with a correct E2E CRC.

        Whether it starts a cycle is the clock's decision (:meth:`LockstepDriver.accepts`).
        """
        return rx.integrity is _OK and rx.can_id == self.axle_id

    @staticmethod
    def counter(rx: Received) -> int:
        """CycleCounter of a trigger frame."""
        return rx.fields.CycleCounter


_CMD_IDS = frozenset({FRAME_IDS[MSG_DAMPER_CMD], FRAME_IDS[MSG_DAMPER_CMD_SECURED]})


def send_order(frames: list[Frame], cmd_ids: frozenset[int] = _CMD_IDS) -> list[Frame]:
    """The app's output in bus order: everything else first, the command (ECU_DamperCmd or its
    SecOC variant) last (stable)."""
    if len(frames) <= 1:
        return frames
    return [f for f in frames if f.can_id not in cmd_ids] + [f for f in frames if f.can_id in cmd_ids]


class LockstepDriver:
    """Feeds an ECU app from received frames exactly as the lockstep ECU node does.

    Parameters
    ----------
    app : EcuAppLike
        With ``receive`` and ``step_received`` (:class:`ecu.app.EcuApp`) the driver steps it
        with the records of its own front end; with ``step`` only, with the frames.
    cycle_ns : int
        Control cycle [ns] of the cycle clock.
    db : cantools Database, optional
        The matrix of the driver's own front end (an app with ``step`` only).

    Attributes
    ----------
    steps : int
        App steps so far.
    last_t_ns : int
        ``t_ns`` of the last step (-1 before the first).
    pending_dropped : int
        Received records dropped unstepped: the oldest, while more than
        :data:`MAX_PENDING_RECORDS` waited for a trigger.
    """

    def __init__(self, app: EcuAppLike, *, cycle_ns: int = CYCLE_NS, db=None) -> None:
        self.app = app
        # the silence that allows a new time base is the app's own axle deadline, so the
        # driver and the app (:mod:`ecu.cycle_rule`) take a restarted plant at the same frame
        cfg = getattr(app, "config", None)
        self.clock = CycleClock(cycle_ns, int(getattr(cfg, "sensor_timeout_ns", SILENCE_NS)))
        self.rule = TriggerRule()
        self._axle_id, self._body_id = self.rule.axle_id, self.rule.body_id
        receive = getattr(app, "receive", None)
        step_received = getattr(app, "step_received", None)
        if receive is None or step_received is None:  # an app with step() only
            from dbc.codec import RawCodec

            receive = FrameIntake(RawCodec(db), (MSG_ACCEL_AXLE, MSG_ACCEL_BODY))

            def step_received(t_ns: int, received: Sequence[Received]) -> list[Frame]:
                return app.step(t_ns, [r.frame for r in received])
        #: the front end: one received frame -> its checked and decoded record
        self.receive: Callable[[Frame], Received] = receive
        self._step_received = step_received
        self.pending: list[Received] = []
        self.pending_dropped = 0
        self.steps = 0
        self.last_t_ns = -1

    def step_at(self, t_ns: int, received: list[Received]) -> list[Frame]:
        """Step the app at ``t_ns`` (made strictly increasing) with records of :attr:`receive`;
        output in :func:`send_order`."""
        if t_ns <= self.last_t_ns:
            t_ns = self.last_t_ns + 1
        self.last_t_ns = t_ns
        self.steps += 1
        return send_order(self._step_received(t_ns, received))

    def push(self, frame: Frame) -> list[Frame] | None:
        """Take one received frame; the app's output if it triggered a step, else None."""
        return self.push_received(self.receive(frame))

    def accepts(self, rx: Received) -> bool:
        """True if ``rx`` would trigger a step: a trigger frame whose counter the clock takes."""
        return self.rule.is_trigger(rx) and self.clock.accepts(self.rule.counter(rx))

    def push_received(self, rx: Received) -> list[Frame] | None:
        """:meth:`push` for a frame already through :attr:`receive` (the node, which needs the
        trigger decision itself, checks each frame once too). A trigger frame whose counter is
        no new cycle waits with the pending frames (the app counts it at the next step)."""
        pending = self.pending
        if len(pending) >= MAX_PENDING_RECORDS:  # no trigger for long: the oldest half goes
            k = len(pending) // 2
            del pending[:k]
            self.pending_dropped += k
        pending.append(rx)
        # the trigger rule (TriggerRule.is_trigger, body_alive, counter) inlined: once per frame
        if rx.integrity is not _OK:
            return None
        can_id = rx.can_id
        if can_id != self._axle_id:
            if can_id == self._body_id and rx.fields is not None:
                self.clock.bodies.hear(rx.fields.E2E_Counter)
            return None
        t_ns = self.clock.t_ns(rx.fields.CycleCounter)
        if t_ns is None:
            return None
        received, self.pending = self.pending, []
        return self.step_at(t_ns, received)

    def bus_gap(self) -> None:
        """The node was off the bus: the clock and the app may take the next counter as a new
        time base (:meth:`CycleClock.bus_gap`, :meth:`ecu.app.EcuApp.bus_gap`)."""
        self.clock.bus_gap()
        gap = getattr(self.app, "bus_gap", None)
        if gap is not None:
            gap()

    def free_run(self) -> list[Frame]:
        """A step without a trigger (the node's plant-lost cycle) with the pending frames."""
        received, self.pending = self.pending, []
        return self.step_at(self.clock.free_run(), received)
