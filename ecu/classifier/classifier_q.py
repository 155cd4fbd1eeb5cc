"""The integer road classifier (PHYSICS.md section 4), as the C port would run it.

Per 2 ms cycle, :meth:`RoadClassifierQ.push_sample` takes the configured sensor's raw
acceleration integer and the latest raw speed (uq8_8) and, when a hop completes, returns a
:class:`ClassifierOutput`. Pipeline:

1. speed band with hysteresis (:func:`ecu.classifier.config.select_band`); its decimation D
   sets the classifier rate 500/D Hz (100 Hz up to 45 km/h, 125 Hz to 55, 167 Hz to 75,
   250 Hz above). A change of D restarts the window (segments of two rates cannot be
   averaged); the confirmed level is kept meanwhile.
2. anti-alias FIR + decimation (:class:`ecu.classifier.psd_q.FirDecimatorQ`).
3. every ``N/2`` decimated samples (50 % overlap) a Hann-tapered Q31 FFT of the last N
   samples (CMSIS-DSP ``arm_rfft_q31``, block floating point) whose power spectrum goes
   into a ring of ``k_max`` segment spectra (uint32 mantissas + one exponent each), so the
   work per hop is bounded and nothing is re-transformed.
4. the hop's window: the newest K segments, K = the number that covers ``window_m`` of
   road at the current speed; their average in log2 (:func:`ecu.classifier.psd_q.welch_log2_q16`),
   plus the K-segment Welch log bias correction.
5. first pass with the table of ``first_pass_level``, second pass with the table of the
   first pass's level: subtract log2 H per bin, convert to the spatial PSD
   (n = f/v, G = v G_t), least-squares line and the 8 ISO costs
   (:func:`ecu.classifier.fit_q.fit_iso_q`); level = argmin.
6. confirmation rule (:func:`ecu.classifier.config.confirm_level`).

:meth:`RoadClassifierQ.last_window` returns the last evaluation's per-bin road PSD estimate,
line, table level and costs (:class:`ecu.classifier.types.WindowDetail`, floats, for the
paper's Figures 11-14); it keeps references to the hop's integer arrays and dequantises only
when asked, so the ECU path pays nothing for it.

Gap tolerance (:mod:`ecu.classifier.gaps`): a missing sample (None) is replaced by the last
valid sample for up to ``hold_max_cycles`` consecutive cycles and counted per segment; a
window with more than ``held_max_pct`` held input cycles is flagged (FAULT_HELD).

Bad input never raises: a speed out of range or stale, a gap longer than
``hold_max_cycles`` or an acceleration outside int16 stops the pipeline, sets the level to
unknown and a fault bit; an invalid output is then emitted at once and every
``stall_cycles`` cycles until valid samples return (the window restarts). A sample at the
int16 rails (saturated sensor) is used, counted and flagged (FAULT_ACC_CLIPPED). Integers
only in this module (a test scans it).
"""

