"""The plant's transmitter faults (plant/app/frame_faults.py) on the frames its FrameBuilder makes."""

from __future__ import annotations

import pytest

import dbc
from dbc import e2e
from dbc.codec import RawCodec
from dbc.signals import signal_spec
from plant.app.frame_faults import FrameFault, FrameFaults, load_frame_faults
from plant.app.frames_out import FrameBuilder
from plant.errors import ParameterError

CODEC = RawCodec()
BODY, AXLE, SPEED = dbc.MSG_ACCEL_BODY, dbc.MSG_ACCEL_AXLE, dbc.MSG_VEHICLE_SPEED


def cycles(faults, n: int = 12):
    """The frames of cycles 0..n-1 (a speed frame each cycle) through ``faults``, per cycle."""
    fb = FrameBuilder(CODEC)
    ff = FrameFaults(faults, CODEC)
    return [ff.apply(k, fb.cycle(k, [100 + k, -100 - k, 10 * k, 20, 30], 13.9, None)) for k in range(n)]


def of(frames, name):
    return [f for f in frames if f.can_id == dbc.FRAME_IDS[name]]


def decoded(frame, name):
    return CODEC[name].decode_raw(bytes(frame.data))


def valid(frame, name) -> bool:
    return e2e.check_crc(e2e.DATA_IDS[name], bytes(frame.data))


def test_drop_removes_the_message_in_its_window_only():
    out = cycles([FrameFault(kind="drop", message=SPEED, start_cycle=3, end_cycle=6)])
    assert [len(of(c, SPEED)) for c in out] == [1, 1, 1, 0, 0, 0, 1, 1, 1, 1, 1, 1]
    assert all(len(of(c, BODY)) == 1 for c in out)


def test_delay_sends_each_frame_that_many_cycles_late_in_order():
    out = cycles([FrameFault(kind="delay", message=BODY, start_cycle=2, end_cycle=5, delay_cycles=3)])
    fronts = [[decoded(f, BODY).AccBodyFront for f in of(c, BODY)] for c in out]
    assert fronts[:2] == [[0], [10]]
    assert fronts[2:5] == [[], [], []]
    assert fronts[5] == [20, 50]  # cycle 2's frame, then cycle 5's own
    assert fronts[6] == [30, 60] and fronts[7] == [40, 70]


def test_freeze_counter_repeats_the_first_counter_with_a_valid_crc():
    out = cycles([FrameFault(kind="freeze_counter", message=BODY, start_cycle=4, end_cycle=8)])
    counters = [decoded(of(c, BODY)[0], BODY).E2E_Counter for c in out]
    assert counters[4:8] == [counters[4]] * 4 and counters[8] != counters[4]
    assert all(valid(of(c, BODY)[0], BODY) for c in out)


def test_corrupt_crc_makes_the_frames_fail_their_check():
    out = cycles([FrameFault(kind="corrupt_crc", message=AXLE, start_cycle=1, end_cycle=3)])
    assert [valid(of(c, AXLE)[0], AXLE) for c in out[:4]] == [True, False, False, True]


def test_stick_holds_the_first_value_or_the_given_one_bias_adds_noise_is_seeded():
    out = cycles([FrameFault(kind="stick", message=AXLE, signal="AccAxleFront", start_cycle=3, end_cycle=6)])
    front = [decoded(of(c, AXLE)[0], AXLE).AccAxleFront for c in out]
    assert front[3:6] == [103, 103, 103] and front[2] == 102 and front[6] == 106
    assert all(valid(of(c, AXLE)[0], AXLE) for c in out)
    out = cycles([FrameFault(kind="stick", message=BODY, signal="AccBodyRear", value=1.0, start_cycle=0, end_cycle=2),
                  FrameFault(kind="bias", message=BODY, signal="AccBodyCoM", bias=2.0, start_cycle=0, end_cycle=2)])
    body = decoded(of(out[0], BODY)[0], BODY)
    rear, com = signal_spec(BODY, "AccBodyRear"), signal_spec(BODY, "AccBodyCoM")
    assert body.AccBodyRear == rear.to_raw(1.0)
    assert body.AccBodyCoM == com.to_raw(com.to_phys(30) + 2.0)
    noisy = [FrameFault(kind="noise", message=AXLE, signal="AccAxleRear", sigma=1.0, start_cycle=0, end_cycle=12, seed=5)]
    a, b = cycles(noisy), cycles(noisy)
    rear = [decoded(of(c, AXLE)[0], AXLE).AccAxleRear for c in a]
    assert rear == [decoded(of(c, AXLE)[0], AXLE).AccAxleRear for c in b]
    assert rear != [-100 - k for k in range(12)]


@pytest.mark.parametrize("kw, text", [
    (dict(kind="melt", message=BODY), "kind"),
    (dict(kind="drop", message=dbc.MSG_TRUTH), "message"),
    (dict(kind="stick", message=AXLE, signal="CycleCounter"), "data signal"),
    (dict(kind="bias", message=AXLE, signal="AccBodyFront"), "no signal"),
    (dict(kind="drop", message=AXLE, signal="AccAxleFront"), "signal only"),
    (dict(kind="delay", message=AXLE, delay_cycles=0), "delay_cycles"),
    (dict(kind="noise", message=AXLE, signal="AccAxleFront"), "sigma"),
])
def test_bad_episodes_are_refused_with_their_field(kw, text):
    with pytest.raises(ParameterError, match=text):
        FrameFault(start_cycle=0, end_cycle=5, **kw)
    with pytest.raises(ParameterError, match="start_cycle"):
        FrameFault(kind="drop", message=BODY, start_cycle=5, end_cycle=5)
    with pytest.raises(ParameterError, match=r"\[0\]"):
        load_frame_faults([{"kind": "drop", "message": BODY, "start_cycle": 0, "end_cycle": 1, "colour": 1}])
