"""Integer spectral kernels of the classifier: FIR decimator, segment power spectrum, Welch
average in log2. Integers only (Python ``int`` and ``numpy.int64``/``int32`` arrays).

Scaling chain (one place, so the constant in :mod:`ecu.classifier.rom` can be checked):

- raw acceleration ``a_raw`` (int16, LSB 2^-lsb m/s^2) -> FIR output
  ``y = sat32(rshift_round(sum(h_q15 * a_raw), 15 - 8))``: the acceleration with 8 extra
  fraction bits, LSB 2^-(lsb+8) m/s^2 (int32; the FIR has DC gain 1).
- taper: ``x = y * w_q15`` (int64, exact), block floating point: ``s = 30 - msb(max|x|)``
  so that ``x31 = x * 2^s`` (rounded shift, saturated) fills Q31 with one bit of headroom.
- ``arm_rfft_q31`` (CMSIS-DSP) returns ``X = DFT(x31) / N`` (its internal 1/N scaling).
- ``P = re^2 + im^2`` in int64 (|X| <= 2^30 because the Hann mean is 1/2, so P < 2^61).
- stored per segment as uint32 mantissas ``m = rshift_round(P, r)`` with
  ``r = max(0, msb(max P) - 31)`` and one exponent ``E = r - 2 s`` per segment.
- Welch average of K segments: ``acc = sum_k rshift_round(m_k, Emax - E_k)`` (uint64, exact
  to the rounding of each aligned mantissa), and
  ``log2 PSD_t = log2(acc) - log2(K) + Emax + C_band`` with
  ``C_band = log2(2 N^2 / (fs S2)) - 2 (15 + 8 + lsb)``, ``S2 = sum (w_q15/2^15)^2``
  (the one-sided Welch PSD of docs/model.md#periodogram-and-welch-average with a taper), everything Q16.16.
"""

from __future__ import annotations

from collections import deque
from functools import lru_cache
from operator import mul

import cmsisdsp as dsp
import numpy as np

from ecu.fixed_point import (
    INT32_MAX,
    INT32_MIN,
    LOG2_Q16_OF_ZERO,
    UINT32_MAX,
    log2_q16,
    log2_q16_array,
    rshift_round,
    sat_int32,
)

#: Fraction bits the FIR output keeps below the raw acceleration LSB.
DEC_FRAC_BITS = 8
_FIR_SHIFT = 15 - DEC_FRAC_BITS


class FirDecimatorQ:
    """Causal FIR low-pass and decimation by D of the raw int16 acceleration.

    ``push(a_raw)`` returns the filtered value every D-th input once the delay line is full
    (the first output comes after ``len(h)`` inputs, so no zero-state transient reaches a
    spectrum), else None. Scaling: ``y = sat_int32(rshift_round(sum h_q15[i] a[n-i], 7))``
    = acceleration with 8 extra fraction bits; accumulation in 64 bits (``SMLAL``).
    Rounding: half up. Saturation: int32 (unreachable for int16 input and unit DC gain).
    """

    __slots__ = ("decimation", "_h", "_line", "_count")

    def __init__(self, h_q15: tuple[int, ...], decimation: int) -> None:
        # the delay line is newest-last; reversing h once makes the dot product a zip
        self._h = tuple(reversed(h_q15))
        self.decimation = decimation
        self._line: deque[int] = deque([0] * len(h_q15), maxlen=len(h_q15))
        self._count = 0

    def push(self, a_raw: int) -> int | None:
        """Feed one raw sample; the decimated output or None (see class docstring)."""
        self._line.append(a_raw)
        self._count += 1
        if self._count % self.decimation or self._count < len(self._h):
            return None
        acc = sum(map(mul, self._h, self._line))
        return sat_int32((acc + (1 << (_FIR_SHIFT - 1))) >> _FIR_SHIFT)

    @property
    def taps(self) -> int:
        """Number of FIR taps."""
        return len(self._h)


