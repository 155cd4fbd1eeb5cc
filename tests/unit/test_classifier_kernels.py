"""Fixed-point kernels of the classifier against CMSIS-DSP, numpy and scipy references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter, welch

from ecu.classifier.config import ClassifierConfig, band_plan
from ecu.classifier.fit_q import fit_iso_q
from ecu.classifier.kernels_float import fit_iso_float
from ecu.classifier.rom import build_rom, welch_log10_bias
from ecu.fixed_point import log2_q16
from ecu.classifier.psd_float import FirDecimatorFloat, decimate_float, hann_float, hann_periodogram, segment_psd
from ecu.classifier.psd_q import DEC_FRAC_BITS, FirDecimatorQ, RfftQ31, log2_bins_q12, segment_power_q, welch_log2_q16

#: SNR of the Q31 real FFT (block floating point input) against numpy's double FFT [dB].
RFFT_Q31_MIN_SNR_DB = 120.0
#: Largest error of a Welch PSD bin of the integer path against scipy.signal.welch [dB]
#: (docs/design.md#fixed-point: 0.00-0.02 dB for a BFP Q15 or a Q31 FFT with 64-bit accumulation).
PSD_MAX_ERR_DB = 0.02
#: Largest error of the FIR decimator output against the float filter [raw LSB].
FIR_MAX_ERR_LSB = 0.51 / 2**DEC_FRAC_BITS + 1e-9
#: Mean log10 error of a bias-corrected K-segment Welch average of white noise [decades].
BIAS_MAX_ERR_DEC = 0.012
#: Integer fit vs float fit: slope, log Gd(n0) and cost limits.
FIT_MAX_SLOPE_ERR = 2e-4
FIT_MAX_LOGGD_ERR_DEC = 2e-4
FIT_MAX_COST_ERR = 0.02

CFG = ClassifierConfig()
ROM = build_rom(CFG)


def _coloured_raw(n: int, seed: int) -> np.ndarray:
    """int16-range raw samples with a steep, wide spectrum (like an accelerometer)."""
    rng = np.random.default_rng(seed)
    x = lfilter([1.0], [1.0, -1.6, 0.7], rng.standard_normal(n)) * 300.0 + rng.standard_normal(n) * 10.0
    return np.clip(np.round(x), -32767, 32767).astype(np.int64)


def test_fir_tables_have_unit_dc_gain_and_attenuate_aliases() -> None:
    for d, h in ROM.fir_q15.items():
        assert sum(h) == 32768 and len(h) == CFG.fir_taps_per_decimation * d + 1
        hf = np.asarray(h) / 32768.0
        f = np.linspace(0.6 / d, 0.5, 400)  # from 0.6 fs_c to the input Nyquist [cycles/sample]
        resp = np.abs(np.exp(-2j * np.pi * np.outer(f, np.arange(len(h)))) @ hf)
        assert 20 * np.log10(resp.max()) < -50.0, d


@pytest.mark.parametrize("d", [2, 3, 4, 5])
def test_fir_decimator_streaming_matches_batch_float(d: int) -> None:
    raw = _coloured_raw(6000, d)
    h = ROM.fir_q15[d]
    fir = FirDecimatorQ(h, d)
    out = [y for x in raw if (y := fir.push(int(x))) is not None]
    ref = decimate_float(raw, h, d)
    assert len(out) == len(ref)
    err = np.abs(np.asarray(out) / 2**DEC_FRAC_BITS - ref)
    assert err.max() <= FIR_MAX_ERR_LSB


def test_rfft_q31_against_numpy_snr() -> None:
    rng = np.random.default_rng(3)
    x = np.round(rng.standard_normal(512) * 2**28).astype(np.int32)
    got = RfftQ31(512)(x).astype(float)
    gotc = got[0:514:2] + 1j * got[1:514:2]
    ref = np.fft.rfft(x.astype(float)) / 512
    snr = 10 * np.log10(np.sum(np.abs(ref) ** 2) / np.sum(np.abs(gotc - ref) ** 2))
    assert snr >= RFFT_Q31_MIN_SNR_DB


def test_segment_power_and_welch_against_scipy() -> None:
    band = band_plan(CFG)[2]
    d = band.decimation
    raw = _coloured_raw(512 * d * 6, 11)
    fir = FirDecimatorQ(ROM.fir_q15[d], d)
    y_q8 = np.array([y for x in raw if (y := fir.push(int(x))) is not None], dtype=np.int64)
    n = CFG.fft_len
    nseg = (len(y_q8) - n) // (n // 2) + 1
    hann = np.array(ROM.hann_q15, dtype=np.int64)
    fft = RfftQ31(n)
    lo, hi = 3, 200
    mants, exps = [], []
    for s in range(nseg):
        m, e, _ = segment_power_q(y_q8[s * n // 2: s * n // 2 + n], hann, fft, lo, hi)
        mants.append(m)
        exps.append(e)
    lpsd_q16, ok = welch_log2_q16(np.array(mants), exps, ROM.psd_const_q16[band.index])
    assert ok
    # scipy reference on the float decimated signal in physical units
    y = decimate_float(raw, ROM.fir_q15[d], d) * CFG.acc_lsb_mps2
    _f, pxx = welch(y[: (nseg - 1) * n // 2 + n], fs=band.rate_hz, window=hann_float(ROM.hann_q15),
                    nperseg=n, noverlap=n // 2, detrend=False, scaling="density")
    ref_db = 10 * np.log10(pxx[lo:hi + 1])
    got_db = 10 * np.log10(2.0) * lpsd_q16 / 65536.0
    assert np.max(np.abs(got_db - ref_db)) <= PSD_MAX_ERR_DB
    # the float front end of the reference equals scipy to rounding
    ps = segment_psd(y, ROM.hann_q15, band.rate_hz, lo, hi)[:nseg].mean(axis=0)
    np.testing.assert_allclose(ps, pxx[lo:hi + 1], rtol=1e-9)


def test_all_zero_segment_is_reported_not_raised() -> None:
    m, e, _ = segment_power_q(np.zeros(512, dtype=np.int64), np.array(ROM.hann_q15, dtype=np.int64),
                              RfftQ31(512), 3, 100)
    assert e == 0 and not m.any()
    _, ok = welch_log2_q16(np.array([m]), [e], 0)
    assert not ok


@pytest.mark.parametrize("k", [1, 3, 5, 10])
def test_welch_log_bias_correction_on_white_noise(k: int) -> None:
    """Mean log10 of a K-segment Hann Welch average of white noise, after the correction."""
    rng = np.random.default_rng(100 + k)
    n = 512
    trials = 400 // k + 40
    errs = []
    w = hann_float(ROM.hann_q15)
    for _ in range(trials):
        x = rng.standard_normal((k + 1) * n // 2)
        p = segment_psd(x, ROM.hann_q15, 1.0, 3, 250).mean(axis=0)  # true PSD = 2 (one-sided, fs=1)
        errs.append(np.mean(np.log10(p / 2.0)) - welch_log10_bias(k))
    assert abs(np.mean(errs)) <= BIAS_MAX_ERR_DEC
    assert abs(welch_log10_bias(1) + 0.2507) < 1e-4
    assert np.isclose(np.sum(w[:256] * w[256:]) / np.sum(w * w), 1 / 6, atol=1e-3)


def test_integer_fit_matches_float_fit_and_the_closed_form_cost() -> None:
    rng = np.random.default_rng(5)
    band = band_plan(CFG)[4]
    for trial in range(40):
        j = np.arange(3, 3 + int(rng.integers(20, 180)))
        v_raw = int(rng.integers(4700, 5300))
        v = v_raw / 256
        n = j * band.rate_hz / CFG.fft_len / v
        slope = -2 + rng.normal(0, 0.3)
        lg = math.log10(16e-6 * 4 ** rng.uniform(0, 7))
        y10 = lg + slope * (np.log10(n) + 1) + rng.normal(0, 0.2, len(j))  # spatial log10 G
        # temporal log2 PSD the integer path sees: G_t = G / v
        y2_q16 = np.round((y10 - math.log10(v)) / math.log10(2) * 65536).astype(np.int64)
        fq = fit_iso_q(log2_bins_q12(int(j[0]), int(j[-1])), y2_q16, log2_q16(v_raw) - (8 << 16),
                       ROM.log2_rate_over_n_q16[band.index], ROM.log2_gd_a_q16, ROM.log2_n0_q16,
                       ROM.log10_2_q30, ROM.log10_2_sq_q16)
        a, _b, costs, log_gd = fit_iso_float(np.log10(n), y10)
        assert abs(fq.slope_q16 / 65536 - a) <= FIT_MAX_SLOPE_ERR
        assert abs(fq.log2_gd_q16 / 65536 * math.log10(2) - log_gd) <= FIT_MAX_LOGGD_ERR_DEC
        assert abs(fq.log_gd_q10 / 1024 - log_gd) <= 0.5 / 1024 + FIT_MAX_LOGGD_ERR_DEC
        np.testing.assert_allclose(np.array(fq.costs_q6) / 64, np.minimum(costs, 1023.98),
                                   atol=FIT_MAX_COST_ERR, rtol=1e-3)
        if np.sort(costs)[1] - np.sort(costs)[0] > 0.01:
            assert fq.level == int(np.argmin(costs))


def test_degenerate_fit_returns_none() -> None:
    u = log2_bins_q12(5, 5)
    assert fit_iso_q(u, np.array([0], dtype=np.int64), 0, 0, 0, 0, 0, 0) is None


@pytest.mark.parametrize("d", [2, 5])
def test_streaming_float_decimator_matches_batch(d: int) -> None:
    raw = _coloured_raw(4000, 20 + d)
    h = ROM.fir_q15[d]
    fir = FirDecimatorFloat(h, d)
    out = [y for x in raw if (y := fir.push(int(x))) is not None]
    np.testing.assert_allclose(out, decimate_float(raw, h, d), rtol=1e-12, atol=1e-9)
    assert fir.decimation == d


def test_one_segment_periodogram_is_a_row_of_the_batch() -> None:
    y = _coloured_raw(512 * 3, 31).astype(float)
    w = hann_float(ROM.hann_q15)
    batch = segment_psd(y, ROM.hann_q15, 100.0, 3, 120)
    for i in range(len(batch)):
        one = hann_periodogram(y[i * 256:i * 256 + 512], w, float(np.sum(w * w)), 100.0, 3, 120)
        np.testing.assert_array_equal(one, batch[i])
