"""Signal specs from the DBC and the one quantiser (dbc.signals)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dbc
from dbc.errors import CodecError
from dbc.signals import (message_specs, quantise, round_half_away, round_half_away_array, signal_limits,
                         signal_spec)

DB = dbc.load_database()


def test_specs_follow_the_dbc_for_every_signal():
    for msg in DB.messages:
        specs = message_specs(msg.name)
        assert list(specs) == [s.name for s in msg.signals]
        for s in msg.signals:
            spec = specs[s.name]
            lim = signal_limits(s)
            assert (spec.bits, spec.signed, spec.lsb, spec.offset, spec.unit) == (
                s.length, s.is_signed, s.scale, s.offset, s.unit or "")
            assert (spec.raw_min, spec.raw_max, spec.phys_min, spec.phys_max) == tuple(lim)
            assert 2.0 ** -spec.frac_bits == spec.lsb  # every factor of this matrix is a power of two


@pytest.mark.parametrize("message, signal, q_format, frac_bits", [
    (dbc.MSG_ACCEL_AXLE, "AccAxleFront", "q9_6", 6),
    (dbc.MSG_ACCEL_BODY, "AccBodyCoM", "q5_10", 10),
    (dbc.MSG_VEHICLE_SPEED, "VehicleSpeed", "uq8_8", 8),
    (dbc.MSG_ECU_STATUS, "LogGdEstimate", "q5_10", 10),
    (dbc.MSG_ECU_STATUS, "ClassifierError", "uq8_6", 6),
    (dbc.MSG_ECU_STATUS, "Beta", "uq1_7", 7),
    (dbc.MSG_TRUTH, "Distance", "uq20_4", 4),
    (dbc.MSG_DAMPER_CMD, "I_Front_mA", "uq12_0", 0),
])
def test_q_formats(message, signal, q_format, frac_bits):
    spec = signal_spec(message, signal)
    assert spec.q_format == q_format and spec.frac_bits == frac_bits


def test_ranges_and_symmetric_limit():
    axle = signal_spec(dbc.MSG_ACCEL_AXLE, "AccAxleFront")
    assert (axle.raw_min, axle.raw_max, axle.raw_symmetric_max) == (-32767, 32767, 32767)
    cmd = signal_spec(dbc.MSG_DAMPER_CMD, "I_Rear_mA")
    assert (cmd.raw_min, cmd.raw_max, cmd.raw_symmetric_max) == (0, 2500, 2500)


def test_unknown_names_raise_codec_error():
    with pytest.raises(CodecError, match="Nope"):
        signal_spec("Nope", "X")
    with pytest.raises(CodecError, match="X"):
        signal_spec(dbc.MSG_ACCEL_AXLE, "X")


def test_specs_of_a_given_database_equal_the_cached_default():
    assert message_specs(dbc.MSG_ECU_STATUS, DB) == message_specs(dbc.MSG_ECU_STATUS)


def test_quantiser_rounds_half_away_from_zero_and_saturates():
    lsb = 2.0**-6
    assert [quantise(x * lsb, lsb, -32768, 32767) for x in (0.5, 1.5, 2.5, -0.5, -1.5, -2.5, 0.49, -0.49)] == \
        [1, 2, 3, -1, -2, -3, 0, 0]
    assert quantise(1e9, lsb, -32767, 32767) == 32767 and quantise(-1e9, lsb, -32767, 32767) == -32767
    speed = signal_spec(dbc.MSG_VEHICLE_SPEED, "VehicleSpeed")
    assert speed.to_raw(-1.0) == 0 and speed.to_raw(300.0) == 90 * 256 and speed.to_raw(13.0) == 13 * 256
    assert speed.to_phys(speed.to_raw(13.0)) == 13.0
    assert signal_spec(dbc.MSG_ACCEL_AXLE, "AccAxleFront").raw_within(490.0) == int(490.0 * 64)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_scalar_and_array_rounding_agree(x):
    r = round_half_away(x)
    assert r == int(round_half_away_array(np.array([x]))[0])
    assert abs(r - x) <= 0.5 and (abs(r - x) < 0.5 or abs(r) > abs(x))  # halves go away from zero
    assert r == math.copysign(math.floor(abs(x) + 0.5), x)
