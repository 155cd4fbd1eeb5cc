"""Leaky-integrator velocity estimates in Q31/Q7.24: response, offsets, saturation, b2b."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.controller_float import VelocityEstimatorFloat
from ecu.fixed_point import INT32_MAX, INT32_MIN, sat_int32
from ecu.velocity_q31 import (ACC_AXLE, ACC_BODY, CornerVelocitiesQ7_24, VelocityCoefficientsQ31,
                              VelocityEstimatorQ31, dc_block_coefficient_q31, dc_block_step_q, input_gain_q31,
                              leak_coefficient_q31, leaky_integrator_step_q7_24)

DT_S = 0.002
VEL_LSB_MPS = 2.0 ** -24
#: integer estimate vs float reference: rounding of one step is 0.5 LSB, the leak integrates
#: it over ~1/(1-a) = 400 steps; 64 LSB (3.8e-6 m/s) bounds it with margin on the body channels.
VEL_B2B_MAX_LSB = 64
#: ... and on the wheel (axle) channels a second term: the DC-blocker state keeps 15 bits below
#: the Q9.6 input LSB (Q9.21, LSB 2^-21 m/s^2, 4x coarser than with the former Q7.8 input; the
#: int32 state must hold +-512 m/s^2), its rounding wanders by ~sqrt(1/(24 alpha)) = 8 state LSB
#: and the leak integrates that (x 1/(2 pi f_c) = 0.8 s): ~50 LSB rms, ~125 max over 40 s.
#: 256 LSB = 1.5e-5 m/s, still 300x below the 5 mm/s damper deadband.
VEL_B2B_MAX_LSB_AXLE = 256


def _coeffs(corner=0.2, dc=0.05):
    return VelocityCoefficientsQ31.design(corner_hz=corner, dc_block_hz=dc, cycle_s=DT_S)


def test_coefficients_match_their_definitions() -> None:
    assert leak_coefficient_q31(0.2, DT_S) == round(math.exp(-2 * math.pi * 0.2 * DT_S) * 2**31)
    assert dc_block_coefficient_q31(0.0, DT_S) == 0
    assert abs(dc_block_coefficient_q31(0.05, DT_S) / 2**31 - (1 - math.exp(-2 * math.pi * 0.05 * DT_S))) < 1e-9
    # gain = dt * 2^(24 - f - 15): axle (Q9.6) 0.016, body (Q5.10) 0.001 at 2 ms
    assert ACC_AXLE.frac_bits == 6 and ACC_AXLE.lsb == 2.0**-ACC_AXLE.frac_bits
    assert abs(input_gain_q31(DT_S, ACC_AXLE.frac_bits) / 2**31 - 0.016) < 1e-9
    assert abs(input_gain_q31(DT_S, 10) / 2**31 - 0.001) < 1e-9


def _run_int(est, acc_axle, acc_body):
    out = []
    for k in range(len(acc_axle)):
        v = est.step(int(acc_axle[k, 0]), int(acc_axle[k, 1]), int(acc_body[k, 0]), int(acc_body[k, 1]))
        out.append((v.vb_front, v.vb_rear, v.vw_front, v.vw_rear, v.vd_front, v.vd_rear))
    return np.array(out, dtype=np.int64)


def _sine_raw(freq_hz, amp_mps2, lsb, n, phase=0.0):
    t = np.arange(n) * DT_S
    return np.round(amp_mps2 * np.sin(2 * np.pi * freq_hz * t + phase) / lsb).astype(np.int64)


def test_sine_at_body_mode_matches_filter_response() -> None:
    """At 1 Hz the estimate is the true velocity through 1/(s+wc) * s/(s+wdc): ~0.98 gain, +14 deg."""
    n = 20_000
    f = 1.0
    ax = np.stack([_sine_raw(f, 2.0, ACC_AXLE.lsb, n)] * 2, axis=1)
    bd = np.stack([_sine_raw(f, 1.0, ACC_BODY.lsb, n)] * 2, axis=1)
    v = _run_int(VelocityEstimatorQ31(_coeffs()), ax, bd) * VEL_LSB_MPS
    t = np.arange(n) * DT_S
    w = 2 * np.pi * f
    s = 1j * w
    h = (1 / (s + 2 * np.pi * 0.2)) * (s / (s + 2 * np.pi * 0.05))
    expect_body = np.imag(1.0 * h * np.exp(1j * w * t))  # response to sin(w t)
    tail = slice(12_500, n)  # after 25 s the DC blocker's transient (tau 3.2 s) is < 1e-3
    err = np.max(np.abs(v[tail, 0] - expect_body[tail]))
    # forward-Euler sampling of the integrator costs ~w*dt/2 = 0.6 % against 1/(s + wc)
    assert err < 0.015 * (1.0 / w), err
    # the damper velocity of equal body and axle motion (2:1 amplitudes) is their difference
    assert np.max(np.abs(v[:, 4] - (v[:, 0] - v[:, 2]))) < 1e-12


def _offset_transient_mps(offset_mps2: float, t_s: np.ndarray, corner=0.2, dc=0.05) -> np.ndarray:
    """Continuous-time velocity error of a constant offset switched on at t = 0 with every
    state at zero: ``b * tl*td/(td - tl) * (exp(-t/td) - exp(-t/tl))``."""
    tl, td = 1 / (2 * math.pi * corner), 1 / (2 * math.pi * dc)
    return offset_mps2 * tl * td / (td - tl) * (np.exp(-t_s / td) - np.exp(-t_s / tl))


def test_constant_offset_is_learned_from_zero_and_leak_alone_bounds_it() -> None:
    n = 20_000
    off_raw = 100  # 0.1 m/s^2 on the body sensor
    bd = np.full((n, 2), off_raw, dtype=np.int64)
    ax = np.zeros((n, 2), dtype=np.int64)
    # blocker from zero: the offset shows as the two-pole transient while the blocker learns it
    v = _run_int(VelocityEstimatorQ31(_coeffs()), ax, bd)[:, 0] * VEL_LSB_MPS
    t = (np.arange(n) + 1) * DT_S
    expect = _offset_transient_mps(off_raw * ACC_BODY.lsb, t)
    assert np.max(np.abs(v - expect)) < 0.01 * np.max(expect)  # forward-Euler sampling, ~0.6 %
    assert 0.45 * 0.1 < np.max(v) < 0.5 * 0.1  # at most ~0.5 m/s per m/s^2 of offset
    assert abs(v[-1]) < 1e-4  # learned after 40 s (12 blocker time constants)
    # leak alone: settles to dt/(1-a) * offset ~ offset / wc
    v = _run_int(VelocityEstimatorQ31(_coeffs(dc=0.0)), ax, bd)
    a = math.exp(-2 * math.pi * 0.2 * DT_S)
    expect = off_raw * ACC_BODY.lsb * DT_S / (1 - a)
    # the rounded recursion rests within its dead band of 0.5/(1-a) LSB of the exact value
    assert abs(v[-1, 0] * VEL_LSB_MPS - expect) < VEL_LSB_MPS / (1 - a)


def test_start_on_a_moving_car_has_no_seed_transient() -> None:
    """Power-on at the peak of an 11 Hz, 15 m/s^2 wheel-hop acceleration (a rough road): the
    first sample is no offset, and the estimate follows the true velocity from the start.
    (Seeding the blockers with that first sample gave a velocity error of ~10 m/s.)"""
    n = 5_000
    t = np.arange(n) * DT_S
    w = 2 * np.pi * 11.0
    acc = 15.0 * np.cos(w * t)
    ax = np.stack([np.round(acc / ACC_AXLE.lsb).astype(np.int64)] * 2, axis=1)
    bd = np.zeros((n, 2), dtype=np.int64)
    v = _run_int(VelocityEstimatorQ31(_coeffs()), ax, bd)[:, 2] * VEL_LSB_MPS
    true_v = 15.0 / w * np.sin(w * (t + DT_S))  # v[k] integrates the samples up to k
    # the leak's own error at 11 Hz is ~wc/w = 2 % of the 0.22 m/s amplitude, plus sampling
    assert np.max(np.abs(v - true_v)) < 0.03, np.max(np.abs(v - true_v))


def test_restart_keeps_the_learned_offset_and_zeroes_the_velocities() -> None:
    off_raw = 200  # about 0.2 m/s^2 on the body sensors (and 0.2 m/s^2 on the axle sensors below)
    n = 30_000    # 60 s: the blockers have learned the offset
    bd = np.full((n, 2), off_raw, dtype=np.int64)
    ax = np.full((n, 2), round(0.2 / ACC_AXLE.lsb), dtype=np.int64)
    est = VelocityEstimatorQ31(_coeffs())
    _run_int(est, ax, bd)
    dc_before = list(est._dc)
    est.restart()
    assert est._v == [0, 0, 0, 0] and est._dc == dc_before
    after = _run_int(est, ax[:5000], bd[:5000]) * VEL_LSB_MPS
    assert np.max(np.abs(after)) < 1e-3  # no offset transient after a restart
    # a full reset forgets the offsets: the 0.5 m/s per m/s^2 transient again
    est.reset()
    assert est._dc == [0, 0, 0, 0]
    again = _run_int(est, ax[:5000], bd[:5000]) * VEL_LSB_MPS
    assert np.max(np.abs(again[:, 0])) > 0.08


def test_zero_in_zero_out_and_reset() -> None:
    est = VelocityEstimatorQ31(_coeffs())
    for _ in range(100):
        v = est.step(0, 0, 0, 0)
    assert (v.vb_front, v.vw_rear, v.vd_front) == (0, 0, 0)
    for _ in range(100):
        est.step(5000, -5000, 300, -300)
    est.reset()
    v = est.step(0, 0, 0, 0)
    assert v.vb_front == v.vw_front == 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(*[st.integers(-32768, 32767)] * 4), min_size=1, max_size=300),
       st.sampled_from([0.0, 0.05, 0.3]))
def test_any_int16_input_stays_in_int32(samples, dc_hz) -> None:
    est = VelocityEstimatorQ31(_coeffs(dc=dc_hz))
    for s in samples:
        v = est.step(*s)
        for x in (v.vb_front, v.vb_rear, v.vw_front, v.vw_rear, v.vd_front, v.vd_rear):
            assert type(x) is int and INT32_MIN <= x <= INT32_MAX


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(*[st.sampled_from([32767, -32768, 0]) | st.integers(-32768, 32767)] * 4),
                min_size=1, max_size=300),
       st.sampled_from([0.0, 0.05, 0.3]), st.sampled_from([0.01, 0.2]))
def test_step_is_the_reference_functions_of_each_channel(samples, dc_hz, corner_hz) -> None:
    """The estimator's inlined arithmetic is dc_block_step_q then leaky_integrator_step_q7_24
    per channel (body front, body rear, axle front, axle rear), the same integers and record."""
    c = _coeffs(corner=corner_hz, dc=dc_hz)
    est = VelocityEstimatorQ31(c)
    gains = (c.gain_body_q31, c.gain_body_q31, c.gain_axle_q31, c.gain_axle_q31)
    v, dc = [0] * 4, [0] * 4
    for axle_f, axle_r, body_f, body_r in samples:
        got = est.step(axle_f, axle_r, body_f, body_r)
        for k, x in enumerate((body_f, body_r, axle_f, axle_r)):
            h, dc[k] = dc_block_step_q(x, dc[k], c.alpha_q31)
            v[k] = leaky_integrator_step_q7_24(v[k], h, c.a_q31, gains[k])
        want = CornerVelocitiesQ7_24(vb_front=v[0], vb_rear=v[1], vw_front=v[2], vw_rear=v[3],
                                     vd_front=sat_int32(v[0] - v[2]), vd_rear=sat_int32(v[1] - v[3]))
        assert got == want and repr(got) == repr(want)


def test_full_scale_input_saturates_without_wrap() -> None:
    est = VelocityEstimatorQ31(_coeffs(corner=0.01, dc=0.0))
    for _ in range(200_000 // 50):
        v = est.step(32767, -32768, 0, 0)
    # axle: 512 m/s^2 for 8 s through a 0.01 Hz leak goes past +-128 m/s: saturated, not wrapped
    assert v.vw_front > 0 and v.vw_rear < 0
    for _ in range(3000):
        v = est.step(32767, -32768, 0, 0)
    assert v.vw_front == INT32_MAX and v.vw_rear == INT32_MIN
    assert v.vd_front < 0 < v.vd_rear


#: cycles at which the b2b run restarts both estimators
RESTART_AT = (7_000, 15_000)


def test_integer_path_tracks_float_reference() -> None:
    rng = np.random.default_rng(7)
    n = 20_000
    t = np.arange(n) * DT_S
    ax = np.clip(np.round((rng.standard_normal((n, 2)) * 4 + 6 * np.sin(2 * np.pi * 11 * t)[:, None])
                          / ACC_AXLE.lsb), -32768, 32767).astype(np.int64)
    bd = np.clip(np.round((rng.standard_normal((n, 2)) * 0.4 + 0.2 + np.sin(2 * np.pi * t)[:, None])
                          / ACC_BODY.lsb), -32768, 32767).astype(np.int64)
    est = VelocityEstimatorQ31(_coeffs())
    ref = VelocityEstimatorFloat(corner_hz=0.2, dc_block_hz=0.05, cycle_s=DT_S)
    names = ("vb_front", "vb_rear", "vw_front", "vw_rear", "vd_front", "vd_rear")
    vi, vf = [], []
    for k in range(n):
        if k in RESTART_AT:  # both restart the same way (an outage in the integer controller)
            est.restart()
            ref.restart()
        r = est.step(int(ax[k, 0]), int(ax[k, 1]), int(bd[k, 0]), int(bd[k, 1]))
        vi.append([getattr(r, name) for name in names])
        r = ref.step(ax[k, 0] * ACC_AXLE.lsb, ax[k, 1] * ACC_AXLE.lsb, bd[k, 0] * ACC_BODY.lsb, bd[k, 1] * ACC_BODY.lsb)
        vf.append([getattr(r, name) for name in names])
    vi, vf = np.array(vi, dtype=np.int64), np.array(vf)
    err_lsb = np.max(np.abs(vi * VEL_LSB_MPS - vf), axis=0) / VEL_LSB_MPS
    assert np.all(err_lsb[:2] <= VEL_B2B_MAX_LSB), err_lsb        # body front/rear
    assert np.all(err_lsb[2:] <= VEL_B2B_MAX_LSB_AXLE), err_lsb   # wheels and dampers
