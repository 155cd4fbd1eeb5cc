"""CDC damper map (Eq. 2) and its saturating inverse: round trip, passivity, saturation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.damper import (cdc_force_n, cdc_force_scalar_n, cdc_inverse_current_a, cdc_inverse_current_scalar_a,
                          make_force_scalar, make_inverse_scalar, small_velocity_slope_nspm)
from plant.params import NOMINAL, DamperParams

D = NOMINAL.damper
WIDE = DamperParams(i_min_a=0.0, i_max_a=2.0)
#: Round-trip tolerance on the current [A]: machine precision scaled by the map's gain.
ROUND_TRIP_TOL_A = 1e-12

velocities = st.floats(min_value=1e-6, max_value=3.0).flatmap(lambda v: st.sampled_from([v, -v]))


@settings(max_examples=300, deadline=None)
@given(frac=st.floats(0.0, 1.0), v=velocities, wide=st.booleans())
def test_inverse_round_trip_is_exact(frac, v, wide):
    d = WIDE if wide else D
    i = d.i_min_a + frac * (d.i_max_a - d.i_min_a)
    f = float(cdc_force_n(i, v, d))
    assert abs(float(cdc_inverse_current_a(f, v, d)) - i) <= ROUND_TRIP_TOL_A
    assert abs(cdc_inverse_current_scalar_a(cdc_force_scalar_n(i, v, d), v, d) - i) <= ROUND_TRIP_TOL_A
    assert abs(make_inverse_scalar(d)(make_force_scalar(d)(i, v), v) - i) <= ROUND_TRIP_TOL_A


@settings(max_examples=300, deadline=None)
@given(frac=st.floats(0.0, 1.0), v=st.floats(-5.0, 5.0))
def test_damper_is_passive_and_softens_with_current(frac, v):
    i = D.i_min_a + frac * (D.i_max_a - D.i_min_a)
    f = float(cdc_force_n(i, v, D))
    assert f * v >= 0.0
    assert abs(float(cdc_force_n(D.i_max_a, v, D))) <= abs(f) <= abs(float(cdc_force_n(D.i_min_a, v, D)))
    assert cdc_force_scalar_n(i, v, D) == pytest.approx(f, rel=1e-14, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(force=st.floats(-2e4, 2e4), v=st.floats(-3.0, 3.0))
def test_inverse_stays_in_range_and_matches_scalar(force, v):
    i = float(cdc_inverse_current_a(force, v, D))
    assert D.i_min_a <= i <= D.i_max_a
    assert cdc_inverse_current_scalar_a(force, v, D) == pytest.approx(i, abs=1e-12)
    assert make_inverse_scalar(D)(force, v) == pytest.approx(i, abs=1e-12)


def test_force_formula_values():
    # Eq. 2 by hand at one rebound and one compression point.
    assert float(cdc_force_n(1.0, 0.5, D)) == pytest.approx((4002.75 - 1567.91) * (1 - np.exp(-3.41 * 0.5 / 1.31)))
    assert float(cdc_force_n(1.0, -0.5, D)) == pytest.approx((-2002.45 + 801.58) * (1 - np.exp(-9.48 * 0.5 / 3.38)))
    assert float(cdc_force_n(1.0, 0.0, D)) == 0.0


def test_force_broadcasts():
    f = cdc_force_n(np.array([[0.3], [1.6]]), np.array([-1.0, 0.0, 1.0]), D)
    assert f.shape == (2, 3)
    assert np.all(f[:, 0] < 0) and np.all(f[:, 1] == 0) and np.all(f[:, 2] > 0)


def test_saturation_cases():
    # No force possible at V = 0: the soft end.
    assert float(cdc_inverse_current_a(500.0, 0.0, D)) == D.i_max_a
    assert cdc_inverse_current_scalar_a(500.0, 0.0, D) == D.i_max_a
    # A force of the wrong sign (active) or too small: soft end; too large: hard end.
    assert float(cdc_inverse_current_a(-100.0, 0.2, D)) == D.i_max_a
    assert float(cdc_inverse_current_a(1e6, 0.2, D)) == D.i_min_a
    assert float(cdc_inverse_current_a(-1e6, -0.2, D)) == D.i_min_a
    assert float(cdc_inverse_current_a(1e-3, 0.2, D)) == D.i_max_a


def test_small_velocity_slopes_match_physics_sheet():
    # docs/model.md#force-map: 9.2 kN s/m at 0.3 A and 3.9 kN s/m at 1.6 A, so a 300 N s/m
    # soft request always saturates at i_max.
    assert small_velocity_slope_nspm(0.3, D)[0] == pytest.approx(9.2e3, rel=0.01)
    assert small_velocity_slope_nspm(1.6, D)[0] == pytest.approx(3.9e3, rel=0.01)
    assert min(small_velocity_slope_nspm(1.6, D)) > 300.0
