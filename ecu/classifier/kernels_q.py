"""The integer kernels of the road classifier: the ECU's arithmetic, as the C port runs it.

:class:`IntegerKernels` implements :class:`ecu.classifier.kernel.ClassifierKernels` with
the fixed-point kernels of :mod:`ecu.classifier.psd_q` (FIR decimation with 64-bit
accumulation; Hann taper, block floating point and CMSIS-DSP ``arm_rfft_q31``; power
spectra as uint32 mantissas with one exponent per segment; the Welch average in log2) and
:mod:`ecu.classifier.fit_q` (least-squares line and closed-form ISO costs in log2):

- the ring keeps ``k_max`` segment spectra as uint32 mantissas (int64 array) and an
  exponent each;
- a window's log2 PSD (Q16.16) is the aligned mantissa sum in log2 plus the band's PSD
  constant and the K-segment Welch bias correction (ROM);
- a pass subtracts log2 H of the table level (Q6.9 shifted to Q16.16, ROM) per bin and
  fits ``log2 j`` (Q4.12, ROM) against it with log2 v (Q16.16);
- the fusion averages two log10 Gd(n0) estimates (Q10) and costs the fused ISO-slope line
  against the class lines of :data:`ecu.classifier.rom.ISO_LOG_GD_Q10`.

Integers only in this module (a test scans it); :meth:`IntegerKernels.window_detail`
hands the integer arrays to :func:`ecu.classifier.view.window_detail_q` to dequantise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ecu.classifier.config import SPEED_SIGNAL, Band, ClassifierConfig, band_plan, spectrum_bins
from ecu.classifier.fit_q import EstimateQ, FitQ, fit_iso_q
from ecu.classifier.psd_q import FirDecimatorQ, log2_bins_q12, rfft_q31, segment_power_q, welch_log2_q16
from ecu.classifier.rom import ISO_LOG_GD_Q10, build_rom
from ecu.classifier.tables import H_FRAC_BITS, TransferTables
from ecu.classifier.types import COST_GRID_POINTS, N_LEVELS, ClassifierOutput, WindowDetail
from ecu.classifier.view import window_detail_q
from ecu.fixed_point import div_round, log2_q16, rshift_round, sat_uint16


@dataclass(frozen=True, eq=False)
class WindowQ:
    """One window's Welch log2 PSD and the abscissa of its fit bins (ring bins ``a:z``).

    ``log2_psd_q16``: log2 of the temporal acceleration PSD per bin, Q16.16, Welch bias
    corrected; ``u_q12``: log2 j of the bins (Q4.12); ``log2_speed_q16``: log2 v (Q16.16).
    """

    band: int
    a: int
    z: int
    log2_psd_q16: np.ndarray
    u_q12: np.ndarray
    log2_speed_q16: int
    v_raw: int
    n_segments: int


class IntegerKernels:
    """The ECU's kernel set for one configuration and its transfer tables.

    Parameters
    ----------
    config : ClassifierConfig
        The classifier's configuration.
    tables : TransferTables
        Calibrated H tables; checked against ``config`` here (raises
        :class:`ecu.errors.CalibrationError` on a mismatch).
    """

    name = "q"
    output_type = ClassifierOutput

    def __init__(self, config: ClassifierConfig, tables: TransferTables) -> None:
        tables.check_compatible(config)
        self._rom = build_rom(config)
        self._bin0, self._bin1 = spectrum_bins(config)
        self._hann = np.array(self._rom.hann_q15, dtype=np.int64)
        # a half segment's taper: the Hann's even samples (a Hann of N/2 points), zero padded
        self._hann_half = np.concatenate([self._hann[::2], np.zeros(config.fft_len // 2, dtype=np.int64)])
        self._pad = np.zeros(config.fft_len // 2, dtype=np.int64)
        self._fft = rfft_q31(config.fft_len)
        self._u_q12 = log2_bins_q12(self._bin0, self._bin1)
        # ROM: per band, log2 H of every level in Q16.16 over the ring's bin range
        self._h_q16 = [tables.on_bins(config.sensor, b.index, self._bin0, self._bin1, q9=True) << (16 - H_FRAC_BITS)
                       for b in band_plan(config)]
        # RAM: the ring of segment spectra (uint32 mantissas) and their block exponents
        self._ring = np.zeros((config.k_max, self._bin1 - self._bin0 + 1), dtype=np.int64)
        self._ring_exp = [0] * config.k_max

    def decimator(self, decimation: int) -> FirDecimatorQ:
        """A fresh FIR decimator (Q15 taps of the ROM; output acceleration with 8 extra bits)."""
        return FirDecimatorQ(self._rom.fir_q15[decimation], decimation)

    def store_spectrum(self, slot: int, segment: Sequence[int], band: Band) -> None:
        """Block-floating-point Q31 power spectrum of a segment into ``slot`` (band-independent).

        A half segment (N/2 samples, after a restart) gets the half-length taper and zero
        padding; its taper has half the energy of the Hann of N, so the exponent is one
        higher (power doubled, exact).
        """
        seg = np.array(segment, dtype=np.int64)
        half = seg.size == self._pad.size
        if half:
            seg = np.concatenate([seg, self._pad])
        mant, exp, _ = segment_power_q(seg, self._hann_half if half else self._hann, self._fft,
                                       self._bin0, self._bin1)
        self._ring[slot] = mant
        self._ring_exp[slot] = exp + int(half)

    def window(self, slots: list[int], band: Band, a: int, z: int, v_raw: int) -> WindowQ | None:
        """Welch log2 PSD of ``slots`` over ring bins ``a:z`` (Q16.16, bias corrected)."""
        lpsd, ok = welch_log2_q16(self._ring[slots, a:z], [self._ring_exp[i] for i in slots],
                                  self._rom.psd_const_q16[band.index])
        if not ok:
            return None
        k = len(slots)
        return WindowQ(band=band.index, a=a, z=z, log2_psd_q16=lpsd + self._rom.bias_q16[k],
                       u_q12=self._u_q12[a:z], log2_speed_q16=log2_q16(v_raw) - (SPEED_SIGNAL.frac_bits << 16),
                       v_raw=v_raw, n_segments=k)

    def _road_log2_psd_q16(self, w: WindowQ, level: int) -> np.ndarray:
        """The window's log2 PSD minus log2 H of ``level`` (the road's temporal PSD, Q16.16)."""
        return w.log2_psd_q16 - self._h_q16[w.band][level, w.a:w.z]

    def fit(self, w: WindowQ, level: int) -> FitQ | None:
        """One pass with the table of ``level`` (:func:`ecu.classifier.fit_q.fit_iso_q`)."""
        rom = self._rom
        return fit_iso_q(w.u_q12, self._road_log2_psd_q16(w, level), w.log2_speed_q16,
                         rom.log2_rate_over_n_q16[w.band], rom.log2_gd_a_q16, rom.log2_n0_q16,
                         rom.log10_2_q30, rom.log10_2_sq_q16)

    def window_detail(self, w: WindowQ, fit: FitQ, table_level: int) -> WindowDetail:
        """The pass's per-bin road PSD and line, dequantised (debug and study view)."""
        return window_detail_q(w.u_q12, self._road_log2_psd_q16(w, table_level), w.log2_speed_q16,
                               self._rom.log2_rate_over_n_q16[w.band], w.v_raw, fit, table_level,
                               w.n_segments)

    @staticmethod
    def fuse(outputs: Sequence[ClassifierOutput]) -> EstimateQ:
        """Mean of the outputs' ``log_gd_q10`` and the ISO costs of that ISO-slope line.

        ``lg = div_round(sum lg_q10, n)`` (Q10); ``e_K = lg - ISO_K`` (Q10, |e| < 2^15);
        ``cost_K = sat_uint16(rshift_round(101 e_K^2, 14))`` (Q20 -> Q6, int64). The level is
        the argmin of ``|e_K|`` (lowest index on ties): the uint16 costs saturate 1.6
        decades from a class line, and an estimate far off every class must still take the
        nearest one.
        """
        lg = div_round(sum(o.log_gd_q10 for o in outputs), len(outputs))
        costs = tuple(sat_uint16(rshift_round(COST_GRID_POINTS * (lg - iso) * (lg - iso), 14))
                      for iso in ISO_LOG_GD_Q10)
        level = min(range(N_LEVELS), key=lambda k: (abs(lg - ISO_LOG_GD_Q10[k]), k))
        return EstimateQ(costs_q6=costs, level=level, log_gd_q10=lg)
