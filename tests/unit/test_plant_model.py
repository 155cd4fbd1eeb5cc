"""The 4-DOF equations: modal oracle, equilibrium, stops, tyre model and lift-off."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant.model import (CaseParams, derivatives, equilibrium_state, linear_modes_hz, linear_stiffness_matrix,
                         mass_matrix, outputs)
from plant.params import NO_STOPS, NOMINAL
from plant.suspension import lift_off, on_stop, spring_force_n, stop_force_n, tyre_dynamic_force_n, tyre_load_n

#: docs/model.md#linear-modes: undamped linear modes [Hz] (bounce, pitch, wheel hop x2).
MODES_HZ = (1.006, 1.276, 11.150, 11.152)
MODES_TOL_HZ = 1e-3


def test_linear_modes_match_the_oracle():
    f, shapes = linear_modes_hz(NOMINAL)
    np.testing.assert_allclose(f, MODES_HZ, atol=MODES_TOL_HZ)
    # The first mode is mostly body motion, the last two mostly wheel motion.
    assert np.argmax(np.abs(shapes[:, 0])) in (0, 1)
    assert np.argmax(np.abs(shapes[:, 3])) in (2, 3)


def test_equations_of_motion_linearise_to_the_modal_matrices():
    """A finite-difference Jacobian of the nonlinear equations (positions only, at rest,
    where the damper gives no force) equals -M^-1 K: the equations and the modal oracle agree."""
    cp = CaseParams.from_params(NOMINAL)
    x0 = equilibrium_state(0.0, 0.0, cp)
    i = np.array([0.95])
    h = 1e-7
    jac = np.empty((4, 4))
    for j in range(4):
        xp, xm = x0.copy(), x0.copy()
        xp[0, j] += h
        xm[0, j] -= h
        jac[:, j] = (derivatives(xp, np.zeros(1), np.zeros(1), i, i, cp)[0, 4:]
                     - derivatives(xm, np.zeros(1), np.zeros(1), i, i, cp)[0, 4:]) / (2 * h)
    expected = -np.linalg.solve(mass_matrix(NOMINAL), linear_stiffness_matrix(NOMINAL))
    np.testing.assert_allclose(jac, expected, rtol=1e-6, atol=1e-6)
    freqs = np.sort(np.sqrt(-np.linalg.eigvals(jac).real)) / (2 * np.pi)
    np.testing.assert_allclose(freqs, MODES_HZ, atol=MODES_TOL_HZ)


def test_equilibrium_on_any_road_has_zero_derivatives():
    params = [NOMINAL, dataclasses.replace(NOMINAL, l1_m=1.2, l2_m=1.3), dataclasses.replace(NOMINAL, unilateral_tyre=True)]
    cp = CaseParams.from_params(params)
    q1 = np.array([0.02, -0.05, 0.1])
    q2 = np.array([-0.01, 0.03, 0.1])
    x = equilibrium_state(q1, q2, cp)
    np.testing.assert_allclose(x[:, 2], q1)
    np.testing.assert_allclose(x[:, 3], q2)
    np.testing.assert_allclose(x[:, 0] + cp.l1_m * x[:, 1], q1, atol=1e-15)
    np.testing.assert_allclose(x[:, 0] - cp.l2_m * x[:, 1], q2, atol=1e-15)
    dx = derivatives(x, q1, q2, np.full(3, 0.3), np.full(3, 1.6), cp)
    np.testing.assert_allclose(dx, 0.0, atol=1e-12)


def test_signs_of_the_equations():
    """Push the front wheel up: the spring compresses, lifts the body and pitches it nose up."""
    cp = CaseParams.from_params(NOMINAL)
    x = equilibrium_state(0.0, 0.0, cp)
    x[0, 2] = 0.01  # y1 up by 1 cm, road still at 0
    dx = derivatives(x, np.zeros(1), np.zeros(1), np.ones(1), np.ones(1), cp)[0]
    assert dx[4] > 0 and dx[5] > 0  # body up, nose up
    assert dx[6] < 0  # the wheel is pushed back down by spring and tyre
    assert dx[7] == 0.0
    np.testing.assert_allclose(dx[4], 16_000 * 0.01 * (1 + 0.1 * 1e-4) / 650.0)


def test_outputs_consistent_with_derivatives():
    rng = np.random.default_rng(3)
    cp = CaseParams.from_params(NOMINAL, 5)
    x = rng.normal(0.0, [0.02, 0.01, 0.01, 0.01, 0.2, 0.1, 0.5, 0.5], size=(5, 8))
    q1, q2 = rng.normal(0, 0.01, 5), rng.normal(0, 0.01, 5)
    i1, i2 = rng.uniform(0.3, 1.6, 5), rng.uniform(0.3, 1.6, 5)
    dx = derivatives(x, q1, q2, i1, i2, cp)
    o = outputs(x, q1, q2, i1, i2, cp)
    np.testing.assert_array_equal(o.acc_y3_mps2, dx[:, 4])
    np.testing.assert_array_equal(o.acc_th_radps2, dx[:, 5])
    np.testing.assert_array_equal(o.acc_y1_mps2, dx[:, 6])
    np.testing.assert_array_equal(o.acc_y2_mps2, dx[:, 7])
    np.testing.assert_allclose(o.acc_body_front_mps2, dx[:, 4] + 1.44 * dx[:, 5])
    np.testing.assert_allclose(o.acc_body_rear_mps2, dx[:, 4] - 0.96 * dx[:, 5])
    np.testing.assert_allclose(o.d1_m, x[:, 0] + 1.44 * x[:, 1] - x[:, 2])
    np.testing.assert_allclose(o.tyre_load_front_n, NOMINAL.static_tyre_load_front_n - 190_000 * (x[:, 2] - q1))


def test_spring_is_cubic_and_odd():
    d = np.array([-0.1, 0.0, 0.05])
    np.testing.assert_allclose(spring_force_n(d, 16_000.0, 0.1), 16_000 * d + 0.1 * 16_000 * d**3)


def test_tyre_bilateral_and_unilateral_and_lift_off():
    static = NOMINAL.static_tyre_load_front_n
    kt = NOMINAL.kt_npm
    y = np.array([0.0, 0.01, 0.03])  # the last is above the static compression 1.56 cm
    n_bi = tyre_load_n(y, 0.0, kt, static, False)
    assert n_bi[2] < 0 and n_bi[0] == pytest.approx(static)
    n_uni = tyre_load_n(y, 0.0, kt, static, True)
    np.testing.assert_allclose(n_uni, np.maximum(n_bi, 0.0))
    f_uni = tyre_dynamic_force_n(y, 0.0, kt, static, True)
    assert f_uni[2] == pytest.approx(-static)  # a flying wheel feels only its lost static load
    np.testing.assert_array_equal(lift_off(y, 0.0, kt, static), [False, False, True])


def test_unilateral_tyre_changes_only_flying_wheels():
    cp_bi = CaseParams.from_params(NOMINAL)
    cp_uni = CaseParams.from_params(dataclasses.replace(NOMINAL, unilateral_tyre=True))
    x = equilibrium_state(0.0, 0.0, cp_bi)
    x[0, 2] = 0.05  # front wheel 5 cm above the road: off the ground
    x[0, 3] = 0.005  # rear wheel still on it
    args = (np.zeros(1), np.zeros(1), np.ones(1), np.ones(1))
    a_bi, a_uni = derivatives(x, *args, cp_bi)[0], derivatives(x, *args, cp_uni)[0]
    assert a_uni[7] == a_bi[7]
    assert a_uni[6] > a_bi[6]  # the road no longer pulls the wheel down
    o = outputs(x, *args, cp_uni)
    assert o.lift_off_front[0] and not o.lift_off_rear[0] and o.tyre_load_front_n[0] == 0.0


def _stop(d, p=NOMINAL):
    return stop_force_n(d, p.bump_travel_m, p.rebound_travel_m, p.stop_stiffness_npm, p.stop_onset_m)


def test_stop_force_is_zero_within_the_travel_and_restoring_beyond():
    p = NOMINAL
    inside = np.linspace(-p.bump_travel_m, p.rebound_travel_m, 1001)
    assert np.all(_stop(inside) == 0.0) and not on_stop(inside, p.bump_travel_m, p.rebound_travel_m).any()
    k, s, t = p.stop_stiffness_npm, p.stop_onset_m, p.rebound_travel_m
    # rebound (extension): pulls the body down like the spring; bump (compression): pushes it up
    assert _stop(t + 0.5 * s) == pytest.approx(k * (0.5 * s) ** 2 / (2 * s))
    assert _stop(t + 3 * s) == pytest.approx(k * (3 * s - 0.5 * s))
    assert _stop(-p.bump_travel_m - 3 * s) == pytest.approx(-k * (3 * s - 0.5 * s))
    beyond = np.array([-0.2, -0.1, 0.1, 0.2])
    assert np.all(np.sign(_stop(beyond)) == np.sign(beyond))
    assert on_stop(beyond, p.bump_travel_m, p.rebound_travel_m).all()
    # without stops (travel inf): never a force, never a contact, no inf or nan
    huge = np.array([-5.0, 5.0])
    assert np.all(_stop(huge, NO_STOPS) == 0.0) and not on_stop(huge, math.inf, math.inf).any()


def test_stop_force_is_continuously_differentiable():
    """Force and rate continuous at the contact (0, 0) and at the end of the onset (k*s/2, k)."""
    p = NOMINAL
    k, s = p.stop_stiffness_npm, p.stop_onset_m
    for edge, sign in ((p.rebound_travel_m, 1.0), (-p.bump_travel_m, -1.0)):
        for at in (edge, edge + sign * s):
            h = 1e-7
            lo, mid, hi = _stop(np.array([at - h, at, at + h]))
            assert abs(hi - lo) < 1e-5 * k * s  # continuous
            rate_lo, rate_hi = (mid - lo) / h, (hi - mid) / h
            assert abs(rate_hi - rate_lo) < 1e-3 * k  # the slope too: no kink
        # the rate rises linearly through the onset to the full stiffness
        d = edge + sign * np.array([0.25, 0.5, 0.75, 1.0, 2.0]) * s
        rate = np.gradient(_stop(d), d)
        assert np.all(np.diff(rate) >= -1e-6 * k) and rate[-1] == pytest.approx(k, rel=1e-6)


def test_equations_carry_the_stop_force_and_outputs_flag_the_contact():
    cp, cp_free = CaseParams.from_params(NOMINAL), CaseParams.from_params(NO_STOPS)
    assert cp.any_stops and not cp_free.any_stops
    x = equilibrium_state(0.0, 0.0, cp)
    x[0, 2] = 0.12  # front wheel 12 cm up: 3 cm into the bump stop
    args = (np.zeros(1), np.zeros(1), np.ones(1), np.ones(1))
    a, a_free = derivatives(x, *args, cp)[0], derivatives(x, *args, cp_free)[0]
    f_stop = _stop(np.array([-0.12]))[0]
    assert f_stop < 0  # compression: the stop pushes the body up and the wheel down
    assert a[4] - a_free[4] == pytest.approx(-f_stop / NOMINAL.m3_kg)
    assert a[6] - a_free[6] == pytest.approx(f_stop / NOMINAL.m1_kg)
    assert a[7] == a_free[7]  # the rear corner is within its travel
    o = outputs(x, *args, cp)
    assert o.on_stop_front[0] and not o.on_stop_rear[0]
    assert o.stop_force_front_n[0] == f_stop and o.stop_force_rear_n[0] == 0.0
    # within the travel the equations are those of the stop-free model, to the bit
    x[0, 2] = 0.05
    np.testing.assert_array_equal(derivatives(x, *args, cp), derivatives(x, *args, cp_free))