from __future__ import annotations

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
from ecu.classifier.fit_q import fit_iso_q
from ecu.classifier.gaps import SampleHold
from ecu.classifier.rom import build_rom
from ecu.classifier.types import (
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
from ecu.fixed_point import INT16_MAX, INT16_MIN, UINT16_MAX, div_round, log2_q16
from ecu.classifier.psd_q import FirDecimatorQ, RfftQ31, log2_bins_q12, segment_power_q, welch_log2_q16
from ecu.classifier.tables import H_FRAC_BITS, TransferTables

N_LEVELS = 8


def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


class RoadClassifierQ(ClassifierWindowMixin):
    """Integer ISO 8608 road classifier fed one sample per control cycle.

    Parameters
    ----------
    config : ClassifierConfig
        Pipeline settings (sensor, window, bands, confirmation rule ...).
    tables : TransferTables
        Calibrated H tables; checked against ``config`` here (raises
        :class:`ecu.errors.CalibrationError` on a mismatch, the only exception this class
        raises, and only at construction).
    """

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
        self._hann = np.array(self._rom.hann_q15, dtype=np.int64)
        self._fft = RfftQ31(self._n)
        self._u_q12 = log2_bins_q12(self._bin0, self._bin1)
        # ROM: per band and level, log2 H in Q16.16 over the ring's bin range (the table's
        # own range is a superset of every fit, checked by check_compatible)
        self._h_q16 = []
        for b in self._bands:
            lo, hi = tables.bin_range(config.sensor, b.index)
            per_level = []
            for lvl in range(N_LEVELS):
                q = tables.log2_h_q9(config.sensor, b.index, lvl) << (16 - H_FRAC_BITS)
                full = np.zeros(self._nbins, dtype=np.int64)
                a, z = max(lo, self._bin0), min(hi, self._bin1)
                full[a - self._bin0:z - self._bin0 + 1] = q[a - lo:z - lo + 1]
                per_level.append(full)
            self._h_q16.append(per_level)
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to power-on: no band, empty window, level unknown, no pending faults."""
        self._band = -1
        self._fir: FirDecimatorQ | None = None
        self._seg: list[int] = []
        self._half_speed_sum = 0
        self._half_speed_prev = 0
        self._half_count = 0
        self._half_held = self._half_held_prev = 0
        self._half_clip = self._half_clip_prev = 0
        self._ring = np.zeros((self.config.k_max, self._nbins), dtype=np.int64)
        self._ring_exp = [0] * self.config.k_max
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
        self._last_eval: tuple | None = None

    def last_window(self) -> WindowDetail | None:
        """The last successful evaluation's per-bin road PSD, line, table level and costs.

        Read-only debug/study view (paper Figures 11-14), dequantised to floats on request
        (:func:`ecu.classifier.view.window_detail_q`); None before the first estimate since
        :meth:`reset`. It is kept across later invalid outputs (a stall, a filling window),
        so compare ``n_segments``/the output's ``valid`` when it matters.
        """
        if self._last_eval is None:
            return None
        from ecu.classifier.view import window_detail_q

        return window_detail_q(*self._last_eval)

    def _restart_window(self, decimation: int) -> None:
        self._fir = FirDecimatorQ(self._rom.fir_q15[decimation], decimation)
        self._reset_window_counts()

    def _drop_filter(self) -> None:
        self._fir = None

    # ----------------------------------------------------------------- per cycle
    def _intake(self, acc_raw: int | None, speed_uq8_8: int | None, defer: bool) -> ClassifierOutput | None:
        """One cycle's input checks, gap hold, band, FIR; a hop when a half segment completes."""
        if speed_uq8_8 is None:
            return self._halt(FAULT_STALE)
        if not _is_int(speed_uq8_8) or not self._speed_lo_raw <= speed_uq8_8 <= self._speed_hi_raw:
            return self._halt(FAULT_SPEED_RANGE)
        if acc_raw is None:
            acc_raw = self.hold.repeat()
            if acc_raw is None:
                return self._halt(FAULT_STALE)
            self._half_held += 1
        else:
            if not _is_int(acc_raw) or not INT16_MIN <= acc_raw <= INT16_MAX:
                return self._halt(FAULT_ACC_RANGE)
            acc_raw = int(acc_raw)
            self.hold.take(acc_raw)
            if acc_raw >= INT16_MAX or acc_raw <= -INT16_MAX:
                self._pending |= FAULT_ACC_CLIPPED
                self._half_clip += 1
        speed = int(speed_uq8_8)
        if self._halted:
            self._halted = False
            self._stall = 0
        band = select_band(self._bands, self._band, speed, self._hyst_raw)
        if band != self._band:
            if self._fir is None or self._bands[band].decimation != self._bands[self._band].decimation:
                self._restart_window(self._bands[band].decimation)
            self._band = band
        y = self._fir.push(int(acc_raw))
        if y is None:
            return None
        self._seg.append(y)
        self._half_speed_sum += speed
        self._half_count += 1
        if self._half_count < self._hop:
            return None
        # a half segment is complete
        self._half_count = 0
        prev, self._half_speed_prev = self._half_speed_prev, self._half_speed_sum
        self._half_speed_sum = 0
        # held / clipped input cycles per half segment; a segment counts its two halves
        held, self._half_held_prev = self._half_held_prev + self._half_held, self._half_held
        clip, self._half_clip_prev = self._half_clip_prev + self._half_clip, self._half_clip
        self._half_held = self._half_clip = 0
        if len(self._seg) < self._n:
            return None
        seg_speed = div_round(prev + self._half_speed_prev, self._n)
        seg = np.array(self._seg, dtype=np.int64)
        del self._seg[:self._hop]
        if defer:
            self._deferred = (seg, seg_speed, held, clip)
            return None
        self.hop_ran = True
        return self._run_hop(seg, seg_speed, held, clip)

    def _run_hop(self, seg: np.ndarray, seg_speed: int, held: int, clip: int) -> ClassifierOutput:
        self._store_segment(seg, seg_speed, held, clip)
        return self._evaluate()

    def _store_segment(self, seg: np.ndarray, seg_speed: int, held: int, clip: int) -> None:
        mant, exp, _ = segment_power_q(seg, self._hann, self._fft, self._bin0, self._bin1)
        i = self._ring_next
        self._ring[i] = mant
        self._ring_exp[i] = exp
        self._ring_speed[i] = seg_speed
        self._ring_held[i] = held
        self._ring_clip[i] = clip
        self._ring_next = (i + 1) % self.config.k_max
        self._ring_count = min(self._ring_count + 1, self.config.k_max)

    # ----------------------------------------------------------------- per hop
    def _evaluate(self) -> ClassifierOutput:
        cfg = self.config
        band = self._bands[self._band]
        newest = (self._ring_next - 1) % cfg.k_max
        k_target = segments_for_window(cfg, band, self._ring_speed[newest])
        k = min(self._ring_count, k_target)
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
        lpsd, ok = welch_log2_q16(self._ring[idx, a:z], [self._ring_exp[i] for i in idx],
                                  self._rom.psd_const_q16[band.index])
        if not ok:
            self._pending |= FAULT_FIT
            self._confirm = (LEVEL_UNKNOWN, LEVEL_UNKNOWN, 0)
            return self._invalid_output(LEVEL_UNKNOWN, n_segments=k)
        lpsd = lpsd + self._rom.bias_q16[k]
        log2_v = log2_q16(v_raw) - (SPEED_LSB_EXP << 16)
        u = self._u_q12[a:z]
        fits = []
        level = cfg.first_pass_level
        for _ in range(2):
            table_level = level
            y = lpsd - self._h_q16[band.index][level][a:z]
            fit = fit_iso_q(u, y, log2_v,
                            self._rom.log2_rate_over_n_q16[band.index], self._rom.log2_gd_a_q16,
                            self._rom.log2_n0_q16, self._rom.log10_2_q30, self._rom.log10_2_sq_q16)
            if fit is None:
                self._pending |= FAULT_FIT
                self._confirm = (LEVEL_UNKNOWN, LEVEL_UNKNOWN, 0)
                return self._invalid_output(LEVEL_UNKNOWN, n_segments=k)
            fits.append(fit)
            level = fit.level
        first, second = fits
        # references only (the arrays are this hop's anyway): last_window() dequantises
        self._last_eval = (u, y, log2_v, self._rom.log2_rate_over_n_q16[band.index], v_raw, second,
                           table_level, k)
        cur = self._confirm[0]
        gain = second.costs_q6[cur] - second.costs_q6[second.level] if cur != LEVEL_UNKNOWN else 0
        self._confirm = confirm_level(self._confirm, second.level, gain, cfg.confirm_margin_q6,
                                      cfg.confirm_hops)
        bits = self._pending
        self._pending = 0
        return ClassifierOutput(level=self._confirm[0], error_q6=min(UINT16_MAX, second.costs_q6[second.level]),
                                log_gd_q10=second.log_gd_q10, first_pass_level=first.level,
                                sensor=cfg.sensor_code, valid=True, fault_bits=bits,
                                raw_level=second.level, n_segments=k, band=band.index,
                                held_permille=(held * 1000 + span // 2) // span,
                                clipped_permille=(clip * 1000 + span // 2) // span)
