"""The ECU's receive path under attack: every hostile frame is detected, refused, counted, reported.

The attacker here is any other sender on the bus: it may send any ID, with a correct E2E CRC
and the next alive counter. The classifier is a test double (the receive path is under test).
"""

from __future__ import annotations

import pytest
from rxframes import CYCLE_NS, SPEED_RAW as SPEED, FakePlant, Sender, commands, decode

import dbc
from dbc.frame import Frame
from ecu.app import EcuApp
from ecu.classifier.types import ClassifierOutput
from ecu.config import EcuConfig


class FakeClassifier:
    def __init__(self) -> None:
        self.config = type("Cfg", (), {"sensor": "axle"})()
        self.reset()

    def reset(self) -> None:
        self.pushed: list[tuple[int | None, int | None]] = []

    def push_sample(self, acc_raw, speed_uq8_8):
        self.pushed.append((acc_raw, speed_uq8_8))
        if len(self.pushed) % 250:
            return None
        return ClassifierOutput(level=2, error_q6=10, log_gd_q10=-3700, first_pass_level=2, sensor=0,
                                valid=True, fault_bits=0)


def _app(**cfg) -> EcuApp:
    return EcuApp(EcuConfig(classifier_sensor="axle", **cfg), classifier=FakeClassifier())


def _run(app: EcuApp, plant: FakePlant, n: int, extra=lambda k: []) -> list[list[Frame]]:
    out = []
    for _ in range(n):
        k = plant.cycle
        out.append(app.step(k * CYCLE_NS, plant.cycle_frames() + list(extra(k))))
    return out


def _status(frames) -> list[dict[str, int]]:
    return [decode(f) for f in frames if f.can_id == dbc.FRAME_IDS[dbc.MSG_ECU_STATUS]]


# ----------------------------------------------------------------------------- 29-bit frames
_INVALID_BIT = {dbc.MSG_ACCEL_AXLE: dbc.FAULT_AXLE_INVALID, dbc.MSG_ACCEL_BODY: dbc.FAULT_BODY_INVALID,
                dbc.MSG_VEHICLE_SPEED: dbc.FAULT_SPEED_INVALID}


@pytest.mark.parametrize("name", list(_INVALID_BIT))
def test_a_29_bit_frame_with_an_inputs_id_does_not_stand_in_for_that_input(name) -> None:
    """The input stops; its frames keep coming with a 29-bit ID (the same payload): the input
    still times out and is flagged, and each imposter is counted as an unknown ID."""
    app = _app()
    plant = FakePlant()
    _run(app, plant, 100)
    fid = dbc.FRAME_IDS[name]
    out = []
    for _ in range(200):
        k = plant.cycle
        frames = plant.cycle_frames()
        imposters = [Frame(fid, f.data, is_extended_id=True) for f in frames if f.can_id == fid]
        out += app.step(k * CYCLE_NS, [f for f in frames if f.can_id != fid] + imposters)
    assert app.faults["timeout"] >= 1, app.faults
    assert app.faults["unknown_id"] == (20 if name == dbc.MSG_VEHICLE_SPEED else 200)
    # flagged once its deadline (20 ms, 200 ms for the speed) has passed, and from then on
    assert all(s["FaultBits"] & _INVALID_BIT[name] for s in _status(out)[-2:])


def _security(frames) -> list[dict[str, int]]:
    return [decode(f) for f in frames if f.can_id == dbc.FRAME_IDS[dbc.MSG_SECURITY_COUNTERS]]


def _echo_counts(frames) -> dict[int, int]:
    n: dict[int, int] = {}
    for c in commands(frames):
        n[c["CycleEcho"]] = n.get(c["CycleEcho"], 0) + 1
    return n


# ----------------------------------------------------------------------------- masquerade
@pytest.mark.parametrize("name", [dbc.MSG_DAMPER_CMD, dbc.MSG_ECU_STATUS, dbc.MSG_FAULT_COUNTERS,
                                  dbc.MSG_SECURITY_COUNTERS])
def test_a_frame_with_an_id_only_the_ecu_sends_is_flagged_at_once(name) -> None:
    """No bus echoes a node's own frames: one with the ECU's ID comes from a masquerading sender."""
    app = _app()
    plant = FakePlant()
    _run(app, plant, 60)
    spoof = Sender().frame(name)  # CRC-valid, as the attacker would make it
    k = plant.cycle
    app.step(k * CYCLE_NS, plant.cycle_frames() + [spoof])
    assert app.faults["own_id"] == 1  # counted in the step it arrived
    out = [f for fr in _run(app, plant, 120) for f in fr]
    st, sec = _status(out), _security(out)
    assert st[0]["FaultBits"] & dbc.FAULT_INTRUSION and sec[0]["OwnIdFrames"] == 1
    assert not st[-1]["FaultBits"] & dbc.FAULT_INTRUSION  # the bit covers the period it happened in
    assert app.faults["internal"] == 0


