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
    assert out[2] == [(0x110, 0.002)]  # duplicate: same cycle
    assert out[3] == []  # bad CRC: waits, written with the next good axle frame
    # stale copy of 100: stamped where the ECU's CycleClock steps it (one cycle on, as a
    # possible restart); the old sequence going on takes that back, so 102 is not pushed further
    assert out[4] == [(0x110, 0.004), (0x110, 0.004)]
    assert out[5] == [(0x110, 0.004)]


def test_lost_frames_and_restart_and_counter_wrap() -> None:
    st = SimTimeStamper()
    ts = [st.push(axle(k))[0].timestamp for k in (65534, 65535, 0, 3, 20000)]
    assert ts == pytest.approx([0.0, 0.002, 0.004, 0.010, 0.012])
    rest = st.push(other(0x111))
    assert rest == [] and [m.timestamp for m in st.flush()] == pytest.approx([0.014])


def test_stale_copy_of_an_old_frame_does_not_shift_later_stamps() -> None:
    """Cycles 0..1999, one valid copy of cycle 1203, then 2000..2004: stamps follow the ECU.

    The logger's former rule took the copy (> 64 cycles back) as a restart and 2000 as a
    797-cycle jump, ending at 5.602 s while the ECU (ecu.drive.CycleClock) ended at 4.008 s.
    """
    from ecu.drive import CycleClock

    st = SimTimeStamper()
    clock = CycleClock()
    counters = list(range(2000)) + [1203] + list(range(2000, 2005))
    for k in counters:
        (m,) = st.push(axle(k))
        assert m.timestamp == pytest.approx(clock.t_ns(k) * 1e-9)
    assert m.timestamp == pytest.approx(4.008)
