"""The run logger's lockstep stamps: simulated time of each frame's cycle, robust to faults."""

from __future__ import annotations

import can
import pytest

from dbc import FRAME_IDS, e2e
from dbc.codec import RawCodec
from tools.sil.logger import SimTimeStamper

AX = RawCodec()["PLANT_AccelAxle"]


def axle(k: int, bad: bool = False) -> can.Message:
    d = bytearray(e2e.protected(FRAME_IDS["PLANT_AccelAxle"], AX.encode_raw((0, 0, k & 0xFFFF, 1, 2)), k % 15))
    if bad:
        d[0] ^= 0xFF
    return can.Message(arbitration_id=FRAME_IDS["PLANT_AccelAxle"], data=d, is_extended_id=False)


def other(can_id: int) -> can.Message:
    return can.Message(arbitration_id=can_id, data=bytes(8), is_extended_id=False)


def stamps(st, msgs):
    return [[(m.arbitration_id, round(m.timestamp, 6)) for m in st.push(m)] for m in msgs]


def test_plant_group_waits_for_its_axle_frame_and_ecu_frames_follow() -> None:
    st = SimTimeStamper()
    body, cmd = FRAME_IDS["PLANT_AccelBody"], FRAME_IDS["ECU_DamperCmd"]
    out = stamps(st, [other(body), axle(0), other(cmd), other(body), axle(1), other(cmd)])
    assert out == [[], [(body, 0.0), (0x110, 0.0)], [(cmd, 0.0)], [], [(body, 0.002), (0x110, 0.002)],
                   [(cmd, 0.002)]]


def test_corrupt_duplicate_and_stale_axle_frames_do_not_move_time() -> None:
    st = SimTimeStamper()
    out = stamps(st, [axle(100), axle(101), axle(101), axle(102, bad=True), axle(100), axle(102)])
    assert out[0] == [(0x110, 0.0)] and out[1] == [(0x110, 0.002)]
    # duplicate, bad CRC, stale copy: no cycle, they wait like the ECU's pending frames and are
    # written with the next real cycle
    assert out[2] == out[3] == out[4] == []
    assert out[5] == [(0x110, 0.004)] * 4


def test_lost_frames_and_counter_wrap_and_a_forged_jump() -> None:
    st = SimTimeStamper()
    ts = [[m.timestamp for m in st.push(axle(k))] for k in (65534, 65535, 0, 3, 20000, 4)]
    assert ts[:4] == [[0.0], [0.002], [0.004], [0.010]]
    assert ts[4] == [] and ts[5] == pytest.approx([0.012, 0.012])  # the jump waits, moves nothing
    rest = st.push(other(0x111))
    assert rest == [] and [m.timestamp for m in st.flush()] == pytest.approx([0.014])


def test_a_restart_is_taken_when_the_ecu_answers_it() -> None:
    """The plant restarted from 0: refused by the rule, until the ECU (which saw the silence)
    answers counter 0; the log then takes it as a new time base, one cycle on."""
    from dbc.codec import RawCodec

    cmd = RawCodec()["ECU_DamperCmd"]

    def command(echo: int) -> can.Message:
        d = e2e.protected(FRAME_IDS["ECU_DamperCmd"], cmd.encode(CmdStatus=0, CycleEcho=echo, I_Front_mA=800, I_Rear_mA=800), 0)
        return can.Message(arbitration_id=FRAME_IDS["ECU_DamperCmd"], data=d, is_extended_id=False)

    st = SimTimeStamper()
    for k in range(500, 510):
        st.push(axle(k))
        st.push(command(k))
    assert st.push(axle(0)) == []  # refused: waits
    out = st.push(command(0))  # the ECU took it
    assert [(m.arbitration_id, round(m.timestamp, 6)) for m in out] == [(0x110, 0.020), (0x100, 0.020)]
    assert [m.timestamp for m in st.push(axle(1))] == pytest.approx([0.022])


def test_stale_copy_of_an_old_frame_does_not_shift_later_stamps() -> None:
    """Cycles 0..1999, one valid copy of cycle 1203, then 2000..2004: stamps follow the ECU.

    The logger's former rule took the copy (> 64 cycles back) as a restart and 2000 as a
    797-cycle jump, ending at 5.602 s while the ECU (ecu.drive.CycleClock) ended at 4.008 s.
    """
    st = SimTimeStamper()
    counters = list(range(2000)) + [1203] + list(range(2000, 2005))
    for i, k in enumerate(counters):
        got = st.push(axle(k))
        if i == 2000:
            assert got == []  # the copy waits for the next real cycle
        else:
            assert got[-1].timestamp == pytest.approx(k * 0.002)
    assert got[-1].timestamp == pytest.approx(4.008)


def test_the_stamper_holds_one_cycle_of_frames_however_long_the_run() -> None:
    """Memory: the buffer is emptied by each cycle's axle frame, the refused counters by each
    cycle taken; over 5 000 cycles with a stale copy every 100 neither grows."""
    st = SimTimeStamper()
    body, cmd = FRAME_IDS["PLANT_AccelBody"], FRAME_IDS["ECU_DamperCmd"]
    most_pending = most_refused = 0
    for k in range(5_000):
        msgs = [other(body), axle(k), other(cmd)] + ([axle(k - 50)] if k % 100 == 99 else [])
        for m in msgs:
            st.push(m)
            most_pending = max(most_pending, st.pending)
            most_refused = max(most_refused, len(st._refused))
    assert most_pending <= 2 and most_refused <= 1
    assert st.t_s == 4_999 * 0.002


