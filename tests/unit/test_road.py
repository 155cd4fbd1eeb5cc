"""ISO 8608 road generation: class constants, PSD, variance, correlation, segments, axles."""

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.errors import ParameterError
from plant.road import (
    ALPHA_1PM,
    N0_CYCLES_PER_M,
    RoadProfile,
    RoadSegment,
    axle_inputs,
    class_bounds_gd_n0_m3,
    draw_gd_in_class,
    generate_road_profile,
    iso_gd_n0_m3,
    level_of_gd,
    psd_first_order_m3,
    rho_m_from_gd,
    temporal_road_inputs,
    welch_gd_n0_m3,
)
from plant.speed_profile import ConstantSpeed, PiecewiseLinearSpeed

#: Welch estimate of log10 Gd(n0) (line fitted over FIT_BAND) vs the class value, decades.
#: 20 seeds of a 10 km road give a spread of 0.014 decades; 0.05 leaves room for other seeds
#: (docs/model.md#roughness-from-the-iso-class).
GD_N0_TOL_DECADES = 0.05
#: Mean log10 ratio of the Welch PSD to the first-order model PSD over FIT_BAND, decades
#: (spread over 20 seeds: 0.005).
PSD_SHAPE_TOL_DECADES = 0.02
#: Band of the Gd(n0) fit, cycles/m.
FIT_BAND = (0.05, 1.0)
#: Welch segment length, m (resolution 0.01 cycles/m, five bins below n0).
WELCH_SEGMENT_M = 100.0
#: Relative tolerance of variance estimates (about 4 standard errors of each estimate).
VAR_REL_TOL = 0.05
WHEELBASE_M = 2.4

# The paper's Table 2 rho values (m), ten times too large (docs/model.md#roughness-from-the-iso-class).
TABLE2_RHO_M = (0.0377, 0.0754, 0.151, 0.302, 0.603, 1.206, 2.413, 4.825)


def welch_psd_in_band(profile: RoadProfile) -> tuple[np.ndarray, np.ndarray]:
    """Hann-Welch PSD of a profile over FIT_BAND."""
    nperseg = int(round(WELCH_SEGMENT_M / profile.ds_m))
    n, psd = scipy.signal.welch(profile.q_m, fs=1.0 / profile.ds_m, window="hann", nperseg=nperseg)
    band = (n >= FIT_BAND[0]) & (n <= FIT_BAND[1])
    return n[band], psd[band]


# --------------------------------------------------------------------------- constants


def test_iso_class_centres_and_boundaries():
    assert iso_gd_n0_m3(0) == pytest.approx(16e-6)
    assert iso_gd_n0_m3("C") == pytest.approx(256e-6)
    assert iso_gd_n0_m3(7) == pytest.approx(16e-6 * 4**7)
    assert level_of_gd(31.999e-6) == 0
    assert level_of_gd(32e-6) == 1
    assert level_of_gd(127.9e-6) == 1
    assert level_of_gd(128e-6) == 2
    assert level_of_gd(1e-9) == 0
    assert level_of_gd(1.0) == 7
    assert list(level_of_gd(np.array([iso_gd_n0_m3(k) for k in range(8)]))) == list(range(8))


def test_rho_of_classes_a_and_c():
    assert rho_m_from_gd(iso_gd_n0_m3(0)) == pytest.approx(3.83e-3, abs=0.005e-3)
    assert rho_m_from_gd(iso_gd_n0_m3(2)) == pytest.approx(15.3e-3, abs=0.05e-3)


def test_table2_over_ten_is_iso_within_three_percent():
    for level, rho_table2 in enumerate(TABLE2_RHO_M):
        assert rho_table2 / 10.0 == pytest.approx(rho_m_from_gd(iso_gd_n0_m3(level)), rel=0.03)


def test_class_c_first_order_psd_at_n0():
    # Table 2's rho/10 gives 249e-6 at n0; the ISO rho gives 256e-6
    # (docs/model.md#roughness-from-the-iso-class).
    assert psd_first_order_m3(N0_CYCLES_PER_M, TABLE2_RHO_M[2] / 10.0) == pytest.approx(249e-6, rel=0.005)
    rho_c = rho_m_from_gd(iso_gd_n0_m3(2))
    assert psd_first_order_m3(N0_CYCLES_PER_M, rho_c) == pytest.approx(256e-6, rel=1e-12)


