"""Accelerometer sensing points and the noise / bias / quantisation / saturation model."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.errors import ParameterError
from plant.sensors import (
    AXLE_SATURATION_MPS2,
    AXLE_SIGNAL,
    BODY_SIGNAL,
    SensorConfig,
    SensorName,
    axle_config,
    default_sensor_configs,
    measure,
    measure_all,
    raw_counts,
    sensing_point_accelerations_from_xdot,
    sensing_point_accelerations_mps2,
)

L1_M, L2_M = 1.44, 0.96
N_SAMPLES = 200_000
#: Statistical checks: tolerance in standard errors of the estimate.
N_SIGMA = 5.0


def rng(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


def test_sensing_points_geometry():
    acc = sensing_point_accelerations_mps2(0.5, 2.0, -3.0, 4.0, l1_m=L1_M, l2_m=L2_M)
    assert list(acc) == list(SensorName)
    assert acc[SensorName.FRONT_AXLE] == -3.0
    assert acc[SensorName.REAR_AXLE] == 4.0
    assert acc[SensorName.BODY_FRONT] == pytest.approx(0.5 + L1_M * 2.0)
    assert acc[SensorName.BODY_REAR] == pytest.approx(0.5 - L2_M * 2.0)
    assert acc[SensorName.BODY_COM] == 0.5


def test_pure_pitch_about_the_centre_of_mass():
    # Pitch nose-up: front body point rises, rear falls, CoM still, in the ratio L1:L2.
    acc = sensing_point_accelerations_mps2(np.zeros(3), np.ones(3), np.zeros(3), np.zeros(3),
                                           l1_m=L1_M, l2_m=L2_M)
    np.testing.assert_allclose(acc[SensorName.BODY_FRONT] / acc[SensorName.BODY_REAR], -L1_M / L2_M)
    assert np.all(acc[SensorName.BODY_COM] == 0.0)


def test_sensing_points_from_state_derivative():
    xdot = np.arange(16.0).reshape(2, 8)
    acc = sensing_point_accelerations_from_xdot(xdot, l1_m=L1_M, l2_m=L2_M)
    np.testing.assert_array_equal(acc[SensorName.FRONT_AXLE], xdot[:, 6])
    np.testing.assert_array_equal(acc[SensorName.BODY_REAR], xdot[:, 4] - L2_M * xdot[:, 5])
    with pytest.raises(ParameterError, match="xdot"):
        sensing_point_accelerations_from_xdot(np.zeros(4), l1_m=L1_M, l2_m=L2_M)


def test_noise_and_bias_statistics():
    sigma, bias = 0.05, 0.2
    out = measure(np.zeros(N_SAMPLES), SensorConfig(sigma_mps2=sigma, bias_mps2=bias), rng(1))
    assert abs(out.mean() - bias) < N_SIGMA * sigma / math.sqrt(N_SAMPLES)
    # Standard error of a sample std: sigma / sqrt(2 N).
    assert abs(out.std() - sigma) < N_SIGMA * sigma / math.sqrt(2 * N_SAMPLES)
    # White: lag-1 correlation within N_SIGMA/sqrt(N) of zero.
    x = out - out.mean()
    assert abs(np.mean(x[1:] * x[:-1]) / np.var(x)) < N_SIGMA / math.sqrt(N_SAMPLES)


def test_quantisation_is_to_nearest_lsb():
    lsb = AXLE_SIGNAL.lsb
    true = rng(2).uniform(-5.0, 5.0, N_SAMPLES)
    out = measure(true, SensorConfig(lsb_mps2=lsb), None)
    counts = out / lsb
    assert np.array_equal(counts, np.round(counts))
    err = out - true
    assert np.max(np.abs(err)) <= lsb / 2
    # Uniform rounding error: variance lsb^2/12, mean 0.
    assert np.var(err) == pytest.approx(lsb**2 / 12.0, rel=0.02)
    assert abs(err.mean()) < N_SIGMA * lsb / math.sqrt(12 * N_SAMPLES)


def test_quantisation_rounds_half_away_from_zero():
    lsb = 0.25
    out = measure(np.array([0.125, -0.125, 0.375, 0.1249]), SensorConfig(lsb_mps2=lsb), None)
    np.testing.assert_array_equal(out, [0.25, -0.25, 0.5, 0.0])


def test_saturation_at_int16_of_the_can_signals():
    configs = default_sensor_configs()
    big = np.array([-1000.0, 1000.0])  # beyond both ranges (axle +-512, body +-32 m/s^2)
    axle = measure(big, configs[SensorName.FRONT_AXLE], None)
    body = measure(big, configs[SensorName.BODY_COM], None)
    np.testing.assert_array_equal(raw_counts(axle, configs[SensorName.FRONT_AXLE]), [-32767, 32767])
    np.testing.assert_array_equal(raw_counts(body, configs[SensorName.BODY_COM]), [-32767, 32767])
    assert axle[1] == pytest.approx(512.0, abs=AXLE_SIGNAL.lsb)
    assert body[1] == pytest.approx(32.0, abs=BODY_SIGNAL.lsb)


def test_axle_range_holds_a_rough_road_unclipped():
    # 300 m/s^2 (a class F peak at the wheel) passes the axle channel within half an LSB;
    # the +-128 m/s^2 of the former Q7.8 signal would have clipped it
    axle = measure(np.array([-300.0, 300.0]), axle_config(), None)
    np.testing.assert_allclose(axle, [-300.0, 300.0], atol=AXLE_SIGNAL.lsb / 2)
    assert AXLE_SATURATION_MPS2 == 32767 * 2.0**-6


def test_saturation_without_lsb_clips_symmetrically():
    out = measure(np.array([-3.0, 0.5, 3.0]), SensorConfig(saturation_mps2=1.0), None)
    np.testing.assert_array_equal(out, [-1.0, 0.5, 1.0])


def test_default_configs_match_can_matrix():
    configs = default_sensor_configs(sigma_mps2=0.05)
    assert set(configs) == set(SensorName)
    for name in (SensorName.FRONT_AXLE, SensorName.REAR_AXLE):
        assert configs[name].lsb_mps2 == 2.0**-6 == AXLE_SIGNAL.lsb
    for name in (SensorName.BODY_FRONT, SensorName.BODY_REAR, SensorName.BODY_COM):
        assert configs[name].lsb_mps2 == 2.0**-10 == BODY_SIGNAL.lsb
    assert all(c.sigma_mps2 == 0.05 for c in configs.values())


def test_measure_all_is_reproducible_and_independent_of_mapping_order():
    acc = sensing_point_accelerations_mps2(np.zeros(1000), np.zeros(1000), np.zeros(1000),
                                           np.zeros(1000), l1_m=L1_M, l2_m=L2_M)
    configs = default_sensor_configs(sigma_mps2=0.05)
    a = measure_all(acc, configs, rng(3))
    b = measure_all(dict(reversed(list(acc.items()))), configs, rng(3))
    for name in SensorName:
        np.testing.assert_array_equal(a[name], b[name])
    # Channels get independent noise.
    assert not np.array_equal(a[SensorName.FRONT_AXLE], a[SensorName.REAR_AXLE])
    with pytest.raises(ParameterError, match="BODY_COM"):
        measure_all(acc, {k: v for k, v in configs.items() if k is not SensorName.BODY_COM}, rng(3))


def test_same_seed_shares_noise_across_sigmas():
    # Common random numbers: sigma 0.2 noise is exactly 4x the sigma 0.05 noise.
    a = measure(np.zeros(100), SensorConfig(sigma_mps2=0.05), rng(4))
    b = measure(np.zeros(100), SensorConfig(sigma_mps2=0.2), rng(4))
    np.testing.assert_allclose(b, 4.0 * a, rtol=1e-12)


@given(sigma=st.floats(min_value=0.0, max_value=1.0), bias=st.floats(-2.0, 2.0),
       lsb_exp=st.integers(-12, -2), seed=st.integers(0, 2**32 - 1))
@settings(max_examples=100, deadline=None)
def test_measure_output_on_lsb_grid_and_within_saturation(sigma, bias, lsb_exp, seed):
    lsb = 2.0**lsb_exp
    cfg = SensorConfig(sigma_mps2=sigma, bias_mps2=bias, lsb_mps2=lsb, saturation_mps2=1.0)
    out = measure(rng(seed).normal(0.0, 2.0, 64), cfg, rng(seed + 1))
    assert np.all(np.abs(out) <= 1.0)
    assert np.array_equal(out / lsb, np.round(out / lsb))


@pytest.mark.parametrize("kwargs, field", [
    ({"sigma_mps2": -0.1}, "sigma_mps2"),
    ({"sigma_mps2": math.nan}, "sigma_mps2"),
    ({"bias_mps2": math.inf}, "bias_mps2"),
    ({"lsb_mps2": 0.0}, "lsb_mps2"),
    ({"lsb_mps2": "0.01"}, "lsb_mps2"),
    ({"saturation_mps2": -1.0}, "saturation_mps2"),
    ({"lsb_mps2": 1.0, "saturation_mps2": 0.5}, "saturation_mps2"),
])
def test_config_validation_names_the_field(kwargs, field):
    with pytest.raises(ParameterError, match=field):
        SensorConfig(**kwargs)


@given(bad=st.one_of(st.floats(max_value=-1e-300), st.just(math.nan), st.just(math.inf)))
@settings(max_examples=50, deadline=None)
def test_sigma_validation_property(bad):
    with pytest.raises(ParameterError, match="sigma_mps2"):
        SensorConfig(sigma_mps2=bad)


def test_measure_validation():
    with pytest.raises(ParameterError, match="rng"):
        measure(np.zeros(3), SensorConfig(sigma_mps2=0.1), None)
    with pytest.raises(ParameterError, match="true_accel_mps2"):
        measure(np.array([0.0, math.nan]), SensorConfig(), None)
    with pytest.raises(ParameterError, match="config"):
        measure(np.zeros(3), {"sigma_mps2": 0.1}, None)
    with pytest.raises(TypeError):
        SensorConfig(0.1)  # keyword-only, so a bare number cannot land in the wrong field


def test_default_configs_fit_the_dbc_signals():
    import dbc
    from plant.sensors import CAN_SIGNALS
    db = dbc.load_database()
    configs = default_sensor_configs()
    for name, (message, signal_name) in CAN_SIGNALS.items():
        sig = db.get_message_by_name(message).get_signal_by_name(signal_name)
        cfg = configs[name]
        assert sig.scale == cfg.lsb_mps2, name
        assert sig.offset == 0
        assert sig.minimum <= -cfg.effective_saturation_mps2
        assert cfg.effective_saturation_mps2 <= sig.maximum
