"""RK4 integration: rest stays at rest, scalar = batch, dt convergence, error reporting."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant.errors import ParameterError, SimulationError
from plant.params import NO_STOPS, NOMINAL
from plant.reference_control import CombinedController, HybridController, PassiveController
from plant.road import RoadSegment, axle_inputs, generate_road_profile, temporal_road_inputs
from plant.simulate import HalfCarPlant, simulate_batch

V_MPS = 50 / 3.6
#: Scalar and batch paths agree to this [m, m/s, m/s^2, N/1e5] (docs/model.md#integration).
SCALAR_BATCH_TOL = 1e-9
#: Halving dt (1 ms -> 0.5 ms) changes the class-C RMS accelerations by less than this, relative.
DT_CONVERGENCE_REL_TOL = 1e-5
#: ... and the RMS deflections by less than this (the damper map's kink at V = 0 lowers
#: RK4's order; measured ~1e-5).
DT_CONVERGENCE_DEFL_REL_TOL = 5e-5


def _road(level=2, seed=7, length_m=20.0, dt_s=1e-3, ds_m=0.005, params=NOMINAL):
    """Front/rear inputs of one road profile sampled at dt (the same continuous road for any dt)."""
    profile = generate_road_profile([RoadSegment(length_m + 1.0, level=level)], seed=seed, ds_m=ds_m)
    n = int(round(length_m / V_MPS / dt_s))
    x = np.arange(n + 1) * dt_s * V_MPS
    return axle_inputs(profile, x, params.wheelbase_m)


def _run_scalar(params, ctrl, q1, q2, case=0):
    plant = HalfCarPlant(params)
    first = plant.reset(float(q1[0]), float(q2[0]))
    law = ctrl.scalar_law(params, case)
    q1l, q2l = q1.tolist(), q2.tolist()
    samples, currents = [first], []
    for k in range(len(q1l) - 1):
        i1, i2 = law(plant.state)
        currents.append((i1, i2))
        samples.append(plant.step(i1, i2, q1l[k], q1l[k + 1], q2l[k], q2l[k + 1]))
    return samples, np.array(currents)


@pytest.mark.parametrize("ctrl", [PassiveController(), HybridController(1.0), HybridController(0.3)],
                         ids=["passive", "hybrid1", "hybrid0.3"])
@pytest.mark.parametrize("level", [2, 4])
def test_scalar_and_batch_paths_agree(ctrl, level):
    params = dataclasses.replace(NOMINAL, unilateral_tyre=(level == 4))
    q1, q2 = _road(level=level, length_m=15.0, params=params)
    r = simulate_batch(params, q1, q2, ctrl)
    samples, currents = _run_scalar(params, ctrl, q1, q2)
    states = np.array([s.state for s in samples])
    np.testing.assert_allclose(states, r.states[0], rtol=0, atol=SCALAR_BATCH_TOL)
    np.testing.assert_allclose(currents[:, 0], r.i_front_a[0], rtol=0, atol=SCALAR_BATCH_TOL)
    for name in ("acc_y3_mps2", "acc_th_radps2", "acc_y1_mps2", "acc_y2_mps2", "acc_body_front_mps2",
                 "acc_body_rear_mps2", "d1_m", "d2_m"):
        np.testing.assert_allclose([getattr(s, name) for s in samples], getattr(r, name)[0],
                                   rtol=0, atol=SCALAR_BATCH_TOL, err_msg=name)
    np.testing.assert_allclose([s.tyre_load_front_n for s in samples], r.tyre_load_front_n[0], rtol=0, atol=1e-6)
    np.testing.assert_array_equal([s.lift_off_rear for s in samples], r.lift_off_rear[0])
    if level == 4:
        assert r.lift_off_front.any()  # the test covers the unilateral branch


@pytest.mark.parametrize("unilateral", [False, True], ids=["bilateral", "unilateral"])
def test_scalar_and_batch_paths_agree_on_the_stops(unilateral):
    """Class F at 50 km/h reaches both stops: the scalar stepper's stop force is the batch's."""
    params = dataclasses.replace(NOMINAL, unilateral_tyre=unilateral)
    q1, q2 = _road(level=5, seed=1, length_m=25.0, params=params)
    ctrl = HybridController(0.3)
    r = simulate_batch(params, q1, q2, ctrl)
    samples, _ = _run_scalar(params, ctrl, q1, q2)
    assert r.on_stop_front.any() and r.on_stop_rear.any()
    d = np.concatenate([r.d1_m[0], r.d2_m[0]])
    assert d.max() > params.rebound_travel_m and d.min() < -params.bump_travel_m  # both stops
    np.testing.assert_allclose(np.array([s.state for s in samples]), r.states[0], rtol=0, atol=SCALAR_BATCH_TOL)
    for name in ("acc_y3_mps2", "acc_th_radps2", "acc_y1_mps2", "acc_y2_mps2", "d1_m", "d2_m"):
        np.testing.assert_allclose([getattr(s, name) for s in samples], getattr(r, name)[0],
                                   rtol=0, atol=SCALAR_BATCH_TOL, err_msg=name)
    np.testing.assert_array_equal([s.on_stop_front for s in samples], r.on_stop_front[0])
    np.testing.assert_array_equal([s.on_stop_rear for s in samples], r.on_stop_rear[0])


def test_stops_change_nothing_until_they_are_reached():
    """Class C never reaches 9 cm: with and without stops the runs are identical to the bit;
    class F reaches them, and the stops bound the deflection the stop-free model lets grow."""
    q1c, q2c = _road(level=2, seed=5, length_m=30.0)
    for ctrl in (PassiveController(), HybridController(1.0)):
        a = simulate_batch(NOMINAL, q1c, q2c, ctrl)
        b = simulate_batch(NO_STOPS, q1c, q2c, ctrl)
        assert not a.on_stop_front.any() and not a.on_stop_rear.any()
        np.testing.assert_array_equal(a.states, b.states)
        sa, _ = _run_scalar(NOMINAL, ctrl, q1c, q2c)
        sb, _ = _run_scalar(NO_STOPS, ctrl, q1c, q2c)
        assert [s.state for s in sa] == [s.state for s in sb]
    q1f, q2f = _road(level=5, seed=3, length_m=25.0)
    with_stops = simulate_batch(NOMINAL, q1f, q2f, HybridController(0.3))
    free = simulate_batch(NO_STOPS, q1f, q2f, HybridController(0.3))
    d_stops = np.abs(np.concatenate([with_stops.d1_m, with_stops.d2_m], axis=1)).max()
    d_free = np.abs(np.concatenate([free.d1_m, free.d2_m], axis=1)).max()
    assert d_free > 0.2 and d_stops < 0.75 * d_free
    assert not free.on_stop_front.any() and np.all(free.stop_force_front_n == 0.0)


def test_dt_convergence_on_the_stops():
    """The stop is smooth (C1), so RK4 converges through the contacts: halving dt on class F
    moves the largest deflection and the RMS accelerations by < 1e-3 (measured ~1e-5..1e-4)."""
    _, q1, q2 = temporal_road_inputs(RoadSegment(30.0, level=5), V_MPS, 1e-3, None, 3, NOMINAL.wheelbase_m)
    ctrl = HybridController(0.3)
    coarse = simulate_batch(NOMINAL, q1, q2, ctrl, dt_s=1e-3)
    fine = simulate_batch(NOMINAL, _refine(q1), _refine(q2), ctrl, dt_s=5e-4, control_period_steps=2)
    assert coarse.on_stop_front.any()
    for name in ("acc_y3_mps2", "acc_th_radps2", "acc_y1_mps2"):
        a, b = _rms(getattr(coarse, name)[0]), _rms(getattr(fine, name)[0][::2])
        assert abs(a - b) / b < 1e-3, (name, abs(a - b) / b)
    for name in ("d1_m", "d2_m"):
        a, b = np.abs(getattr(coarse, name)[0]).max(), np.abs(getattr(fine, name)[0][::2]).max()
        assert abs(a - b) / b < 1e-3, (name, abs(a - b) / b)


def test_batch_cases_are_independent_and_per_case_beta_matches_scalar():
    q1a, q2a = _road(seed=1, length_m=10.0)
    q1b, q2b = _road(seed=2, length_m=10.0)
    params = [NOMINAL, NOMINAL.scaled(body_mass_factor=1.3, tyre_stiffness_factor=0.6)]
    ctrl = HybridController(np.array([0.6, 1.0]))
    r = simulate_batch(params, np.stack([q1a, q1b]), np.stack([q2a, q2b]), ctrl)
    samples, _ = _run_scalar(params[1], ctrl, q1b, q2b, case=1)
    np.testing.assert_allclose(np.array([s.state for s in samples]), r.states[1], atol=SCALAR_BATCH_TOL)
    alone = simulate_batch(params[0], q1a, q2a, HybridController(0.6))
    np.testing.assert_array_equal(alone.states[0], r.states[0])


@pytest.mark.parametrize("ctrl", [PassiveController(), HybridController(1.0)], ids=["passive", "hybrid"])
def test_rest_stays_at_rest(ctrl):
    """A level road, a constant offset and a constant grade between the axles: no motion."""
    n = 2000
    q1 = np.stack([np.zeros(n + 1), np.full(n + 1, 0.05), np.full(n + 1, 0.02)])
    q2 = np.stack([np.zeros(n + 1), np.full(n + 1, 0.05), np.full(n + 1, -0.03)])
    r = simulate_batch(NOMINAL, q1, q2, ctrl)
    np.testing.assert_allclose(r.states[:, :, 4:], 0.0, atol=1e-14)
    np.testing.assert_allclose(r.states, np.repeat(r.states[:, :1], n + 1, axis=1), atol=1e-14)
    for name in ("acc_y3_mps2", "acc_th_radps2", "acc_y1_mps2", "acc_y2_mps2", "d1_m", "d2_m"):
        np.testing.assert_allclose(getattr(r, name), 0.0, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(r.tyre_load_front_n, NOMINAL.static_tyre_load_front_n, rtol=1e-12)
    assert not r.lift_off_front.any()
    plant = HalfCarPlant(NOMINAL)
    plant.reset(0.02, -0.03)
    law = ctrl.scalar_law(NOMINAL)
    x0 = plant.state
    for _ in range(500):
        i1, i2 = law(plant.state)
        s = plant.step(i1, i2, 0.02, 0.02, -0.03, -0.03)
    np.testing.assert_allclose(s.state, x0, atol=1e-14)


def _rms(a):
    return np.sqrt(np.mean(a**2, axis=-1))


def _refine(q):
    """Twice the samples of a piecewise-linear input: the same continuous q(t)."""
    out = np.empty(2 * len(q) - 1)
    out[::2] = q
    out[1::2] = 0.5 * (q[:-1] + q[1:])
    return out


#: the controllers of the dt convergence test, one case each of one batch
DT_CONVERGENCE_CTRLS = {"passive": PassiveController(), "skyhook": HybridController(1.0),
                        "groundhook": HybridController(0.0)}


@pytest.fixture(scope="module")
def dt_pair():
    """Class C at 1 ms and at 0.5 ms, each controller a case of one batch (a combined
    controller gives each case exactly what it gives alone: test_plant_table4)."""
    _, q1, q2 = temporal_road_inputs(RoadSegment(40.0, level=2), V_MPS, 1e-3, None, 11, NOMINAL.wheelbase_m)
    n = len(DT_CONVERGENCE_CTRLS)
    ctrl = CombinedController([(c, [k]) for k, c in enumerate(DT_CONVERGENCE_CTRLS.values())])
    coarse = simulate_batch(NOMINAL, np.tile(q1, (n, 1)), np.tile(q2, (n, 1)), ctrl, dt_s=1e-3)
    fine = simulate_batch(NOMINAL, np.tile(_refine(q1), (n, 1)), np.tile(_refine(q2), (n, 1)), ctrl, dt_s=5e-4,
                          control_period_steps=2)
    return coarse, fine


@pytest.mark.parametrize("case", range(len(DT_CONVERGENCE_CTRLS)), ids=list(DT_CONVERGENCE_CTRLS))
def test_dt_convergence_class_c(dt_pair, case):
    """Halving dt changes class-C RMS figures by < the stated tolerances (docs/model.md#integration).

    What is held fixed is the system: the same continuous road input (piecewise linear on
    the 1 ms grid) and the same 1 ms control period (the controller's sample rate is part
    of the closed loop, so the 0.5 ms run holds each current for two steps); RMS over the
    common 1 ms samples. Measured: ~1e-6 on the accelerations, ~1e-5 on the deflections.
    """
    coarse, fine = dt_pair
    for name, tol in (("acc_y3_mps2", DT_CONVERGENCE_REL_TOL), ("acc_th_radps2", DT_CONVERGENCE_REL_TOL),
                      ("d1_m", DT_CONVERGENCE_DEFL_REL_TOL), ("d2_m", DT_CONVERGENCE_DEFL_REL_TOL)):
        a = _rms(getattr(coarse, name)[case])
        b = _rms(getattr(fine, name)[case][::2])
        assert abs(a - b) / b < tol, (name, abs(a - b) / b)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
def test_non_finite_state_raises_with_time_and_state():
    n = 100
    q1 = np.zeros(n + 1)
    q1[50:] = 1e305  # finite input whose tyre force overflows
    with pytest.raises(SimulationError, match=r"t=0\.0500 s \(step 50\) in case 0: y3_m=.*y1_m=") as info:
        simulate_batch(NOMINAL, q1, np.zeros(n + 1), PassiveController())
    assert "q1_m=1e+305" in str(info.value)
    plant = HalfCarPlant(NOMINAL)
    plant.reset(0.0, 0.0)
    plant.step(0.95, 0.95, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(SimulationError, match=r"t=0\.0020 s \(step 2\).*y1_m=(nan|inf|-inf)"):
        plant.step(0.95, 0.95, 0.0, float("nan"), 0.0, 0.0)
    assert plant.step_count == 1  # the bad step was not taken


def test_bad_inputs_are_parameter_errors():
    z = np.zeros(11)
    with pytest.raises(ParameterError, match="dt_s"):
        simulate_batch(NOMINAL, z, z, PassiveController(), dt_s=0.01)
    with pytest.raises(ParameterError, match="dt_s"):
        HalfCarPlant(NOMINAL, dt_s=float("nan"))
    with pytest.raises(ParameterError, match="q_front_m"):
        simulate_batch(NOMINAL, np.r_[z, np.nan], np.r_[z, 0.0], PassiveController())
    with pytest.raises(ParameterError, match="same shape"):
        simulate_batch(NOMINAL, z, np.zeros(12), PassiveController())
    with pytest.raises(ParameterError, match="params has 2 cases"):
        simulate_batch([NOMINAL, NOMINAL], np.zeros((3, 11)), np.zeros((3, 11)), PassiveController())


def test_result_shapes_time_and_progress():
    calls = []
    q1, q2 = _road(length_m=3.0)
    r = simulate_batch([NOMINAL] * 3, q1, q2, HybridController(), progress=calls.append)
    n = len(q1) - 1
    assert r.n_cases == 3 and r.n_steps == n
    assert r.states.shape == (3, n + 1, 8) and r.i_front_a.shape == (3, n) and r.acc_y3_mps2.shape == (3, n + 1)
    np.testing.assert_allclose(r.t_s[-1], n * 1e-3)
    assert calls[-1] == 1.0 and len(calls) <= 101 and calls == sorted(calls)
    # Starting state: equilibrium on the road.
    np.testing.assert_allclose(r.states[:, 0, 2], q1[0])
    np.testing.assert_allclose(r.d1_m[:, 0], 0.0, atol=1e-15)


def test_plant_accessors_and_midpoint_road():
    plant = HalfCarPlant(NOMINAL)
    plant.reset(0.0, 0.0)
    s = plant.step(0.5, 0.5, 0.0, 0.002, 0.0, 0.0)
    assert plant.accelerations() == (s.acc_y3_mps2, s.acc_th_radps2, s.acc_y1_mps2, s.acc_y2_mps2)
    assert plant.deflections_m() == (s.d1_m, s.d2_m)
    assert plant.t_s == pytest.approx(1e-3)
    # An explicit midpoint equal to the mean is the default.
    other = HalfCarPlant(NOMINAL)
    other.reset(0.0, 0.0)
    assert other.step(0.5, 0.5, 0.0, 0.002, 0.0, 0.0, q1_mid_m=0.001, q2_mid_m=0.0).state == s.state