def test_first_order_psd_integrates_to_variance():
    rho = 0.0153
    n = np.linspace(0.0, 2000.0, 2_000_001)
    area = scipy.integrate.trapezoid(psd_first_order_m3(n, rho, ALPHA_1PM), n)
    # The tail beyond n_max is 4 rho^2 alpha / (4 pi^2 n_max) of rho^2 (~6e-6 here).
    assert area == pytest.approx(rho**2, rel=1e-4)


@given(level=st.integers(0, 7), seed=st.integers(0, 2**32 - 1))
@settings(max_examples=200, deadline=None)
def test_drawn_gd_stays_in_its_class(level, seed):
    gd = draw_gd_in_class(level, np.random.Generator(np.random.PCG64(seed)))
    lower, upper = class_bounds_gd_n0_m3(level)
    assert lower <= gd < upper
    assert level_of_gd(gd) == level


def test_drawn_gd_covers_the_class_log_uniformly():
    rng = np.random.Generator(np.random.PCG64(5))
    logs = np.log10([draw_gd_in_class(3, rng) for _ in range(4000)]) - math.log10(iso_gd_n0_m3(3))
    half_width = math.log10(2.0)
    assert logs.min() == pytest.approx(-half_width, abs=0.01)
    assert logs.max() == pytest.approx(half_width, abs=0.01)
    # Uniform on [-w, w]: variance w^2/3.
    assert np.var(logs) == pytest.approx(half_width**2 / 3.0, rel=VAR_REL_TOL)


# --------------------------------------------------------------------------- PSD


@pytest.mark.parametrize("level, seed", [(0, 11), (2, 12), (4, 13), (7, 14)])
def test_generated_psd_matches_iso_class(level, seed):
    profile = generate_road_profile([RoadSegment(10_000.0, level=level)], seed=seed)
    gd_est, slope = welch_gd_n0_m3(profile.q_m, profile.ds_m, FIT_BAND, WELCH_SEGMENT_M)
    assert abs(math.log10(gd_est / iso_gd_n0_m3(level))) < GD_N0_TOL_DECADES
    assert level_of_gd(gd_est) == level
    # The first-order PSD bends below its corner: the free line over the band is a bit flatter.
    assert slope == pytest.approx(-1.98, abs=0.1)
    n, psd = welch_psd_in_band(profile)
    shape = np.mean(np.log10(psd / psd_first_order_m3(n, profile.segments[0].rho_m())))
    assert abs(shape) < PSD_SHAPE_TOL_DECADES


def test_generated_psd_matches_a_gd_drawn_near_a_class_boundary():
    gd = class_bounds_gd_n0_m3(3)[1] * 0.97  # just inside D, 0.013 decades from E
    profile = generate_road_profile([RoadSegment(10_000.0, gd_n0_m3=gd)], seed=21)
    gd_est, _ = welch_gd_n0_m3(profile.q_m, profile.ds_m, FIT_BAND, WELCH_SEGMENT_M)
    assert abs(math.log10(gd_est / gd)) < GD_N0_TOL_DECADES
    assert profile.level_at(5000.0) == 3


def test_variance_is_rho_squared():
    # A coarse grid is as exact as a fine one (exact discretisation) and gives a long road:
    # 200 km = 22 000 correlation lengths, relative standard error ~1 %.
    profile = generate_road_profile([RoadSegment(200_000.0, level=2)], seed=3, ds_m=0.5)
    assert np.var(profile.q_m) == pytest.approx(profile.segments[0].rho_m() ** 2, rel=VAR_REL_TOL)
    assert abs(np.mean(profile.q_m)) < 0.05 * profile.segments[0].rho_m()


def test_autocovariance_is_exponential_in_distance():
    profile = generate_road_profile([RoadSegment(200_000.0, level=2)], seed=4, ds_m=0.5)
    q = profile.q_m
    rho2 = profile.segments[0].rho_m() ** 2
    for lag_m in (0.5, 4.5, 9.0):
        lag = int(round(lag_m / profile.ds_m))
        cov = np.mean(q[:-lag] * q[lag:])
        assert cov == pytest.approx(rho2 * math.exp(-ALPHA_1PM * lag_m), rel=2 * VAR_REL_TOL)