def test_a_clean_run_raises_no_security_count() -> None:
    app = _app()
    out = [f for fr in _run(app, FakePlant(), 400) for f in fr]
    assert all(v == 0 for v in app.faults.values()), app.faults
    assert all(not s["FaultBits"] & dbc.FAULT_INTRUSION for s in _status(out))
    assert _security(out)[-1] == {**_security(out)[-1], "OwnIdFrames": 0, "SecondSender": 0, "StaleCycles": 0,
                                  "CycleJumps": 0, "SpeedImplausible": 0, "TimeBases": 0}
    assert set(_echo_counts(out).values()) == {1}


# ----------------------------------------------------------------------------- replays
def test_old_axle_frames_replayed_with_an_in_sequence_counter_run_no_cycle() -> None:
    """Issue: replayed frames 14 frames old (their alive counter is +1 modulo 15, in sequence)
    made the ECU answer old cycles again (998 extra commands). They are stale: refused, counted."""
    app = _app()
    plant = FakePlant()
    history: list[list[Frame]] = []
    out = []
    for _ in range(300):
        k = plant.cycle
        frames = plant.cycle_frames()
        history.append(frames)
        replay = history[-15] if k >= 100 and len(history) >= 15 else []  # the cycle 14 before this one
        out += app.step(k * CYCLE_NS, frames + replay)
    counts = _echo_counts(out)
    assert max(counts.values()) == 1 and len(counts) == 300  # every cycle answered, once
    assert app.faults["stale_cycle"] >= 190 and app.faults["internal"] == 0
    assert _security(out)[-1]["StaleCycles"] >= 150


