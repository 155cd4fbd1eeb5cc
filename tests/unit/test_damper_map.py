"""Integer inverse damper map: table, round trip against the exact map, edges, any input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.config import EcuConfig
from ecu.controller_float import inverse_current_ma
from ecu.damper_map import _IDX_SHIFT, _X_MAX_Q24, InverseDamperMapQ, secant_table_q30
from ecu.fixed_point import INT32_MAX, INT32_MIN, div_round, rshift_round, sat_int32

#: integer map vs the exact inverse, unrounded: 0.5 mA of rounding + table/format error.
MAP_MAX_ERR_MA = 0.6
CFG = EcuConfig()
MAP = InverseDamperMapQ(CFG)


def _force_n(i_a: float, v_mps: float, c: EcuConfig = CFG) -> float:
    if v_mps > 0:
        return (c.damper_a0p_n + c.damper_a1p_n_per_a * i_a) * -math.expm1(-c.damper_b0p * v_mps / c.damper_v0p_mps)
    return (c.damper_a0m_n + c.damper_a1m_n_per_a * i_a) * -math.expm1(c.damper_b0m * v_mps / c.damper_v0m_mps)


def test_secant_table_is_one_at_zero_and_decreasing() -> None:
    t = secant_table_q30()
    assert t[0] == 1 << 30 and len(t) == 12 * 32 + 1
    assert all(a > b for a, b in zip(t, t[1:]))
    assert abs(t[32] / 2**30 - (1 - math.exp(-1.0))) < 1e-9


def test_shape_relative_error_bounded() -> None:
    for v in np.concatenate([np.geomspace(1e-3, 8.0, 3000), -np.geomspace(1e-3, 8.0, 3000)]):
        g = MAP.shape_q30(int(round(v * 2**24))) / 2**30
        if v > 0:
            ge = -math.expm1(-CFG.damper_b0p * v / CFG.damper_v0p_mps)
        else:
            ge = -math.expm1(CFG.damper_b0m * v / CFG.damper_v0m_mps)
        assert abs(g / ge - 1) < 5e-5, v


@pytest.mark.parametrize("v_mps", [0.006, 0.02, 0.1, 0.5, 1.5, -0.006, -0.03, -0.2, -1.0, -3.0])
def test_round_trip_of_the_exact_map(v_mps: float) -> None:
    for i_ma in range(CFG.current_min_ma, CFG.current_max_ma + 1, 37):
        f = _force_n(i_ma / 1000, v_mps)
        got = MAP.current_ma(int(round(f * 2**16)), int(round(v_mps * 2**24)))
        assert abs(got - i_ma) <= 1, (v_mps, i_ma, got)


def test_matches_the_plant_damper_copy() -> None:
    """The ECU's copy of the characteristic equals the plant's nominal damper (tests may import both)."""
    from plant.damper import cdc_inverse_current_a
    from plant.params import DamperParams

    d = DamperParams()
    rng = np.random.default_rng(3)
    v = rng.uniform(-1.5, 1.5, 2000)
    v = v[np.abs(v) > CFG.damper_deadband_mps]
    f = rng.uniform(-3000, 3000, v.size) * np.abs(v)
    ref = cdc_inverse_current_a(f, v, d) * 1000
    got = np.array([MAP.current_ma(int(round(fi * 2**16)), int(round(vi * 2**24))) for fi, vi in zip(f, v)])
    assert np.max(np.abs(got - ref)) <= MAP_MAX_ERR_MA


def test_edges_soft_end_and_hard_end() -> None:
    c = CFG
    assert MAP.current_ma(1000 << 16, 0) == c.current_max_ma            # V = 0: no force possible
    assert MAP.current_ma(1000 << 16, int(0.004 * 2**24)) == c.current_max_ma   # deadband
    assert MAP.current_ma(-500 << 16, int(0.3 * 2**24)) == c.current_max_ma     # push in rebound
    assert MAP.current_ma(500 << 16, int(-0.3 * 2**24)) == c.current_max_ma     # pull in compression
    assert MAP.current_ma(20000 << 16, int(0.3 * 2**24)) == c.current_min_ma    # beyond the hard end
    assert MAP.current_ma(-20000 << 16, int(-0.3 * 2**24)) == c.current_min_ma
    no_db = InverseDamperMapQ(dataclasses.replace(c, damper_deadband_mps=0.0))
    assert no_db.current_ma(1 << 16, 1) in (c.current_min_ma, c.current_max_ma)


def test_configured_range_is_used() -> None:
    m = InverseDamperMapQ(dataclasses.replace(CFG, current_min_ma=0, current_max_ma=2000))
    assert m.current_ma(0, 0) == 2000
    assert m.current_ma(30000 << 16, int(0.5 * 2**24)) == 0


@settings(max_examples=400, deadline=None)
@given(st.integers(INT32_MIN, INT32_MAX), st.integers(INT32_MIN, INT32_MAX))
def test_any_int32_input_gives_a_current_in_range(f_q16: int, v_q24: int) -> None:
    i = MAP.current_ma(f_q16, v_q24)
    assert type(i) is int and CFG.current_min_ma <= i <= CFG.current_max_ma
    r = inverse_current_ma(f_q16 / 2**16, v_q24 / 2**24, CFG)
    # far from the deadband edge the map is well conditioned: within rounding of the exact map
    if abs(v_q24) > 2 * MAP.deadband_q7_24:
        assert abs(i - r) <= 1.0


def test_saturated_flag_tells_hard_end_from_soft_end() -> None:
    dead = MAP.deadband_q7_24
    assert MAP.current_and_saturated_ma(1 << 30, max(dead - 1, 0)) == (CFG.current_max_ma, False)
    for vd in (1 << 22, -(1 << 22)):
        sign = 1 if vd > 0 else -1
        i, sat = MAP.current_and_saturated_ma(sign * (20000 << 16), vd)
        assert (i, sat) == (CFG.current_min_ma, True)
        i, sat = MAP.current_and_saturated_ma(sign * (1 << 16), vd)
        assert (i, sat) == (CFG.current_max_ma, False)
        i, sat = MAP.current_and_saturated_ma(-sign * (500 << 16), vd)
        assert (i, sat) == (CFG.current_max_ma, True)
        # inside the range: no saturation, same current as current_ma
        f = sign * (800 << 16)
        i, sat = MAP.current_and_saturated_ma(f, vd)
        assert CFG.current_min_ma < i < CFG.current_max_ma and not sat and i == MAP.current_ma(f, vd)


def _reference_current(m: InverseDamperMapQ, f: int, vd: int) -> tuple[int, bool]:
    """The map's docstring arithmetic spelled with the ecu.fixed_point helpers."""
    if abs(vd) < m.deadband_q7_24:
        return m.current_max_ma, False
    side = m.rebound if vd > 0 else m.compression
    x = rshift_round(side.rate_q24 * abs(vd), 24)
    if x >= _X_MAX_Q24:
        g = 1 << 30
    else:
        k, frac = x >> _IDX_SHIFT, x & ((1 << _IDX_SHIFT) - 1)
        s0 = m.table_q30[k]
        g = rshift_round((s0 + rshift_round((m.table_q30[k + 1] - s0) * frac, _IDX_SHIFT)) * x, 24)
    if g <= 0:
        return m.current_max_ma, False
    i_ma = div_round(1000 * (sat_int32(div_round(f << 30, g)) - side.a0_q16), side.a1_q16)
    if i_ma < m.current_min_ma:
        return m.current_min_ma, True
    if i_ma > m.current_max_ma:
        return m.current_max_ma, i_ma > div_round(-1000 * side.a0_q16, side.a1_q16)
    return i_ma, False


@settings(max_examples=300, deadline=None)
@given(st.integers(INT32_MIN, INT32_MAX) | st.integers(-5000, 5000) | st.sampled_from([0, INT32_MIN, INT32_MAX]),
       st.integers(INT32_MIN, INT32_MAX) | st.integers(-(1 << 25), 1 << 25) | st.integers(-50_000, 50_000))
def test_inlined_arithmetic_is_the_fixed_point_helpers(f_q15_16, vd_q7_24) -> None:
    """current_and_saturated_ma's inlined shifts and divisions give the helpers' integers."""
    m = InverseDamperMapQ(CFG)
    assert m.current_and_saturated_ma(f_q15_16, vd_q7_24) == _reference_current(m, f_q15_16, vd_q7_24)
