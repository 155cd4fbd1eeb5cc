"""The float kernels of the road classifier: the reference the integer ECU is held to.

:class:`FloatKernels` implements :class:`ecu.classifier.kernel.ClassifierKernels` in
numpy float64 with the same ROM filters and taper (read as floats) and the same tables (as
log10 H): float FIR (:class:`ecu.classifier.psd_float.FirDecimatorFloat`), ``numpy.fft``
Hann periodograms in physical units (m/s^2)^2/Hz, the Welch mean and its log10 bias
correction, ``numpy.polyfit`` for the line and the paper's 101-point ISO cost summed
explicitly (the integer kernels use the closed form). The fusion is the same rule in
float64 on the unquantised estimates. Outputs are :class:`ClassifierOutputF`: quantised
like the integer ones, plus the float figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ecu.classifier.config import SPEED_SIGNAL, Band, ClassifierConfig, band_plan, spectrum_bins
from ecu.classifier.psd_float import FirDecimatorFloat, hann_float, hann_periodogram
from ecu.classifier.rom import GD_A_N0_M3, N0_CPM, build_rom, welch_log10_bias
from ecu.classifier.tables import TransferTables
from ecu.classifier.types import COST_GRID_POINTS, ERROR_Q6_NONE, N_LEVELS, ClassifierOutput, ClassifierOutputF, \
    WindowDetail

#: log10 Gd_K(n0) of the ISO class lines A..H [log10 m^3].
_ISO_LOG_GD = tuple(math.log10(GD_A_N0_M3) + k * math.log10(4.0) for k in range(N_LEVELS))


def _q6(cost: float) -> int:
    """A cost in the output's unit: LSB 2^-6, rounded half up, saturated at 65535."""
    return min(ERROR_Q6_NONE, int(math.floor(cost * 64.0 + 0.5)))


def _q10(log_gd: float) -> int:
    """log10 Gd(n0) in the output's unit: LSB 2^-10, rounded half up, saturated to int16."""
    return max(-32768, min(32767, int(math.floor(log_gd * 1024.0 + 0.5))))


def fit_iso_float(x10: np.ndarray, y10: np.ndarray) -> tuple[float, float, np.ndarray, float]:
    """OLS line y = A x + B in log10-log10 and the 8 ISO costs over the 101-point grid.

    Returns (A, B, costs[8], log10 Gd(n0) of the best ISO-slope line).
    """
    a, b = np.polyfit(x10, y10, 1)
    grid = np.linspace(x10[0], x10[-1], COST_GRID_POINTS)
    fitted = a * grid + b
    lg_a = math.log10(GD_A_N0_M3)
    lg_n0 = math.log10(N0_CPM)
    costs = np.array([np.sum((fitted - (lg_a + k * math.log10(4.0) - 2.0 * (grid - lg_n0))) ** 2)
                      for k in range(N_LEVELS)])
    c = float(np.mean(fitted + 2.0 * grid))
    return float(a), float(b), costs, c - 2.0 * lg_n0


@dataclass(frozen=True, eq=False)
class WindowF:
    """One window's log10 PSD (bias corrected) and log10 n of its fit bins (ring bins ``a:z``)."""

    band: int
    a: int
    z: int
    log10_psd: np.ndarray
    x10: np.ndarray
    speed_mps: float
    n_segments: int


@dataclass(frozen=True, eq=False)
class FitF:
    """A float estimate: the line ``log10 G = slope log10 n + intercept``, the 8 ISO costs
    (a pass's float64 array, or the fused line's tuple), log10 Gd(n0) and the argmin level."""

    slope: float
    intercept: float
    costs: Sequence[float]
    log_gd: float
    level: int

    @property
    def error_q6(self) -> int:
        """Cost of the chosen level, quantised like the integer output."""
        return _q6(float(self.costs[self.level]))

    @property
    def log_gd_q10(self) -> int:
        """log10 Gd(n0), quantised like the integer output."""
        return _q10(self.log_gd)

    def cost_gain_q6(self, level: int) -> float:
        """``(costs[level] - costs[self.level]) * 64`` (unquantised)."""
        return (self.costs[level] - self.costs[self.level]) * 64.0

    def log_gd_delta_q10(self, ref: "FitF") -> float:
        """``(log_gd - ref.log_gd) * 1024`` (unquantised): the change detector's deviation."""
        return (self.log_gd - ref.log_gd) * 1024.0

    def output_extras(self) -> dict:
        """The unquantised figures of :class:`ClassifierOutputF`."""
        return {"error_f": float(self.costs[self.level]), "log_gd_f": self.log_gd, "slope_f": self.slope,
                "costs_f": tuple(float(c) for c in self.costs)}


