"""Float (numpy) spectral front end of the classifier: FIR decimation and Hann periodograms.

The same filters and taper as the integer path (the ROM tables of
:mod:`ecu.classifier.rom`, read as floats): streaming (:class:`FirDecimatorFloat`, one
sample per cycle, for the float kernels of :mod:`ecu.classifier.kernels_float`) and in
whole-array form for calibration, where the plant produces whole runs at once, and for
kernel tests. Both give the same decimated samples; every periodogram, one segment or a
batch, is :func:`hann_periodogram`.
"""

from __future__ import annotations

from collections import deque
from operator import mul

import numpy as np

from ecu.classifier.config import ClassifierConfig


def fir_float(h_q15: tuple[int, ...]) -> np.ndarray:
    """The Q15 FIR taps as floats (exact: h_q15 / 2^15)."""
    return np.asarray(h_q15, dtype=float) / 32768.0


def hann_float(hann_q15: tuple[int, ...]) -> np.ndarray:
    """The Q15 Hann taper as floats (exact: w_q15 / 2^15)."""
    return np.asarray(hann_q15, dtype=float) / 32768.0


class FirDecimatorFloat:
    """Causal FIR low-pass and decimation by D in float64, fed one raw sample per call.

    The float twin of :class:`ecu.classifier.psd_q.FirDecimatorQ`: the same taps (Q15 / 2^15,
    exact), the same first output (after ``len(h)`` inputs) and the same decimation phase;
    the output is in raw acceleration units (no extra fraction bits).
    """

    __slots__ = ("decimation", "_h", "_line", "_count")

    def __init__(self, h_q15: tuple[int, ...], decimation: int) -> None:
        h = fir_float(h_q15)
        # the delay line is newest-last; reversing h once makes the dot product a zip
        self._h = tuple(float(v) for v in h[::-1])
        self.decimation = decimation
        self._line: deque[float] = deque([0.0] * len(h), maxlen=len(h))
        self._count = 0

    def push(self, a_raw: int) -> float | None:
        """Feed one raw sample; the decimated output or None (see the class docstring)."""
        self._line.append(float(a_raw))
        self._count += 1
        if self._count % self.decimation or self._count < len(self._h):
            return None
        return sum(map(mul, self._h, self._line))


def hann_periodogram(seg: np.ndarray, w: np.ndarray, s2: float, rate_hz: float, bin_lo: int,
                     bin_hi: int) -> np.ndarray:
    """One-sided periodogram(s) of tapered segments, bins ``bin_lo..bin_hi``
    (docs/model.md#periodogram-and-welch-average).

    ``PSD_j = 2 / (fs * S2) * |DFT(seg * w)_j|^2`` along the last axis: ``seg`` one segment
    (N,) or a batch (segments, N); ``w`` the taper (with any unit scale folded in), ``S2``
    the sum of the squared taper without that scale.
    """
    spec = np.fft.rfft(seg * w, axis=-1)[..., bin_lo:bin_hi + 1]
    return (2.0 / (rate_hz * s2)) * (spec.real ** 2 + spec.imag ** 2)


def _segment_index(length: int, n: int) -> np.ndarray | None:
    """Indices (segments, n) of the 50 %-overlap segments of a signal, None if none fits."""
    hop = n // 2
    nseg = (length - n) // hop + 1 if length >= n else 0
    if nseg <= 0:
        return None
    return np.arange(nseg)[:, None] * hop + np.arange(n)[None, :]


def first_output_index(ntaps: int, decimation: int) -> int:
    """0-based input index of the first decimated output (delay line full, count % D == 0)."""
    return -(-ntaps // decimation) * decimation - 1


def decimate_float(x: np.ndarray, h_q15: tuple[int, ...], decimation: int) -> np.ndarray:
    """Causal FIR (zero initial state) and keep every D-th output after the delay line fills.

    Output i is the filter output at input index ``first_output_index + i * D``, exactly the
    samples the streaming decimators emit.
    """
    h = fir_float(h_q15)
    y = np.convolve(np.asarray(x, dtype=float), h)[: len(x)]
    return y[first_output_index(len(h), decimation)::decimation]


def segment_psd(y: np.ndarray, hann_q15: tuple[int, ...], rate_hz: float, bin_lo: int, bin_hi: int,
                scale: float = 1.0) -> np.ndarray:
    """One-sided Hann periodograms of the 50 %-overlap segments of ``y`` (docs/model.md#periodogram-and-welch-average).

    ``PSD_j = 2 / (fs * sum w^2) * |DFT(w * y * scale)_j|^2`` for bins ``bin_lo..bin_hi``;
    returns an array (segments, bins). ``scale`` converts raw units to physical ones.
    """
    w = hann_float(hann_q15)
    idx = _segment_index(len(y), len(w))
    if idx is None:
        return np.zeros((0, bin_hi - bin_lo + 1))
    return hann_periodogram(np.asarray(y, dtype=float)[idx], w * scale, float(np.sum(w * w)), rate_hz,
                            bin_lo, bin_hi)


def road_segment_psd(q_m: np.ndarray, cfg: ClassifierConfig, decimation: int, ntaps: int,
                     bin_lo: int, bin_hi: int) -> np.ndarray:
    """Hann periodograms of the road input q(t) at 500 Hz on the decimated bin grid.

    Segments of ``N * D`` input samples overlapping by half, aligned with the acceleration
    segments of :func:`decimate_float` + :func:`segment_psd` (shifted back by the FIR's
    group delay ``(ntaps - 1) / 2``), so bin j is at the same frequency ``j * fs_c / N``.
    Float exact Hann of length N*D. Returns (segments, bins) in m^2/Hz.
    """
    n = cfg.fft_len * decimation
    start = first_output_index(ntaps, decimation) - (ntaps - 1) // 2
    q = np.asarray(q_m, dtype=float)[max(start, 0):]
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    idx = _segment_index(len(q), n)
    if idx is None:
        return np.zeros((0, bin_hi - bin_lo + 1))
    return hann_periodogram(q[idx], w, float(np.sum(w * w)), cfg.input_rate_hz, bin_lo, bin_hi)