# --------------------------------------------------------------------------- segments


def _ensemble(segments, n_roads, ds_m, lead_in_m=0.0):
    return np.array([generate_road_profile(segments, seed=s, ds_m=ds_m, lead_in_m=lead_in_m).q_m
                     for s in range(n_roads)])


def test_stationary_from_the_first_sample_and_across_a_same_class_boundary():
    # Class C given once by level and once by its Gd: the variance is rho^2 everywhere,
    # at the very first sample (stationary start), and on both sides of the boundary.
    segs = [RoadSegment(20.0, level=2), RoadSegment(20.0, gd_n0_m3=iso_gd_n0_m3(2))]
    q = _ensemble(segs, 3000, ds_m=0.5)
    rho2 = segs[0].rho_m() ** 2
    var = np.mean(q**2, axis=0)
    # Standard error of each point: sqrt(2/3000) = 2.6 %; take 4.5 of them.
    assert np.all(np.abs(var / rho2 - 1.0) < 0.12)
    # The boundary step (index 40, x = 20 m) shows no jump relative to its neighbours.
    assert abs(var[38:43].mean() / rho2 - 1.0) < VAR_REL_TOL * 1.5


def test_variance_relaxes_exactly_across_a_class_change():
    # Discrete process: var[k+1] = phi^2 var[k] + rho_b^2 (1 - phi^2) after the boundary.
    ds = 0.5
    segs = [RoadSegment(10.0, level=1), RoadSegment(30.0, level=3)]
    q = _ensemble(segs, 3000, ds_m=ds)
    rho_a2, rho_b2 = segs[0].rho_m() ** 2, segs[1].rho_m() ** 2
    k = np.arange(q.shape[1])
    steps_after = np.maximum(k - int(round(10.0 / ds)), 0)
    expected = rho_b2 + (rho_a2 - rho_b2) * math.exp(-2 * ALPHA_1PM * ds) ** steps_after
    assert np.all(np.abs(np.mean(q**2, axis=0) / expected - 1.0) < 0.12)


def test_truth_along_the_road():
    gd_b = 50e-6
    segs = [RoadSegment(100.0, level="C"), RoadSegment(50.0, gd_n0_m3=gd_b), RoadSegment(25.0, level=5)]
    profile = generate_road_profile(segs, seed=1)
    assert profile.total_length_m == pytest.approx(175.0)
    assert profile.lead_in_m >= WHEELBASE_M
    x = np.array([-5.0, 0.0, 99.99, 100.0, 149.0, 150.0, 175.0])
    assert list(profile.segment_at(x)) == [0, 0, 0, 1, 1, 2, 2]
    assert list(profile.level_at(x)) == [2, 2, 2, 1, 1, 5, 5]
    assert profile.gd_n0_m3_at(120.0) == gd_b
    assert profile.gd_n0_m3_at(0.0) == pytest.approx(256e-6)
    assert profile.rho_m_at(160.0) == pytest.approx(rho_m_from_gd(iso_gd_n0_m3(5)))


def test_q_at_interpolates_linearly_and_hits_grid_samples_exactly():
    profile = generate_road_profile([RoadSegment(20.0, level=2)], seed=2, ds_m=0.01)
    x_grid = profile.x_m
    assert np.array_equal(profile.q_at(x_grid), profile.q_m)
    k = 1234
    x_mid = 0.25 * x_grid[k] + 0.75 * x_grid[k + 1]
    expected = 0.25 * profile.q_m[k] + 0.75 * profile.q_m[k + 1]
    assert profile.q_at(x_mid) == pytest.approx(expected, rel=1e-12)
    assert profile.q_at(float(x_mid)) == pytest.approx(expected, rel=1e-12)
    assert profile.q_at(np.array([[x_mid]])).shape == (1, 1)
    with pytest.raises(ParameterError, match="x_m"):
        profile.q_at(profile.x_end_m + 0.5)
    with pytest.raises(ParameterError, match="x_m"):
        profile.q_at(np.array([0.0, -profile.lead_in_m - 1.0]))