def test_recorder_takes_frames_as_it_takes_messages(tmp_path) -> None:
    """take_frame (the one-process run's way, no message object) writes the bytes and counts
    take writes for the same frames: groups, an ECU frame, a restart the ECU answers, a
    29-bit frame, an error frame and the end-of-run flush."""
    from dbc.codec import RawCodec
    from dbc.frame import Frame
    from tools.sil.inprocess import _Received
    from tools.sil.logger import LogRecorder

    cmd = RawCodec()["ECU_DamperCmd"]

    def command(echo: int) -> Frame:
        return Frame(FRAME_IDS["ECU_DamperCmd"], e2e.protected(
            FRAME_IDS["ECU_DamperCmd"], cmd.encode(CmdStatus=0, CycleEcho=echo, I_Front_mA=800, I_Rear_mA=800), 0))

    frames = []
    for k in list(range(500, 520)) + [0, 1, 2]:
        frames += [Frame(FRAME_IDS["PLANT_AccelBody"], bytes(8)), Frame(0x110, bytes(axle(k).data)), command(k)]
    frames += [Frame(0x18FF1234, b"\x01\x02", True), Frame(0x7, bytes(4), False, True),
               Frame(FRAME_IDS["PLANT_AccelBody"], bytes(8))]
    results = []
    # take_frames: a cycle's frames (body, axle, command) per call, and all of them in one call
    # (its batches of one stamp then end at the restart and around the frames that wait)
    for how in ("take", "take_frame", "take_frames", "take_frames_all"):
        rec = LogRecorder(tmp_path / f"{how}.log", lockstep=True, epoch_s=1767225600.0)
        assert rec.takes_frames
        if how == "take_frames":
            for i in range(0, len(frames), 3):
                rec.take_frames(frames[i:i + 3])
        elif how == "take_frames_all":
            rec.take_frames(frames)
        for f in frames if how in ("take", "take_frame") else ():
            rec.take(_Received(f)) if how == "take" else rec.take_frame(f)
        assert rec.close() is None
        results.append(((tmp_path / f"{how}.log").read_bytes(), rec.counts_stats()))
    assert results[0] == results[1] == results[2] == results[3]
    assert results[0][1]["written"] == len(frames) and b"20000087#" in results[0][0]


def test_recorder_takes_frames_as_messages_when_waiting_frames_overflow(tmp_path, monkeypatch) -> None:
    """A bus without axle frames for a while: beyond MAX_PENDING_FRAMES waiting frames,
    take_frames writes them (stamped one cycle on) where take does, batches of one stamp
    around them included, and the counts agree."""
    import tools.sil.logger as logger
    from dbc.frame import Frame
    from tools.sil.inprocess import _Received

    monkeypatch.setattr(logger, "MAX_PENDING_FRAMES", 4)
    cmd = FRAME_IDS["ECU_DamperCmd"]
    frames = [Frame(0x110, bytes(axle(7).data)), Frame(cmd, bytes(8))]
    frames += [Frame(0x200 + i, bytes(2)) for i in range(11)] + [Frame(cmd, bytes(8))]
    frames += [Frame(0x110, bytes(axle(8).data)), Frame(cmd, bytes(8)), Frame(0x201, bytes(2))]
    results = []
    for how in ("take", "take_frames"):
        rec = logger.LogRecorder(tmp_path / f"{how}.log", lockstep=True, epoch_s=1767225600.0)
        if how == "take":
            for f in frames:
                rec.take(_Received(f))
        else:
            rec.take_frames(frames)
        assert rec.close() is None
        results.append(((tmp_path / f"{how}.log").read_bytes(), rec.counts_stats()))
    assert results[0] == results[1]
    # twice 5 waiting frames written a cycle on, the command between them at its cycle's stamp,
    # then the next cycle's group (the last waiting frame, axle, command); the rest at the end
    stamps_s = [line.split(b")")[0] for line in results[0][0].splitlines()]
    assert [stamps_s.count(b"(1767225600.%06d" % us) for us in (0, 2000, 4000)] == [3, 5 + 5 + 3, 1]
    assert results[0][1]["written"] == len(frames)


def test_recorder_takes_messages_in_batches_as_one_by_one(tmp_path) -> None:
    """take_messages (the logger process's batches) writes what take writes message by
    message: through the frame path, and after a remote frame (which needs its message)
    message by message, the frames already waiting included."""
    from tools.sil.logger import LogRecorder

    body, cmd = FRAME_IDS["PLANT_AccelBody"], FRAME_IDS["ECU_DamperCmd"]
    msgs = []
    for k in range(40):
        msgs += [other(body), axle(k), other(cmd)]
    msgs[50:50] = [other(0x321), can.Message(arbitration_id=0x321, is_remote_frame=True, dlc=2,
                                             is_extended_id=False)]
    msgs += [other(body)]
    results = []
    for how in ("take", "take_messages"):
        rec = LogRecorder(tmp_path / f"{how}.log", lockstep=True, epoch_s=1767225600.0)
        for m in msgs:
            m.timestamp = 0.0
        if how == "take":
            for m in msgs:
                rec.take(m)
        else:
            for i in range(0, len(msgs), 7):
                rec.take_messages(msgs[i:i + 7])
        assert rec.close() is None
        results.append(((tmp_path / f"{how}.log").read_bytes(), rec.counts_stats()))
    assert results[0] == results[1]
    assert results[0][1]["written"] == len(msgs) and b"321#R" in results[0][0]