class FloatKernels:
    """The float reference's kernel set for one configuration and its transfer tables.

    Parameters
    ----------
    config : ClassifierConfig
        The classifier's configuration.
    tables : TransferTables
        Calibrated H tables (their float view); checked against ``config`` here.
    """

    name = "float"
    output_type = ClassifierOutputF

    def __init__(self, config: ClassifierConfig, tables: TransferTables) -> None:
        tables.check_compatible(config)
        self._rom = build_rom(config)
        self._n = config.fft_len
        self._bin0, self._bin1 = spectrum_bins(config)
        w = hann_float(self._rom.hann_q15)
        self._s2 = float(np.sum(w ** 2))
        self._w_mps2 = w * config.acc_lsb_mps2      # taper with the raw LSB folded in
        # a half segment's taper (even samples, zero padded) and its energy, taken as half of
        # the full taper's as the integer kernels do (exponent + 1)
        self._w_half_mps2 = np.concatenate([self._w_mps2[::2], np.zeros(self._n // 2)])
        self._bins = np.arange(self._bin0, self._bin1 + 1)
        self._h = [tables.on_bins(config.sensor, b.index, self._bin0, self._bin1) for b in band_plan(config)]
        self._bias = [0.0] + [-welch_log10_bias(k) for k in range(1, config.k_max + 1)]
        self._ring = np.zeros((config.k_max, self._bin1 - self._bin0 + 1))

    def decimator(self, decimation: int) -> FirDecimatorFloat:
        """A fresh float FIR decimator (the ROM's taps as floats; raw units)."""
        return FirDecimatorFloat(self._rom.fir_q15[decimation], decimation)

    def store_spectrum(self, slot: int, segment: Sequence[float], band: Band) -> None:
        """Hann periodogram of a segment in (m/s^2)^2/Hz into ``slot`` (a half segment: the
        half-length taper, zero padded)."""
        seg = np.asarray(segment, dtype=float)
        if seg.size == self._n // 2:
            seg = np.concatenate([seg, np.zeros(self._n // 2)])
            self._ring[slot] = hann_periodogram(seg, self._w_half_mps2, self._s2 / 2.0, band.rate_hz,
                                                self._bin0, self._bin1)
            return
        self._ring[slot] = hann_periodogram(seg, self._w_mps2, self._s2, band.rate_hz, self._bin0, self._bin1)

    def window(self, slots: list[int], band: Band, a: int, z: int, v_raw: int) -> WindowF | None:
        """Welch mean of ``slots`` over ring bins ``a:z`` in log10, bias corrected."""
        mean_psd = self._ring[slots, a:z].mean(axis=0)
        if not np.all(mean_psd > 0.0):
            return None
        v = v_raw * SPEED_SIGNAL.lsb
        k = len(slots)
        return WindowF(band=band.index, a=a, z=z, log10_psd=np.log10(mean_psd) + self._bias[k],
                       x10=np.log10(self._bins[a:z] * band.rate_hz / self._n / v), speed_mps=v, n_segments=k)

    def _road_log10_psd(self, w: WindowF, level: int) -> np.ndarray:
        """log10 of the road's spatial PSD: minus log10 H of ``level``, G = v G_t."""
        return w.log10_psd - self._h[w.band][level, w.a:w.z] + math.log10(w.speed_mps)

    def fit(self, w: WindowF, level: int) -> FitF:
        """One pass with the table of ``level`` (:func:`fit_iso_float`); level = argmin."""
        slope, intercept, costs, log_gd = fit_iso_float(w.x10, self._road_log10_psd(w, level))
        return FitF(slope=slope, intercept=intercept, costs=costs, log_gd=log_gd, level=int(np.argmin(costs)))

    def window_detail(self, w: WindowF, fit: FitF, table_level: int) -> WindowDetail:
        """The pass's per-bin road PSD and line."""
        return WindowDetail(n_cpm=np.power(10.0, w.x10), log10_road_psd=self._road_log10_psd(w, table_level),
                            slope=fit.slope, intercept=fit.intercept, table_level=table_level,
                            costs=tuple(float(c) for c in fit.costs), log_gd=fit.log_gd, speed_mps=w.speed_mps,
                            n_segments=w.n_segments)

    @staticmethod
    def fuse(outputs: Sequence[ClassifierOutput]) -> FitF:
        """Mean of the outputs' ``log_gd_f``: the ISO-slope line (slope -2) through it and the
        paper's cost ``101 (lg - lg_K)^2`` per class."""
        lg_f = sum(float(o.log_gd_f) for o in outputs) / len(outputs)
        costs_f = tuple(COST_GRID_POINTS * (lg_f - x) ** 2 for x in _ISO_LOG_GD)
        level = min(range(N_LEVELS), key=lambda k: (costs_f[k], k))
        return FitF(slope=-2.0, intercept=lg_f + 2.0 * math.log10(N0_CPM), costs=costs_f, log_gd=lg_f, level=level)
