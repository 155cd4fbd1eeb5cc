"""Float reference of the road classifier: the pipeline of :mod:`ecu.classifier.classifier_q` in
numpy float64, same configuration, same tables (as floats), same API and outputs.

What differs from the integer path is only the arithmetic: float FIR, ``numpy.fft.rfft``
power spectra in physical units (m/s^2)^2/Hz, ``log10``, ``numpy.polyfit`` for the line and
the 101-point ISO cost summed explicitly (the integer path uses the closed form). The
decision rules (speed band, segments per window, fit bins, confirmation) are the shared
integer functions of :mod:`ecu.classifier.config`, so back-to-back differences are numeric.
"""

from __future__ import annotations

import math
from collections import deque
from operator import mul
from dataclasses import dataclass

import numpy as np

from ecu.classifier.config import (
    SPEED_LSB_EXP,
    ClassifierConfig,
    band_plan,
    confirm_level,
    fit_bins,
    kmh_to_raw,
    segments_for_window,
    select_band,
)
from ecu.classifier.gaps import SampleHold
from ecu.classifier.rom import GD_A_N0_M3, N0_CPM, build_rom, welch_log10_bias
from ecu.classifier.types import (
    ERROR_Q6_NONE,
    FAULT_ACC_CLIPPED,
    FAULT_ACC_RANGE,
    FAULT_FILLING,
    FAULT_FIT,
    FAULT_HELD,
    FAULT_SPEED_RANGE,
    FAULT_SPEED_UNSTEADY,
    FAULT_STALE,
    LEVEL_UNKNOWN,
    ClassifierOutput,
    WindowDetail,
)
from ecu.classifier.window import ClassifierWindowMixin
from ecu.fixed_point import div_round
from ecu.classifier.psd_float import fir_float, hann_float
from ecu.classifier.tables import TransferTables

N_LEVELS = 8
GRID_POINTS = 101


@dataclass(frozen=True)
class ClassifierOutputF(ClassifierOutput):
    """:class:`ClassifierOutput` plus the unquantised float figures of the reference."""

    error_f: float = float("nan")
    log_gd_f: float = float("nan")
    slope_f: float = float("nan")
    costs_f: tuple[float, ...] = ()


def fit_iso_float(x10: np.ndarray, y10: np.ndarray) -> tuple[float, float, np.ndarray, float]:
    """OLS line y = A x + B in log10-log10 and the 8 ISO costs over the 101-point grid.

    Returns (A, B, costs[8], log10 Gd(n0) of the best ISO-slope line).
    """
    a, b = np.polyfit(x10, y10, 1)
    grid = np.linspace(x10[0], x10[-1], GRID_POINTS)
    fitted = a * grid + b
    lg_a = math.log10(GD_A_N0_M3)
    lg_n0 = math.log10(N0_CPM)
    costs = np.array([np.sum((fitted - (lg_a + k * math.log10(4.0) - 2.0 * (grid - lg_n0))) ** 2)
                      for k in range(N_LEVELS)])
    c = float(np.mean(fitted + 2.0 * grid))
    return float(a), float(b), costs, c - 2.0 * lg_n0


