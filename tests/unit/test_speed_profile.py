"""Speed profiles: exact positions, speeds, inversion, validation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.errors import ParameterError
from plant.speed_profile import ConstantSpeed, PiecewiseLinearSpeed, kmh_to_mps, mps_to_kmh


def test_kmh_conversion():
    assert kmh_to_mps(50.0) == pytest.approx(13.8889, abs=1e-4)
    assert mps_to_kmh(kmh_to_mps(72.0)) == pytest.approx(72.0)
    np.testing.assert_allclose(kmh_to_mps(np.array([36.0, 108.0])), [10.0, 30.0])


def test_constant_speed():
    s = ConstantSpeed(13.9)
    t = np.linspace(0.0, 10.0, 11)
    np.testing.assert_allclose(s.positions_m(t), 13.9 * t)
    np.testing.assert_array_equal(s.speed_mps(t), np.full(11, 13.9))
    assert s.positions_m(2.0) == pytest.approx(27.8)
    assert s.time_at_position_s(139.0) == pytest.approx(10.0)


def test_piecewise_linear_exact_integral():
    # 0 -> 20 m/s in 10 s (100 m), hold 20 m/s for 5 s (100 m), then 20 -> 10 in 2 s (30 m).
    s = PiecewiseLinearSpeed([(0.0, 0.0), (10.0, 20.0), (15.0, 20.0), (17.0, 10.0)])
    assert s.positions_m(5.0) == pytest.approx(25.0, rel=1e-14)
    assert s.positions_m(10.0) == pytest.approx(100.0, rel=1e-14)
    assert s.positions_m(15.0) == pytest.approx(200.0, rel=1e-14)
    assert s.positions_m(17.0) == pytest.approx(230.0, rel=1e-14)
    assert s.positions_m(20.0) == pytest.approx(260.0, rel=1e-14)  # held at 10 m/s
    assert s.speed_mps(12.0) == 20.0
    assert s.speed_mps(16.0) == pytest.approx(15.0)
    assert s.speed_mps(-1.0) == 0.0


def test_piecewise_position_is_zero_at_time_zero_even_with_later_first_knot():
    s = PiecewiseLinearSpeed([(2.0, 10.0), (4.0, 20.0)])
    assert s.positions_m(0.0) == 0.0
    assert s.positions_m(2.0) == pytest.approx(20.0)  # 10 m/s held before the first knot
    assert s.positions_m(4.0) == pytest.approx(50.0)
    assert s.positions_m(-1.0) == pytest.approx(-10.0)


def test_piecewise_positions_match_numerical_integral():
    s = PiecewiseLinearSpeed([(0.0, 5.0), (3.0, 25.0), (7.0, 8.0), (9.0, 8.0), (12.0, 30.0)])
    t = np.linspace(0.0, 14.0, 140_001)
    x_num = np.concatenate(([0.0], np.cumsum(0.5 * np.diff(t) * (s.speed_mps(t)[1:] + s.speed_mps(t)[:-1]))))
    # Trapezoids on the fine grid err only in the steps that straddle a knot.
    np.testing.assert_allclose(s.positions_m(t), x_num, atol=1e-6)


@given(speeds=st.lists(st.floats(0.0, 50.0), min_size=1, max_size=6),
       gaps=st.lists(st.floats(0.1, 10.0), min_size=6, max_size=6))
@settings(max_examples=100, deadline=None)
def test_positions_monotone_and_inverse(speeds, gaps):
    times = np.concatenate(([0.0], np.cumsum(gaps[: len(speeds) - 1])))
    s = PiecewiseLinearSpeed(list(zip(times.tolist(), speeds)))
    t = np.linspace(0.0, times[-1] + 1.0, 400)
    x = s.positions_m(t)
    assert np.all(np.diff(x) >= -1e-9)
    moving = s.speed_mps(t) > 1e-3
    if np.any(moving) and speeds[-1] > 0.0:
        t_back = s.time_at_position_s(x[moving])
        np.testing.assert_allclose(s.positions_m(t_back), x[moving], atol=1e-7)


@pytest.mark.parametrize("points, field", [
    ([], "points"),
    ([(0.0, -1.0)], r"points\[0\].v_mps"),
    ([(0.0, 1.0), (1.0, math.nan)], r"points\[1\].v_mps"),
    ([(0.0, 1.0), (1.0, math.inf)], r"points\[1\].v_mps"),
    ([(0.0, 1.0), (0.0, 2.0)], r"points\[1\].t_s"),
    ([(1.0, 1.0), (0.5, 2.0)], r"points\[1\].t_s"),
    ([(math.nan, 1.0)], r"points\[0\].t_s"),
    ([(0.0, 1.0, 2.0)], r"points\[0\]"),
    ("fast", "points"),
])
def test_piecewise_validation_names_the_field(points, field):
    with pytest.raises(ParameterError, match=field):
        PiecewiseLinearSpeed(points)


@given(bad=st.one_of(st.floats(max_value=-1e-300), st.just(math.nan), st.just(math.inf),
                     st.just(-math.inf)))
@settings(max_examples=50, deadline=None)
def test_constant_speed_validation_names_the_field(bad):
    with pytest.raises(ParameterError, match="v_mps"):
        ConstantSpeed(bad)


def test_time_validation_and_unreachable_positions():
    with pytest.raises(ParameterError, match="t_s"):
        ConstantSpeed(10.0).positions_m(np.array([0.0, math.nan]))
    with pytest.raises(ParameterError, match="x_m"):
        PiecewiseLinearSpeed([(0.0, 10.0), (1.0, 0.0)]).time_at_position_s(6.0)
    with pytest.raises(ParameterError, match="v_mps"):
        ConstantSpeed(0.0).time_at_position_s(1.0)