# --------------------------------------------------------------------------- axles


def test_rear_is_front_delayed_exactly_at_constant_speed():
    v, dt = 12.5, 0.001  # wheelbase / (v dt) = 192 whole samples
    t, q1, q2 = temporal_road_inputs([RoadSegment(100.0, level=2)], v, dt, None, seed=7,
                                     wheelbase_m=WHEELBASE_M)
    lag = 192
    assert t[-1] == pytest.approx(8.0)
    assert np.array_equal(q2[lag:], q1[:-lag])


def test_rear_sees_front_road_at_varying_speed():
    profile = generate_road_profile([RoadSegment(200.0, level=3)], seed=8)
    speed = PiecewiseLinearSpeed(((0.0, 5.0), (4.0, 20.0), (8.0, 10.0)))
    t = np.arange(0.0, 8.0, 0.001)
    x = speed.positions_m(t)
    q1, q2 = axle_inputs(profile, x, WHEELBASE_M)
    # The rear wheel at time t is where the front wheel was at the earlier time t_r with
    # x(t_r) = x(t) - wheelbase; compare for the samples where t_r lies in the record.
    t_rear = speed.time_at_position_s(x - WHEELBASE_M)
    ok = t_rear >= 0.0
    q1_then = np.interp(t_rear[ok], t, q1)
    # np.interp in time blends neighbouring samples; allow for the 1 ms resampling only.
    slope = np.max(np.abs(np.diff(q1)))
    assert np.max(np.abs(q2[ok] - q1_then)) <= slope
    assert np.array_equal(q2, profile.q_at(x - WHEELBASE_M))


def test_temporal_inputs_equal_the_temporal_exact_discrete_form():
    # Reference: q[k+1] = exp(-alpha v dt) q[k] + rho sqrt(1-phi^2) xi[k] in time, with the
    # generator's documented draw order (start value, then one normal per step).
    v, dt, seed = 13.888, 0.002, 9
    seg = RoadSegment(100.0, level=2)
    t, q1, _ = temporal_road_inputs([seg], v, dt, 5.0, seed=seed, wheelbase_m=WHEELBASE_M)
    profile = generate_road_profile([seg], seed, ds_m=v * dt, lead_in_m=WHEELBASE_M + 2 * v * dt)
    n_lead = int(round(profile.lead_in_m / (v * dt)))
    rng = np.random.Generator(np.random.PCG64(seed))
    rho = seg.rho_m()
    phi = math.exp(-ALPHA_1PM * v * dt)
    q = np.empty(n_lead + t.size)
    q[0] = rho * rng.standard_normal()
    xi = rng.standard_normal(q.size - 1)
    for k in range(q.size - 1):
        q[k + 1] = phi * q[k] + rho * math.sqrt(1.0 - phi**2) * xi[k]
    np.testing.assert_allclose(q1, q[n_lead:], rtol=1e-9, atol=1e-15)


def test_axle_inputs_with_constant_speed_profile():
    profile = generate_road_profile([RoadSegment(60.0, level=1)], seed=10)
    t = np.arange(0.0, 4.0, 0.001)
    q1, q2 = axle_inputs(profile, ConstantSpeed(13.9).positions_m(t), WHEELBASE_M)
    assert q1.shape == q2.shape == t.shape
    assert q1[0] == profile.q_at(0.0) and q2[0] == profile.q_at(-WHEELBASE_M)


# --------------------------------------------------------------------------- seeds


def test_reproducible_by_seed():
    segs = [RoadSegment(50.0, level=2), RoadSegment(50.0, level=4)]
    a = generate_road_profile(segs, seed=42)
    b = generate_road_profile(segs, seed=42)
    c = generate_road_profile(segs, seed=43)
    assert np.array_equal(a.q_m, b.q_m)
    assert not np.allclose(a.q_m, c.q_m)
    assert not a.q_m.flags.writeable


# --------------------------------------------------------------------------- validation


@given(bad=st.one_of(st.floats(max_value=0.0), st.just(math.nan), st.just(math.inf),
                     st.just(-math.inf)))
