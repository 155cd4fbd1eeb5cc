"""Float (numpy) spectral front end of the classifier: batch decimation and Welch segments.

The same filters and taper as the integer path (the ROM tables of
:mod:`ecu.classifier.rom`, read as floats), in whole-array form for the float reference's
kernel tests and for calibration, where the plant produces whole runs at once. The
streaming float reference (:mod:`ecu.classifier.classifier_float`) produces the same decimated
samples and segments one cycle at a time.
"""

from __future__ import annotations

import numpy as np

from ecu.classifier.config import ClassifierConfig


def fir_float(h_q15: tuple[int, ...]) -> np.ndarray:
    """The Q15 FIR taps as floats (exact: h_q15 / 2^15)."""
    return np.asarray(h_q15, dtype=float) / 32768.0


def hann_float(hann_q15: tuple[int, ...]) -> np.ndarray:
    """The Q15 Hann taper as floats (exact: w_q15 / 2^15)."""
    return np.asarray(hann_q15, dtype=float) / 32768.0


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
    """One-sided Hann periodograms of the 50 %-overlap segments of ``y`` (PHYSICS.md Eq. 10).

    ``PSD_j = 2 / (fs * sum w^2) * |DFT(w * y * scale)_j|^2`` for bins ``bin_lo..bin_hi``;
    returns an array (segments, bins). ``scale`` converts raw units to physical ones.
    """
    w = hann_float(hann_q15)
    n = len(w)
    hop = n // 2
    nseg = (len(y) - n) // hop + 1 if len(y) >= n else 0
    if nseg <= 0:
        return np.zeros((0, bin_hi - bin_lo + 1))
    idx = np.arange(nseg)[:, None] * hop + np.arange(n)[None, :]
    seg = np.asarray(y, dtype=float)[idx] * (w * scale)
    spec = np.fft.rfft(seg, axis=1)[:, bin_lo:bin_hi + 1]
    return (2.0 / (rate_hz * float(np.sum(w * w)))) * (spec.real ** 2 + spec.imag ** 2)


def road_segment_psd(q_m: np.ndarray, cfg: ClassifierConfig, decimation: int, ntaps: int,
                     bin_lo: int, bin_hi: int) -> np.ndarray:
    """Hann periodograms of the road input q(t) at 500 Hz on the decimated bin grid.

    Segments of ``N * D`` input samples overlapping by half, aligned with the acceleration
    segments of :func:`decimate_float` + :func:`segment_psd` (shifted back by the FIR's
    group delay ``(ntaps - 1) / 2``), so bin j is at the same frequency ``j * fs_c / N``.
    Float exact Hann of length N*D. Returns (segments, bins) in m^2/Hz.
    """
    n = cfg.fft_len * decimation
    hop = n // 2
    start = first_output_index(ntaps, decimation) - (ntaps - 1) // 2
    q = np.asarray(q_m, dtype=float)[max(start, 0):]
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    nseg = (len(q) - n) // hop + 1 if len(q) >= n else 0
    if nseg <= 0:
        return np.zeros((0, bin_hi - bin_lo + 1))
    idx = np.arange(nseg)[:, None] * hop + np.arange(n)[None, :]
    spec = np.fft.rfft(q[idx] * w, axis=1)[:, bin_lo:bin_hi + 1]
    return (2.0 / (cfg.input_rate_hz * float(np.sum(w * w)))) * (spec.real ** 2 + spec.imag ** 2)
