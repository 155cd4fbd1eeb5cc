"""Codec helpers: saturating physical encode, raw decode with length check, fast raw path."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dbc
from dbc.codec import ClampCounter, DecodeStatus, PhysicalCodec, RawCodec, RawFrameCodec, signal_limits
from dbc.errors import CodecError

DB = dbc.load_database()
MESSAGES = [m.name for m in DB.messages]


@pytest.fixture
def phys():
    return PhysicalCodec()


def _clamp(v, lim):
    return min(max(v, lim.raw_min), lim.raw_max)


# ----------------------------------------------------------------- physical encode ----------

def test_physical_encode_known_frame(phys):
    data = phys.encode("ECU_DamperCmd", {"CmdStatus": dbc.CMD_STATUS_FAILSAFE, "CycleEcho": 0x1234,
                                         "I_Front_mA": 2500, "I_Rear_mA": 300})
    # I_Front 2500 = 0x9C4 at bits 32..43, I_Rear 300 = 0x12C at bits 44..55, little endian
    assert data == bytes([0x00, 0x10, 0x34, 0x12, 0xC4, 0xC9, 0x12, 0x00])
    assert phys.clamps.total == 0


def test_physical_encode_scales_by_powers_of_two_and_rounds_half_to_even(phys):
    data = phys.encode("PLANT_AccelAxle", {"CycleCounter": 7, "AccAxleFront": -1.0, "AccAxleRear": 2.5 / 64})
    raw = phys.decode_raw(0x110, data)
    assert raw.status is DecodeStatus.OK
    assert raw.values["AccAxleFront"] == -64  # -1 m/s^2 in Q9.6
    assert raw.values["AccAxleRear"] == 2  # 2.5 LSB rounds half to even


def test_physical_encode_saturates_and_counts_per_signal():
    clamps = ClampCounter()
    codec = PhysicalCodec(clamps=clamps)
    for _ in range(3):
        codec.encode("ECU_DamperCmd", {"CmdStatus": 0, "CycleEcho": 70000, "I_Front_mA": 3000.0,
                                       "I_Rear_mA": -5})
    assert clamps.as_dict() == {"ECU_DamperCmd.CycleEcho": 3, "ECU_DamperCmd.I_Front_mA": 3,
                                "ECU_DamperCmd.I_Rear_mA": 3}
    assert clamps.total == 9
    clamps.reset()
    assert clamps.total == 0


def test_physical_encode_accepts_choice_names_and_numpy(phys):
    data = phys.encode("ECU_Status", {"RoadLevel": "unknown", "SensorUsed": "fused",
                                      "ClassifierError": np.float64(0.45), "LogGdEstimate": np.float32(-3.5),
                                      "Beta": 0.6, "FaultBits": np.int16(dbc.FAULT_FAILSAFE)})
    values = phys.decode(0x300, data).values
    assert values["RoadLevel"] == dbc.ROAD_LEVEL_UNKNOWN and values["SensorUsed"] == dbc.SENSOR_FUSED
    assert values["ClassifierError"] == round(0.45 * 64) / 64
    assert values["LogGdEstimate"] == -3.5 and values["FaultBits"] == dbc.FAULT_FAILSAFE


@pytest.mark.parametrize("name, values, match", [
    ("NoSuchMessage", {}, "unknown message"),
    ("PLANT_VehicleSpeed", {}, "missing signal VehicleSpeed"),
    ("PLANT_VehicleSpeed", {"VehicleSpeed": 1.0, "Bogus": 1}, "unknown signal"),
    ("PLANT_VehicleSpeed", {"VehicleSpeed": float("nan")}, "NaN"),
    ("PLANT_VehicleSpeed", {"VehicleSpeed": None}, "expected a number"),
    ("PLANT_Truth", {"TrueLevel": "Z", "TrueLogGd": 0, "Distance": 0}, "unknown value name"),
    ("PLANT_Truth", {"TrueLevel": 1, "TrueLogGd": "high", "Distance": 0}, "unknown value name"),
])
def test_physical_encode_caller_bugs_raise_codec_error(phys, name, values, match):
    with pytest.raises(CodecError, match=match):
        phys.encode(name, values)


# ----------------------------------------------------------------- receiving side ------------

@pytest.mark.parametrize("decode", ["phys_raw", "phys", "fast"])
def test_receiving_side_returns_status_codes_not_exceptions(decode):
    phys, fast = PhysicalCodec(), RawCodec()
    fn = {"phys_raw": phys.decode_raw, "phys": phys.decode, "fast": fast.decode}[decode]
    assert fn(0x7FF, bytes(8)).status is DecodeStatus.UNKNOWN_ID
    assert fn(0x110, bytes(8), is_extended_id=True).status is DecodeStatus.UNKNOWN_ID
    over = fn(0x110, bytes(9))  # cantools alone would decode this
    assert over.status is DecodeStatus.WRONG_LENGTH and over.name == "PLANT_AccelAxle" and over.values is None
    assert fn(0x120, bytes(8)).status is DecodeStatus.WRONG_LENGTH
    assert fn(0x110, b"").status is DecodeStatus.WRONG_LENGTH
    assert fn(0x120, bytes(4)).status is DecodeStatus.OK


# ----------------------------------------------------------------- fast raw path -------------

def test_raw_frame_codec_layout_and_errors():
    fast = RawCodec()
    cmd = fast["ECU_DamperCmd"]
    assert cmd.signal_names == ("E2E_CRC", "E2E_Counter", "CmdStatus", "CycleEcho", "I_Front_mA", "I_Rear_mA")
    assert cmd.index("I_Rear_mA") == 5 and fast.by_id(0x100) is cmd and fast.by_id(0x555) is None
    assert cmd.encode_raw((0, 0, 1, 0x1234, 2500, 300)) == bytes([0, 0x10, 0x34, 0x12, 0xC4, 0xC9, 0x12, 0])
    with pytest.raises(CodecError, match="6 integers"):
        cmd.encode_raw((1, 2, 3))
    with pytest.raises(CodecError, match="integers"):
        cmd.encode_raw((0, 0, 0, 0, 1.5, 0))  # a float would be truncated silently otherwise
    with pytest.raises(CodecError, match="expected 8 bytes"):
        cmd.decode_raw(bytes(9))
    with pytest.raises(CodecError):
        fast["Nope"]
    with pytest.raises(CodecError):
        cmd.index("Nope")


def test_raw_path_takes_numpy_integers_without_wrapping():
    accel = RawCodec()["PLANT_AccelAxle"]
    values = (np.uint8(0), np.uint8(5), np.uint16(65535), np.int16(-32767), np.int16(32767))
    assert accel.decode_raw(accel.encode_raw(values)) == (0, 5, 65535, -32767, 32767)


def test_raw_path_saturates_and_counts():
    clamps = ClampCounter()
    fast = RawCodec(clamps=clamps)
    cmd = fast["ECU_DamperCmd"]
    data = cmd.encode_raw((0, 15, 0, -1, 4095, 2501))
    assert cmd.decode_raw(data) == (0, 14, 0, 0, 2500, 2500)
    assert clamps.as_dict() == {"ECU_DamperCmd.CycleEcho": 1, "ECU_DamperCmd.E2E_Counter": 1,
                                "ECU_DamperCmd.I_Front_mA": 1, "ECU_DamperCmd.I_Rear_mA": 1}


def _beyond(lim, length):
    """Raw values at, inside and beyond the limits (by up to a whole bit field)."""
    span = 1 << length
    return st.one_of(st.sampled_from([lim.raw_min, lim.raw_max, lim.raw_min - 1, lim.raw_max + 1]),
                     st.integers(lim.raw_min, lim.raw_max),
                     st.integers(lim.raw_min - span, lim.raw_max + span))


@st.composite
def _message_and_values(draw):
    msg = DB.get_message_by_name(draw(st.sampled_from(MESSAGES)))
    values = tuple(draw(_beyond(signal_limits(s), s.length)) for s in msg.signals)
    return msg, values


@settings(max_examples=400, deadline=None, derandomize=True)
@given(_message_and_values())
def test_encode_raw_is_bit_identical_to_cantools_strict(case):
    msg, values = case
    clamps = ClampCounter()
    fast = RawFrameCodec(msg, clamps)
    clamped = {s.name: _clamp(v, signal_limits(s)) for s, v in zip(msg.signals, values)}
    expected = msg.encode(clamped, scaling=False, strict=True)
    assert fast.encode_raw(values) == expected
    assert clamps.total == sum(v != clamped[s.name] for s, v in zip(msg.signals, values))
    assert fast.decode_raw(expected) == tuple(clamped.values())


@settings(max_examples=400, deadline=None, derandomize=True)
@given(st.sampled_from(MESSAGES), st.data())
def test_decode_raw_is_bit_identical_to_cantools_on_any_payload(name, data):
    msg = DB.get_message_by_name(name)
    payload = data.draw(st.binary(min_size=msg.length, max_size=msg.length))
    expected = msg.decode(payload, decode_choices=False, scaling=False)
    got = RawFrameCodec(msg).decode_raw(payload)
    assert got == tuple(expected[s.name] for s in msg.signals)
    assert all(type(v) is int for v in got)


# ----------------------------------------------------------------- named fields --------------

def test_decoded_raw_values_are_named_fields():
    fast = RawCodec()
    axle = fast["PLANT_AccelAxle"]
    got = axle.decode_raw(axle.encode(CycleCounter=7, AccAxleFront=-64, AccAxleRear=3))
    assert isinstance(got, axle.fields) and type(got).__name__ == "PLANT_AccelAxle"
    assert (got.E2E_CRC, got.E2E_Counter, got.CycleCounter, got.AccAxleFront, got.AccAxleRear) == (0, 0, 7, -64, 3)
    assert got._fields == axle.signal_names
    res = fast.decode(0x110, axle.encode_raw(got))  # the named tuple encodes like any sequence
    assert res.values == got and res.values.CycleCounter == 7


def test_keyword_encode_equals_positional_and_needs_every_signal():
    cmd = RawCodec()["ECU_DamperCmd"]
    assert cmd.encode(CmdStatus=1, CycleEcho=0x1234, I_Front_mA=2500, I_Rear_mA=300) == \
        cmd.encode_raw((0, 0, 1, 0x1234, 2500, 300))
    with pytest.raises(TypeError, match="ECU_DamperCmd.encode.*I_Rear_mA"):
        cmd.encode(CmdStatus=1, CycleEcho=0, I_Front_mA=0)
    with pytest.raises(TypeError, match="Nope"):
        cmd.encode(CmdStatus=1, CycleEcho=0, I_Front_mA=0, I_Rear_mA=0, Nope=1)
    with pytest.raises(CodecError, match="integers"):
        cmd.encode(CmdStatus=1, CycleEcho=0, I_Front_mA=0.5, I_Rear_mA=0)