@settings(max_examples=50, deadline=None)
def test_segment_length_validation_names_the_field(bad):
    with pytest.raises(ParameterError, match="length_m"):
        RoadSegment(bad, level=2)


@pytest.mark.parametrize("kwargs, field", [
    ({}, "level and gd_n0_m3"),
    ({"level": 2, "gd_n0_m3": 1e-4}, "level and gd_n0_m3"),
    ({"level": 8}, "level"),
    ({"level": -1}, "level"),
    ({"level": 2.0}, "level"),
    ({"level": True}, "level"),
    ({"level": "Z"}, "level"),
    ({"gd_n0_m3": 0.0}, "gd_n0_m3"),
    ({"gd_n0_m3": math.nan}, "gd_n0_m3"),
    ({"gd_n0_m3": "1e-4"}, "gd_n0_m3"),
])
def test_segment_validation_names_the_field(kwargs, field):
    with pytest.raises(ParameterError, match=field):
        RoadSegment(10.0, **kwargs)


def test_segment_accepts_letter_and_is_frozen():
    seg = RoadSegment(10.0, level="d")
    assert seg.level == 3 and seg.true_level == 3
    assert RoadSegment(10.0, gd_n0_m3=200e-6).true_level == 2
    with pytest.raises(AttributeError):
        seg.level = 2


@pytest.mark.parametrize("kwargs, field", [
    ({"segments": []}, "segments"),
    ({"segments": [1.0]}, r"segments\[0\]"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"ds_m": 0.0}, "ds_m"),
    ({"ds_m": 2.0}, "ds_m"),
    ({"lead_in_m": -1.0}, "lead_in_m"),
    ({"lead_in_m": math.nan}, "lead_in_m"),
    ({"alpha_1pm": -0.1}, "alpha_1pm"),
])
def test_generate_validation_names_the_field(kwargs, field):
    args = {"segments": [RoadSegment(10.0, level=2)], "seed": 0}
    args.update(kwargs)
    with pytest.raises(ParameterError, match=field):
        generate_road_profile(**args)


def test_helper_validation_names_the_field():
    with pytest.raises(ParameterError, match="gd_n0_m3"):
        rho_m_from_gd(-1.0)
    with pytest.raises(ParameterError, match="gd_n0_m3"):
        level_of_gd(np.array([1e-4, math.inf]))
    with pytest.raises(ParameterError, match="level"):
        iso_gd_n0_m3(9)
    with pytest.raises(ParameterError, match="rng"):
        draw_gd_in_class(2, 123)
    profile = generate_road_profile([RoadSegment(10.0, level=2)], seed=0)
    with pytest.raises(ParameterError, match="wheelbase_m"):
        axle_inputs(profile, 1.0, 0.0)
    with pytest.raises(ParameterError, match="duration_s"):
        temporal_road_inputs([RoadSegment(10.0, level=2)], 10.0, 0.001, 2.0, 0, WHEELBASE_M)
    with pytest.raises(ParameterError, match="v_mps"):
        temporal_road_inputs([RoadSegment(10.0, level=2)], 0.0, 0.001, 0.5, 0, WHEELBASE_M)
    with pytest.raises(ParameterError, match="dt_s"):
        temporal_road_inputs([RoadSegment(100.0, level=2)], 30.0, 0.05, 1.0, 0, WHEELBASE_M)
    with pytest.raises(ParameterError, match="segment_m"):
        welch_gd_n0_m3(profile.q_m, profile.ds_m, segment_m=1e3)


def test_sample_axle_inputs_from_a_speed_profile():
    from plant.road import sample_axle_inputs
    profile = generate_road_profile([RoadSegment(100.0, level=2)], seed=5)
    t = np.arange(0.0, 5.0, 0.0005)  # half-step grid of a 1 kHz RK4
    speed = ConstantSpeed(13.9)
    q1, q2 = sample_axle_inputs(profile, speed, t, WHEELBASE_M)
    np.testing.assert_array_equal(q1, profile.q_at(13.9 * t))
    np.testing.assert_array_equal(q2, profile.q_at(13.9 * t - WHEELBASE_M))
    with pytest.raises(ParameterError, match="speed_profile"):
        sample_axle_inputs(profile, 13.9, t, WHEELBASE_M)
