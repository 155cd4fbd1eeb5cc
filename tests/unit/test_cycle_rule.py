"""ecu.cycle_rule: the body frames heard widen the step taken as lost axle frames, no more.

The rule is what the lockstep clock, the app, the logger and the integrity verdict share
(:mod:`ecu.cycle_rule`); these are its cases on the clock (:class:`ecu.drive.CycleClock`) and
on the pure function.
"""

from __future__ import annotations

from ecu.cycle_rule import MAX_CYCLE_STEP, BodyTally, CounterStep, max_step, step_of
from ecu.drive import CycleClock

CYCLE_NS = 2_000_000


def _clock_at(counter: int) -> CycleClock:
    c = CycleClock(CYCLE_NS)
    assert c.t_ns(counter) == 0
    return c


def test_an_honest_long_axle_outage_is_taken_at_its_end() -> None:
    # cycles 500..599 lost (corrupt CRC), their body frames and 600's heard (body before axle)
    c = _clock_at(499)
    for k in range(500, 601):
        c.hear_body(k % 15)
    assert c.accepts(600)
    assert c.t_ns(600) == 101 * CYCLE_NS
    assert c.jumps == 0
    c.hear_body(601 % 15)
    assert c.t_ns(601) == 102 * CYCLE_NS  # and every cycle after it


def test_without_the_body_frames_the_same_step_is_a_jump() -> None:
    c = _clock_at(499)
    assert c.t_ns(600) is None and c.jumps == 1
    assert step_of(600, 499)[0] is CounterStep.JUMP
    assert step_of(600, 499, bodies=101) == (CounterStep.NEXT, 101)


def test_a_forged_jump_with_its_cycle_s_one_body_frame_moves_no_clock() -> None:
    c = _clock_at(10)
    c.hear_body(11 % 15)
    assert c.t_ns(10 + 900) is None and c.jumps == 1
    c.hear_body(12 % 15)
    assert c.t_ns(12) == 2 * CYCLE_NS  # the plant's next cycle is still taken


def test_a_burst_of_forged_body_frames_widens_the_step_by_its_count_only() -> None:
    c = _clock_at(0)
    for i in range(200):  # alternating alive counters: each one counts
        c.hear_body(i % 2)
    assert not c.accepts(MAX_CYCLE_STEP + 201)
    assert c.t_ns(MAX_CYCLE_STEP + 201) is None and c.jumps == 1
    assert c.t_ns(MAX_CYCLE_STEP + 200) == (MAX_CYCLE_STEP + 200) * CYCLE_NS
    # the cycle taken spends them: the next jump has only the 64 again
    assert c.t_ns(2 * MAX_CYCLE_STEP + 201) is None


def test_a_repeated_body_frame_counts_once() -> None:
    t = BodyTally()
    for _ in range(5):
        t.hear(7)
    t.hear(8)
    assert t.since_taken() == 2
    t.taken()
    t.hear(8)  # the same frame again after the cycle: no new cycle
    assert t.since_taken() == 0


def test_the_step_never_reaches_half_the_counter_range() -> None:
    assert max_step(0) == MAX_CYCLE_STEP
    assert max_step(10**6) == 0x7FFF
    assert step_of(0x9000, 0, bodies=10**6)[0] is CounterStep.STALE


class _StepOnly:
    def __init__(self) -> None:
        self.calls: list[int] = []

    def step(self, t_ns, frames):
        self.calls.append(len(frames))
        return []


def test_the_driver_s_pending_frames_are_bounded_and_the_dropped_counted() -> None:
    import dbc
    from dbc.codec import RawCodec
    from dbc.e2e import protected
    from dbc.frame import Frame
    from ecu.drive import MAX_PENDING_RECORDS, LockstepDriver

    codec = RawCodec()
    body, axle = codec[dbc.MSG_ACCEL_BODY], codec[dbc.MSG_ACCEL_AXLE]

    def frame(c, values, k):
        return Frame(c.frame_id, protected(c.frame_id, c.encode(**values), k % 15))

    def ax(k, corrupt=False):
        f = frame(axle, {"CycleCounter": k, "AccAxleFront": 0, "AccAxleRear": 0}, k)
        return Frame(f.can_id, bytes([f.data[0] ^ 0x5A]) + f.data[1:]) if corrupt else f

    app = _StepOnly()
    d = LockstepDriver(app)
    assert d.push(ax(0)) == [] and app.calls == [1]
    n = 3 * MAX_PENDING_RECORDS  # an outage of corrupt axle frames, the body frames go on
    for k in range(1, n + 1):
        d.push(frame(body, {"AccBodyFront": 0, "AccBodyRear": 0, "AccBodyCoM": 0}, k))
        d.push(ax(k, corrupt=True))
        assert len(d.pending) <= MAX_PENDING_RECORDS
    assert d.pending_dropped == 2 * n - len(d.pending)
    d.push(frame(body, {"AccBodyFront": 0, "AccBodyRear": 0, "AccBodyCoM": 0}, n + 1))
    assert d.push(ax(n + 1)) is not None  # the cycle after the outage is taken
    assert d.last_t_ns == (n + 1) * 2_000_000 and d.clock.jumps == 0
    assert app.calls[-1] == 2 * n + 2 - d.pending_dropped


def _step_of_reference(counter, last, alone=0, bodies=0):
    """step_of as written before its fast path for steps up to MAX_CYCLE_STEP (max_step every time)."""
    answered = (last + alone) % 0x10000
    d = (counter - answered) % 0x10000
    if d == 0 and alone == 0:
        return CounterStep.REPEAT, 0
    if 0 < d <= max_step(bodies):
        return CounterStep.NEXT, d
    if d == 0 or 0x10000 - d < alone:
        return CounterStep.LATE, d
    if d >= 0x8000:
        return CounterStep.REPEAT if counter == last else CounterStep.STALE, d
    return CounterStep.JUMP, d


def test_step_of_fast_path_equals_the_rule_with_max_step():
    import random

    rng = random.Random(7)
    edges = (0, 1, 2, MAX_CYCLE_STEP - 1, MAX_CYCLE_STEP, MAX_CYCLE_STEP + 1, 200, 0x7FFF, 0x8000, 0xFFFF)
    for _ in range(20000):
        last = rng.randrange(0x10000)
        counter = (last + rng.choice(edges + (rng.randrange(0x10000),))) % 0x10000
        alone = rng.choice((0, 0, 1, 3, rng.randrange(200)))
        bodies = rng.choice((0, 1, 5, MAX_CYCLE_STEP, rng.randrange(1000), 40000))
        assert step_of(counter, last, alone, bodies) == _step_of_reference(counter, last, alone, bodies)