class RoadClassifierFloat(ClassifierWindowMixin):
    """Float reference of :class:`ecu.classifier.classifier_q.RoadClassifierQ` (same constructor and API)."""

    _OUTPUT = ClassifierOutputF

    def __init__(self, config: ClassifierConfig, tables: TransferTables) -> None:
        tables.check_compatible(config)
        self.config = config
        self._rom = build_rom(config)
        self._bands = band_plan(config)
        self._hyst_raw = kmh_to_raw(config.band_hysteresis_kmh)
        self._speed_lo_raw = kmh_to_raw(config.speed_min_kmh)
        self._speed_hi_raw = kmh_to_raw(config.speed_max_kmh)
        self._n = config.fft_len
        self._hop = config.fft_len // 2
        self._bin0 = config.fit_min_bin
        self._bin1 = max(b.bin_hi for b in self._bands)
        self._nbins = self._bin1 - self._bin0 + 1
        self._w = hann_float(self._rom.hann_q15)
        self._s2 = float(np.sum(self._w ** 2))
        self._lsb = 2.0 ** -config.acc_lsb_exp
        self._bins = np.arange(self._bin0, self._bin1 + 1)
        self._h = []
        for b in self._bands:
            lo, hi = tables.bin_range(config.sensor, b.index)
            per_level = []
            for lvl in range(N_LEVELS):
                full = np.zeros(self._nbins)
                a, z = max(lo, self._bin0), min(hi, self._bin1)
                full[a - self._bin0:z - self._bin0 + 1] = tables.log10_h(config.sensor, b.index, lvl)[a - lo:z - lo + 1]
                per_level.append(full)
            self._h.append(per_level)
        self._bias = [0.0] + [-welch_log10_bias(k) for k in range(1, config.k_max + 1)]
        self.reset()

    def reset(self) -> None:
        """Back to power-on (see :meth:`ecu.classifier.classifier_q.RoadClassifierQ.reset`)."""
        self._band = -1
        self._fir_h: tuple[float, ...] | None = None
        self._line: deque[float] = deque()
        self._count = 0
        self._dec = 1
        self._seg: list[float] = []
        self._half_speed_sum = 0
        self._half_speed_prev = 0
        self._half_count = 0
        self._half_held = self._half_held_prev = 0
        self._half_clip = self._half_clip_prev = 0
        self._ring = np.zeros((self.config.k_max, self._nbins))
        self._ring_speed = [0] * self.config.k_max
        self._ring_held = [0] * self.config.k_max
        self._ring_clip = [0] * self.config.k_max
        self.hold = SampleHold(self.config.hold_max_cycles)
        self._ring_next = 0
        self._ring_count = 0
        self._halted = False
        self._stall = 0
        self._pending = 0
        self._confirm = (LEVEL_UNKNOWN, LEVEL_UNKNOWN, 0)
        self._deferred: tuple | None = None
        self.hop_ran = False
        self._last_window: WindowDetail | None = None

    def last_window(self) -> WindowDetail | None:
        """The last successful evaluation's window (see
        :meth:`ecu.classifier.classifier_q.RoadClassifierQ.last_window`); float64 values."""
        return self._last_window

    def _restart_window(self, decimation: int) -> None:
        h = fir_float(self._rom.fir_q15[decimation])
        self._fir_h = tuple(float(v) for v in h[::-1])
        self._line = deque([0.0] * len(h), maxlen=len(h))
        self._count = 0
        self._dec = decimation
        self._reset_window_counts()

    def _drop_filter(self) -> None:
        self._fir_h = None

    def _intake(self, acc_raw: int | None, speed_uq8_8: int | None, defer: bool) -> ClassifierOutput | None:
        if speed_uq8_8 is None:
            return self._halt(FAULT_STALE)
        if isinstance(speed_uq8_8, bool) or not isinstance(speed_uq8_8, (int, np.integer)) or \
                not self._speed_lo_raw <= speed_uq8_8 <= self._speed_hi_raw:
            return self._halt(FAULT_SPEED_RANGE)
        if acc_raw is None:
            acc_raw = self.hold.repeat()
            if acc_raw is None:
                return self._halt(FAULT_STALE)
            self._half_held += 1
        else:
            if isinstance(acc_raw, bool) or not isinstance(acc_raw, (int, np.integer)) or \
                    not -32768 <= acc_raw <= 32767:
                return self._halt(FAULT_ACC_RANGE)
            acc_raw = int(acc_raw)
            self.hold.take(acc_raw)
            if acc_raw >= 32767 or acc_raw <= -32767:
                self._pending |= FAULT_ACC_CLIPPED
                self._half_clip += 1
        speed = int(speed_uq8_8)
        if self._halted:
            self._halted = False
            self._stall = 0
        band = select_band(self._bands, self._band, speed, self._hyst_raw)
        if band != self._band:
            if self._fir_h is None or self._bands[band].decimation != self._dec:
                self._restart_window(self._bands[band].decimation)
            self._band = band
        self._line.append(float(acc_raw))
        self._count += 1
        if self._count % self._dec or self._count < len(self._fir_h):
            return None
        y = sum(map(mul, self._fir_h, self._line))
        self._seg.append(y)
        self._half_speed_sum += speed
        self._half_count += 1
        if self._half_count < self._hop:
            return None
        self._half_count = 0
        prev, self._half_speed_prev = self._half_speed_prev, self._half_speed_sum
        self._half_speed_sum = 0
        held, self._half_held_prev = self._half_held_prev + self._half_held, self._half_held
        clip, self._half_clip_prev = self._half_clip_prev + self._half_clip, self._half_clip
        self._half_held = self._half_clip = 0
        if len(self._seg) < self._n:
            return None
        seg_speed = div_round(prev + self._half_speed_prev, self._n)
        seg = np.asarray(self._seg)
        del self._seg[:self._hop]
        if defer:
            self._deferred = (seg, seg_speed, held, clip)
            return None
        self.hop_ran = True
        return self._run_hop(seg, seg_speed, held, clip)

    def _run_hop(self, seg: np.ndarray, seg_speed: int, held: int, clip: int) -> ClassifierOutputF:
        band_obj = self._bands[self._band]
        x = seg * (self._w * self._lsb)
        spec = np.fft.rfft(x)[self._bin0:self._bin1 + 1]
        psd = (2.0 / (band_obj.rate_hz * self._s2)) * (spec.real ** 2 + spec.imag ** 2)
        i = self._ring_next
        self._ring[i] = psd
        self._ring_speed[i] = seg_speed
        self._ring_held[i] = held
        self._ring_clip[i] = clip
        self._ring_next = (i + 1) % self.config.k_max
        self._ring_count = min(self._ring_count + 1, self.config.k_max)
        return self._evaluate()

    def _evaluate(self) -> ClassifierOutputF:
        cfg = self.config
        band = self._bands[self._band]
        newest = (self._ring_next - 1) % cfg.k_max
        k = min(self._ring_count, segments_for_window(cfg, band, self._ring_speed[newest]))
        if k < cfg.k_min:
            self._pending |= FAULT_FILLING
            return self._invalid_output(self._confirm[0], n_segments=k)
        idx = [(newest - i) % cfg.k_max for i in range(k)]
        speeds = [self._ring_speed[i] for i in idx]
        v_raw = div_round(sum(speeds), k)
        if (max(speeds) - min(speeds)) * 100 > cfg.speed_unsteady_pct * v_raw:
            self._pending |= FAULT_SPEED_UNSTEADY
        span = k * self._n * band.decimation
        held = sum(self._ring_held[i] for i in idx)
        clip = sum(self._ring_clip[i] for i in idx)
        if held * 100 > cfg.held_max_pct * span:
            self._pending |= FAULT_HELD
        j_lo, j_hi = fit_bins(cfg, band, v_raw)
        if j_hi - j_lo + 1 < cfg.fit_min_bins:
            self._pending |= FAULT_FIT
            self._confirm = (LEVEL_UNKNOWN, LEVEL_UNKNOWN, 0)
            return self._invalid_output(LEVEL_UNKNOWN, n_segments=k)
        a, z = j_lo - self._bin0, j_hi - self._bin0 + 1
        mean_psd = self._ring[idx, a:z].mean(axis=0)
        if not np.all(mean_psd > 0.0):
            self._pending |= FAULT_FIT
            self._confirm = (LEVEL_UNKNOWN, LEVEL_UNKNOWN, 0)
            return self._invalid_output(LEVEL_UNKNOWN, n_segments=k)
        v = v_raw / float(1 << SPEED_LSB_EXP)
        lpsd = np.log10(mean_psd) + self._bias[k]
        x10 = np.log10(self._bins[a:z] * band.rate_hz / self._n / v)
        level = cfg.first_pass_level
        results = []
        for _ in range(2):
            table_level = level
            y10 = lpsd - self._h[band.index][level][a:z] + math.log10(v)
            slope, intercept, costs, log_gd = fit_iso_float(x10, y10)
            level = int(np.argmin(costs))
            results.append((slope, costs, log_gd, level))
        first_level = results[0][3]
        slope, costs, log_gd, raw = results[1]
        self._last_window = WindowDetail(
            n_cpm=np.power(10.0, x10), log10_road_psd=y10, slope=slope, intercept=intercept,
            table_level=table_level, costs=tuple(float(c) for c in costs), log_gd=log_gd, speed_mps=v,
            n_segments=k)
        cur = self._confirm[0]
        gain = (costs[cur] - costs[raw]) * 64.0 if cur != LEVEL_UNKNOWN else 0.0
        self._confirm = confirm_level(self._confirm, raw, gain, cfg.confirm_margin_q6, cfg.confirm_hops)
        bits = self._pending
        self._pending = 0
        err = float(costs[raw])
        return ClassifierOutputF(
            level=self._confirm[0], error_q6=min(ERROR_Q6_NONE, int(math.floor(err * 64.0 + 0.5))),
            log_gd_q10=max(-32768, min(32767, int(math.floor(log_gd * 1024.0 + 0.5)))),
            first_pass_level=first_level, sensor=cfg.sensor_code, valid=True, fault_bits=bits,
            raw_level=raw, n_segments=k, band=band.index, held_permille=(held * 1000 + span // 2) // span,
            clipped_permille=(clip * 1000 + span // 2) // span, error_f=err, log_gd_f=log_gd,
            slope_f=slope, costs_f=tuple(float(c) for c in costs))