def test_replayed_body_frames_are_detected_and_their_data_not_used() -> None:
    """Body frames carry no cycle counter; replayed ones 14 frames old are in sequence, so the
    plant's own next frame repeats the counter with other data: a second sender. The body
    data are not used (the law holds, then failsafe) until the replays stop."""
    app = _app()
    plant = FakePlant()
    bodies: list[Frame] = []
    out = []
    body_id = dbc.FRAME_IDS[dbc.MSG_ACCEL_BODY]
    for _ in range(600):
        k = plant.cycle
        frames = plant.cycle_frames(body=(k % 97, -(k % 89), k % 83))
        bodies += [f for f in frames if f.can_id == body_id]
        replay = [bodies[-15]] if 200 <= k < 400 else []
        out.append(app.step(k * CYCLE_NS, replay + frames))
    assert app.faults["second_sender"] >= 150
    cmds = [commands(o)[0] for o in out]
    assert all(c["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE for c in cmds[230:400])  # unusable body data
    assert not any(c["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE for c in cmds[500:])  # recovered by itself
    sec = _security([f for o in out for f in o])
    assert sec[-1]["SecondSender"] == min(255, app.faults["second_sender"])


# ----------------------------------------------------------------------------- counter jumps
def test_one_axle_frame_with_its_counter_900_ahead_moves_no_clock() -> None:
    """Issue: one CRC-valid axle frame with CycleCounter +900 moved the ECU's clock by 1.8 s and
    sent it to failsafe. It is a jump: refused, counted; the lockstep time goes on cycle by cycle."""
    from ecu.drive import LockstepDriver

    app = _app()
    drv = LockstepDriver(app)
    plant = FakePlant()
    attacker = Sender()
    times, out = [], []
    for _ in range(400):
        k = plant.cycle
        frames = plant.cycle_frames()
        if k == 200:  # the attacker's frame, with the next alive counter: it comes first
            ctr = frames[-1].data[1] & 0x0F
            frames.insert(len(frames) - 1, attacker.frame(dbc.MSG_ACCEL_AXLE, counter=ctr,
                                                          CycleCounter=(k + 900) & 0xFFFF))
        for f in frames:
            got = drv.push(f)
            if got is not None:
                times.append(drv.last_t_ns)
                out += got
    assert times == [k * CYCLE_NS for k in range(400)]  # every cycle at its time, no jump
    assert app.faults["cycle_jump"] == 1 and drv.clock.jumps == 1
    cmds = commands(out)
    assert not any(c["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE for c in cmds)
    assert set(_echo_counts(out).values()) == {1} and len(cmds) == 400


def test_a_restarted_plant_is_followed_after_a_silence_and_only_then() -> None:
    """Counter back to 0 while the plant runs on: refused. After a silence (the node steps alone
    for the axle deadline) the restarted plant is taken as a new time base, one cycle on."""
    from ecu.drive import LockstepDriver

    app = _app()
    drv = LockstepDriver(app)
    plant = FakePlant()
    for _ in range(300):
        for f in plant.cycle_frames():
            drv.push(f)
    t_end = drv.last_t_ns
    restarted = FakePlant()
    for f in restarted.cycle_frames():  # cycle 0 of a second plant, no silence
        assert drv.push(f) is None
    for _ in range(12):  # the plant is lost: the node steps alone (24 ms)
        drv.free_run()
    t_lost = drv.last_t_ns
    out = []
    for _ in range(200):
        for f in restarted.cycle_frames():
            got = drv.push(f)
            if got is not None:
                out += got
    assert t_lost > t_end and drv.last_t_ns == t_lost + 200 * CYCLE_NS  # never back, no jump
    assert drv.clock.restarts == 1 and app.rx_stats["time_bases"] == 1
    echoes = [c["CycleEcho"] for c in commands(out)]
    assert echoes == list(range(1, 201))  # the restarted plant's cycles, each answered once
    assert not commands(out)[-1]["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE  # recovered


def test_after_a_bus_gap_the_plant_is_followed_wherever_its_counter_went() -> None:
    """The node's connection was lost and reopened (a hub restart): the plant ran on meanwhile,
    its counter hundreds of cycles ahead. Without the gap that is a jump, refused; after it, a
    new time base, one cycle on, and every later cycle answered once."""
    from ecu.drive import LockstepDriver

    app = _app()
    drv = LockstepDriver(app)
    plant = FakePlant()
    for _ in range(300):
        for f in plant.cycle_frames():
            drv.push(f)
    t_end = drv.last_t_ns
    plant.cycle += 700  # 1.4 s of plant cycles the node never saw
    for f in plant.cycle_frames():
        assert drv.push(f) is None  # a jump while connected
    assert drv.clock.jumps == 1
    drv.bus_gap()
    out = []
    for _ in range(100):
        for f in plant.cycle_frames():
            got = drv.push(f)
            if got is not None:
                out += got
    assert drv.last_t_ns == t_end + 100 * CYCLE_NS  # never back, no jump of the clock
    assert drv.clock.restarts == 1 and app.rx_stats["time_bases"] == 1
    # the frame refused while connected waited with the pending ones: answered with the next
    assert [c["CycleEcho"] for c in commands(out)] == list(range(1000, 1101))


# ----------------------------------------------------------------------------- second senders
def test_a_forged_next_axle_frame_before_the_plants_own_is_a_second_sender() -> None:
    """An attacker sends cycle k+1 with the next alive counter before the plant does: the plant's
    own frame then repeats cycle and counter with other data. Flagged; the cycle runs once."""
    from ecu.drive import LockstepDriver

    app = _app()
    drv = LockstepDriver(app)
    plant = FakePlant()
    attacker = Sender()
    out = []
    for _ in range(300):
        k = plant.cycle
        frames = plant.cycle_frames()
        if 100 <= k < 110:
            axle = frames[-1]
            forged = attacker.frame(dbc.MSG_ACCEL_AXLE, counter=axle.data[1] & 0x0F, CycleCounter=k,
                                    AccAxleFront=30000, AccAxleRear=-30000)
            frames.insert(len(frames) - 1, forged)
        for f in frames:
            got = drv.push(f)
            if got is not None:
                out += got
    assert app.faults["second_sender"] >= 10
    assert set(_echo_counts(out).values()) == {1}
    assert _security(out)[-1]["SecondSender"] >= 10
    assert _status(out)[-1]["FaultBits"] & dbc.FAULT_INTRUSION == 0  # over when the attack is


def test_a_second_plant_sending_speed_0_is_refused_and_flagged() -> None:
    """Issue: a second "plant" sending speed 0 blinded the classifier with only counter errors
    raised. Its frames are implausible (50 km/h to 0 in 20 ms) and a second sender."""
    app = _app()
    plant = FakePlant()
    attacker = Sender()
    out = []
    for _ in range(600):
        k = plant.cycle
        frames = plant.cycle_frames()
        if 200 <= k < 400 and k % 10 == 0:
            ctr = frames[0].data[1] & 0x0F  # the genuine speed frame's counter: send the next
            frames.insert(1, attacker.frame(dbc.MSG_VEHICLE_SPEED, counter=(ctr + 1) % 15, VehicleSpeed=0))
        out.append(app.step(k * CYCLE_NS, frames))
    assert app.faults["speed_implausible"] >= 19 and app.faults["second_sender"] >= 19
    assert all(s == SPEED for _a, s in app.classifier.pushed[-50:] if s is not None)
    assert not any(s == 0 for _a, s in app.classifier.pushed)  # speed 0 never reached the classifier
    sec = _security([f for o in out for f in o])[-1]
    assert sec["SpeedImplausible"] >= 19 and sec["SecondSender"] >= 19