class RfftQ31:
    """A CMSIS-DSP ``arm_rfft_q31`` instance of length N (forward, output in natural bin order)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._inst = dsp.arm_rfft_instance_q31()
        status = dsp.arm_rfft_init_q31(self._inst, n, 0, 1)
        if status != 0:  # pragma: no cover - only for unsupported N, rejected by the config
            raise ValueError(f"arm_rfft_init_q31 rejected N={n} (status {status})")

    def __call__(self, x_q31: np.ndarray) -> np.ndarray:
        """Interleaved re/im of DFT(x)/N, bins 0..N-1 (int32, 2N values)."""
        return dsp.arm_rfft_q31(self._inst, x_q31)


@lru_cache(maxsize=8)
def rfft_q31(n: int) -> RfftQ31:
    """The one ``arm_rfft_q31`` instance of length N that every classifier of this N uses.

    A C build keeps one instance (its twiddle and split tables are ``const``) and one FFT
    scratch buffer; classifiers that share them stagger their hops so that no two segment
    spectra run in one cycle (:mod:`ecu.classifier.fused`).
    """
    return RfftQ31(n)


def segment_power_q(seg_q8: np.ndarray, hann_q15: np.ndarray, rfft_q31: RfftQ31,
                    bin_lo: int, bin_hi: int) -> tuple[np.ndarray, int, int]:
    """Hann-tapered power spectrum of one segment as uint32 mantissas and one exponent.

    Parameters
    ----------
    seg_q8 : int64 array, N values
        FIR outputs (acceleration LSB 2^-(lsb+8) m/s^2).
    hann_q15 : int64 array, N values
        Taper, Q15.
    rfft_q31 : RfftQ31
        The CMSIS-DSP real FFT.
    bin_lo, bin_hi : int
        Inclusive bin range kept.

    Returns
    -------
    mant : int64 array (values 0 .. 2^32-1), ``bin_hi - bin_lo + 1`` bins
        ``P_j = mant_j * 2^exp`` in the scaling of the module docstring.
    exp : int
        ``E = r - 2 s`` (block exponent of the power).
    shift : int
        The block-floating-point shift ``s`` applied before the FFT (for the budget/tests).

    Scaling, rounding, saturation: see the module docstring; all shifts round half up, the
    Q31 input and the uint32 mantissas saturate. An all-zero segment returns zeros, exp 0.
    """
    x = seg_q8 * hann_q15
    peak = int(np.max(np.abs(x)))
    nb = bin_hi - bin_lo + 1
    if peak == 0:
        return np.zeros(nb, dtype=np.int64), 0, 0
    s = 30 - (peak.bit_length() - 1)
    if s >= 0:
        x31 = x << s
    else:
        x31 = (x + (1 << (-s - 1))) >> (-s)
    x31 = np.clip(x31, INT32_MIN, INT32_MAX).astype(np.int32)
    spec = rfft_q31(x31).astype(np.int64)
    re = spec[2 * bin_lo:2 * bin_hi + 2:2]
    im = spec[2 * bin_lo + 1:2 * bin_hi + 2:2]
    p = re * re + im * im
    pmax = int(np.max(p))
    r = max(0, pmax.bit_length() - 32)
    if r > 0:
        p = (p + (1 << (r - 1))) >> r
    mant = np.minimum(p, UINT32_MAX)
    return mant, r - 2 * s, s


def welch_log2_q16(mants: np.ndarray, exps: list[int], psd_const_q16: int) -> tuple[np.ndarray, bool]:
    """log2 of the K-segment average power spectral density, Q16.16 per bin.

    Parameters
    ----------
    mants : int64 array (K, bins)
        Segment mantissas from :func:`segment_power_q`.
    exps : list of K int
        Their exponents.
    psd_const_q16 : int
        ``C_band`` of the module docstring (log2 PSD scale, Q16.16).

    Returns
    -------
    log2_psd_q16 : int64 array
        ``log2(sum_k m_k 2^(E_k - Emax)) - log2(K) + Emax + C_band`` [log2 of
        (m/s^2)^2/Hz], Q16.16, not yet bias-corrected.
    ok : bool
        False if a bin had zero power (its entry is LOG2_Q16_OF_ZERO).

    Alignment shifts round half up; the uint64 sum cannot overflow (K <= 64, m < 2^32).
    """
    k = len(exps)
    emax = max(exps)
    acc = np.zeros(mants.shape[1], dtype=np.int64)
    for i in range(k):
        sh = emax - exps[i]
        if sh == 0:
            acc += mants[i]
        elif sh < 63:
            acc += (mants[i] + (1 << (sh - 1))) >> sh
    lg = log2_q16_array(acc)
    ok = bool(np.all(lg != LOG2_Q16_OF_ZERO))
    out = lg - log2_q16(k) + (emax << 16) + psd_const_q16
    return np.where(lg == LOG2_Q16_OF_ZERO, np.int64(LOG2_Q16_OF_ZERO), out), ok


def log2_bins_q12(bin_lo: int, bin_hi: int) -> np.ndarray:
    """``log2(j)`` for bins j = bin_lo..bin_hi in Q4.12 (``rshift_round(log2_q16(j), 4)``).

    The fit's abscissa: x_j = log2 n_j = log2 j + log2(fs/N) - log2 v.
    """
    return np.array([rshift_round(log2_q16(j), 4) for j in range(bin_lo, bin_hi + 1)], dtype=np.int64)
