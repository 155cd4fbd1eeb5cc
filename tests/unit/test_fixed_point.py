"""ecu.fixed_point: C semantics of saturation, shifts and division; log2/exp2 by table."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu import fixed_point as fp

#: log2_q16 may undershoot the true log2 by at most this many Q16 LSB (interpolation chord
#: below a concave curve, plus truncation of the mantissa below 2^-30) ...
LOG2_MAX_ERR_LSB = 3.5
#: ... and overshoot it by at most this many (rounding of the table and the interpolation).
LOG2_MAX_OVER_LSB = 1.0
#: exp2_q16 relative error limit (chord above a convex curve, 1/64 octave segments).
EXP2_MAX_REL_ERR = 4e-5


def test_rom_tables_are_the_documented_values() -> None:
    assert fp.LOG2_TABLE_Q16 == tuple(round(math.log2(1 + k / 64) * 65536) for k in range(65))
    assert fp.EXP2_TABLE_Q30 == tuple(round(2 ** (k / 64) * 2 ** 30) for k in range(65))
    assert fp.TABLES_ROM_BYTES == 520


@pytest.mark.parametrize("fn,lo,hi", [(fp.sat_int16, -32768, 32767), (fp.sat_int32, -2**31, 2**31 - 1),
                                      (fp.sat_int64, -2**63, 2**63 - 1), (fp.sat_uint16, 0, 65535)])
def test_saturation_clamps_and_never_wraps(fn, lo, hi) -> None:
    assert fn(hi + 1) == hi and fn(lo - 1) == lo and fn(10**30) == hi and fn(-10**30) == lo
    assert fn(hi) == hi and fn(lo) == lo and fn(0) == 0


def test_generic_saturation_matches_named_ones() -> None:
    for x in (-2**40, -32769, -1, 0, 5, 32768, 2**40):
        assert fp.sat_signed(x, 16) == fp.sat_int16(x)
        assert fp.sat_unsigned(x, 16) == fp.sat_uint16(x)


@given(st.integers(-2**62, 2**62), st.integers(1, 40))
def test_rshift_round_is_round_half_up(x: int, n: int) -> None:
    exact = Fraction(x, 2**n)
    assert fp.rshift_round(x, n) == math.floor(exact + Fraction(1, 2))
    assert fp.rshift_trunc(x, n) == math.floor(exact)


def test_rshift_round_ties_go_to_plus_infinity_and_left_shift() -> None:
    assert fp.rshift_round(3, 1) == 2 and fp.rshift_round(-3, 1) == -1
    assert fp.rshift_round(5, 0) == 5 and fp.rshift_round(5, -2) == 20


@given(st.integers(-2**63, 2**63 - 1), st.integers(-2**31, 2**31).filter(lambda b: b != 0))
def test_div_trunc_truncates_towards_zero_like_c(a: int, b: int) -> None:
    q = fp.div_trunc(a, b)
    exact = Fraction(a, b)
    assert q == (math.floor(exact) if exact >= 0 else math.ceil(exact))
    # C99: a == (a/b)*b + a%b with |a%b| < |b| and the remainder taking the sign of a
    r = a - q * b
    assert abs(r) < abs(b) and (r == 0 or (r > 0) == (a > 0))


def test_div_trunc_differs_from_python_floor_and_division_by_zero_is_zero() -> None:
    assert fp.div_trunc(-7, 2) == -3 and -7 // 2 == -4
    assert fp.div_trunc(7, -2) == -3 and fp.div_trunc(-7, -2) == 3
    assert fp.div_trunc(5, 0) == 0 and fp.div_round(5, 0) == 0


@given(st.integers(-2**40, 2**40), st.integers(-2**20, 2**20).filter(lambda b: b != 0))
def test_div_round_is_nearest_ties_away(a: int, b: int) -> None:
    exact = Fraction(a, b)
    want = math.floor(abs(exact) + Fraction(1, 2)) * (1 if exact >= 0 else -1)
    assert fp.div_round(a, b) == want


def test_msb_and_clz() -> None:
    assert fp.msb_index(0) == -1 and fp.msb_index(1) == 0 and fp.msb_index(2**40 + 3) == 40
    assert fp.clz32(0) == 32 and fp.clz32(1) == 31 and fp.clz32(2**31) == 0
    assert fp.clz64(0) == 64 and fp.clz64(2**63) == 0 and fp.clz32(-1) == 0


def test_q_products_round_and_saturate() -> None:
    assert fp.mul_q31(-2**31, -2**31) == 2**31 - 1
    assert fp.mul_q31(2**30, 2**30) == 2**29
    assert fp.mul_q15(-32768, -32768) == 32767
    assert fp.mul_shift_round(3, 5, 1) == 8  # 7.5 rounds up


@settings(max_examples=500)
@given(st.integers(1, 2**64 - 1))
def test_log2_q16_error_bound(x: int) -> None:
    got = fp.log2_q16(x)
    want = math.log2(x) * 65536
    assert -LOG2_MAX_OVER_LSB <= want - got <= LOG2_MAX_ERR_LSB, (x, got, want)


def test_log2_q16_exact_powers_and_zero_sentinel() -> None:
    for e in range(64):
        assert fp.log2_q16(1 << e) == e << 16
    assert fp.log2_q16(0) == fp.LOG2_Q16_OF_ZERO and fp.log2_q16(-5) == fp.LOG2_Q16_OF_ZERO


def test_log2_array_equals_scalar() -> None:
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.integers(1, 2**62, 2000, dtype=np.int64), rng.integers(1, 5000, 500),
                        np.array([0, 1, 2, 3, 2**31 - 1, 2**31, 2**62], dtype=np.int64)])
    got = fp.log2_q16_array(x)
    assert got.dtype == np.int64
    assert [int(v) for v in got] == [fp.log2_q16(int(v)) for v in x]


@settings(max_examples=300)
@given(st.integers(-20 * 65536, 30 * 65536))
def test_exp2_q16_relative_error(y: int) -> None:
    got = fp.exp2_q16(y, 16)
    want = 2 ** (y / 65536) * 65536
    if want >= 2**20:  # away from the output's own rounding
        assert abs(got - want) / want <= EXP2_MAX_REL_ERR


def test_exp2_q16_saturates_and_underflows() -> None:
    assert fp.exp2_q16(100 << 16, 16) == fp.INT64_MAX
    assert fp.exp2_q16(-100 << 16, 16) == 0
    assert fp.exp2_q16(0, 30) == 2**30 and fp.exp2_q16(1 << 16, 16) == 2 << 16


def test_exp2_inverts_log2() -> None:
    for x in (3, 1000, 123456789, 2**40 + 12345):
        back = fp.exp2_q16(fp.log2_q16(x), 0)
        assert abs(back - x) / x < 1e-4
