"""The road classifier's control flow, written once over a kernel set (docs/model.md#classifier).

Per 2 ms cycle, :meth:`ClassifierPipeline.push_sample` takes the configured sensor's raw
acceleration integer and the latest raw speed (uq8_8) and, when a hop completes, returns a
:class:`ecu.classifier.types.ClassifierOutput`. What runs, and when:

1. input checks and the gap hold (:class:`ecu.classifier.gaps.SampleHold`): a missing
   sample (None) is replaced by the last valid one for up to ``hold_max_cycles``
   consecutive cycles and counted per half segment; a window with more than
   ``held_max_pct`` held input cycles is flagged (FAULT_HELD). A sample at the int16 rails
   (saturated sensor) is used, counted and flagged (FAULT_ACC_CLIPPED).
2. speed band with hysteresis (:func:`ecu.classifier.rules.select_band`); its decimation D
   sets the classifier rate 500/D Hz. A change of D restarts the window (segments of two
   rates cannot be averaged); the confirmed level is kept meanwhile.
3. anti-alias FIR + decimation (the kernel set's decimator).
4. every ``N/2`` decimated samples (50 % overlap) the spectrum of the last N samples goes
   into a ring of ``k_max`` segment spectra with its mean speed and held/clipped counts, so
   the work per hop is bounded and nothing is transformed twice. With ``defer_hop`` the
   segment spectrum and the evaluation wait one cycle (the segment buffer is intact that
   long: the next decimated sample comes D >= 2 cycles later).
5. the hop's window: the newest K segments, K covering ``window_m`` of road at the current
   speed (:func:`ecu.classifier.rules.segments_for_window`); fit bins by speed
   (:func:`ecu.classifier.rules.fit_bins`); the kernels' Welch log PSD of the window.
6. first pass with the table of ``first_pass_level``, second pass with the table of the
   first pass's level (the kernels' fit: minus log H, spatial PSD, least-squares line, the
   8 ISO costs); level = argmin.
   Before that, with ``change_detect``, the newest segment alone is fitted (one pass, the
   table of the long window's level) and its deviation from the previous hop's long-window
   estimate goes to the change detector (:class:`ecu.classifier.change.ChangeDetector`);
   when it fires, the window keeps only the newest ``change_keep_segments`` segments
   (:meth:`ClassifierPipeline.forget_segments`) and refills on the new road: windows of
   ``provisional_k_min`` .. ``k_min - 1`` segments give provisional estimates meanwhile.
7. confirmation rule (:func:`ecu.classifier.rules.confirm_level`; a provisional estimate
   needs one hop by the margin).

Bad input never raises: a speed out of range or stale, a gap longer than
``hold_max_cycles`` or an acceleration outside int16 stops the pipeline, sets the level to
unknown and a fault bit; an invalid output is then emitted at once and every
``stall_cycles`` cycles until valid samples return (the window restarts). Integers only in
this module (a test scans it); the kernels hold all arithmetic on samples and spectra.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ecu.classifier.change import ChangeDetector
from ecu.classifier.config import ClassifierConfig, band_plan, kmh_to_raw, spectrum_bins
from ecu.classifier.gaps import SampleHold
from ecu.classifier.kernel import ClassifierKernels, Decimator, Fit
from ecu.classifier.rules import NO_CONFIRM, confirm_fit, fit_bins, segments_for_window, select_band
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
    LOG_GD_Q10_NONE,
    ClassifierOutput,
    WindowDetail,
)
from ecu.fixed_point import INT16_MAX, INT16_MIN, div_round

#: Passes of one evaluation: the table of ``first_pass_level``, then that of its result.
PASSES = 2


def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


class ClassifierPipeline:
    """ISO 8608 road classifier fed one sample per control cycle, over a kernel set.

    Parameters
    ----------
    config : ClassifierConfig
        Pipeline settings (sensor, window, bands, confirmation rule ...).
    kernels : ClassifierKernels
        The arithmetic (:class:`ecu.classifier.kernels_q.IntegerKernels` on the ECU), built
        for ``config``.

    Attributes
    ----------
    hop_ran : bool
        Whether the last :meth:`push_sample` call ran a hop (segment spectrum + evaluation).
    hold : SampleHold
        The gap hold (its counters are diagnostics: held samples, outages).
    detector : ChangeDetector
        The road-change detector (its ``fired`` counter is a diagnostic).
    """

    config: ClassifierConfig
    kernels: ClassifierKernels
    hop_ran: bool
    hold: SampleHold
    detector: ChangeDetector
    # ---- per-cycle state (a C port's struct; see ecu.classifier.budget for its bytes)
    _band: int                          # current speed band, -1 none
    _fir: Decimator | None              # None while halted or before the first band
    _seg: list                          # decimated samples of the current segment (<= N)
    _half_count: int                    # decimated samples in the current half segment
    _half_speed_sum: int                # sum of their speeds (uq8_8)
    _half_speed_prev: int               # the same sum of the previous half segment
    _half_held: int                     # held input cycles of the current half segment ...
    _half_held_prev: int                # ... and of the previous one
    _half_clip: int                     # clipped input cycles, likewise
    _half_clip_prev: int
    _ring_next: int                     # ring slot the next segment spectrum goes to
    _ring_count: int                    # segment spectra in the ring since the window restarted
    _ring_speed: list[int]              # per slot: mean segment speed (uq8_8)
    _ring_held: list[int]               # per slot: held input cycles of the segment
    _ring_clip: list[int]               # per slot: clipped input cycles of the segment
    _ring_len: list[int]                # per slot: decimated samples of the segment (N, or N/2)
    _half_slot: bool                    # the newest slot holds a half segment, replaced by the next one
    _halted: bool                       # stopped by bad input
    _stall: int                         # cycles since the last invalid output while halted
    _pending: int                       # fault bits since the last output
    _confirm: tuple[int, int, int, int]  # confirmation state (level, candidate, strong and weak wins)
    _ref: Fit | None                    # the long window's last estimate (the detector's reference)
    _refill: bool                       # the window refills after a change: provisional estimates
    _changed: bool                      # a change was detected in this hop (the output says so)
    _deferred: tuple[int, int, int, bool] | None  # a postponed hop: (segment speed, held, clipped, half)
    _last: tuple[Any, Fit, int] | None  # last successful evaluation (window, fit, table level)

    def __init__(self, config: ClassifierConfig, kernels: ClassifierKernels) -> None:
        self.config = config
        self.kernels = kernels
        self._bands = band_plan(config)
        self._hyst_raw = kmh_to_raw(config.band_hysteresis_kmh)
        self._speed_lo_raw = kmh_to_raw(config.speed_min_kmh)
        self._speed_hi_raw = kmh_to_raw(config.speed_max_kmh)
        self._n = config.fft_len
        self._hop = config.fft_len // 2
        self._bin0 = spectrum_bins(config)[0]   # ring bin 0 is this FFT bin
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to power-on: no band, empty window, level unknown, no pending faults."""
        k_max = self.config.k_max
        self._band = -1
        self._keep_lo_raw, self._keep_hi_raw = 1, 0  # the speeds that keep the band: none
        self._fir = None
        self._confirm = NO_CONFIRM
        self.detector = ChangeDetector(*self.config.change_cusum_q10)
        self._changed = False
        self._reset_window()
        self._ring_speed = [0] * k_max
        self._ring_held = [0] * k_max
        self._ring_clip = [0] * k_max
        self._ring_len = [0] * k_max
        self.hold = SampleHold(self.config.hold_max_cycles)
        self._halted = False
        self._stall = 0
        self._pending = 0
        self._deferred = None
        self.hop_ran = False
        self._last = None

    def _reset_window(self) -> None:
        """Empty the segment buffer, the half-segment sums and the ring of segment spectra."""
        self._seg = []
        self._half_count = 0
        self._half_speed_sum = 0
        self._half_speed_prev = 0
        self._half_held = self._half_held_prev = 0
        self._half_clip = self._half_clip_prev = 0
        self._ring_next = 0
        self._ring_count = 0
        self._half_slot = False
        self._forget_reference()

    def _forget_reference(self) -> None:
        """No reference for the detector; provisional estimates until ``k_min`` segments
        (after power-on, a new decimation or a detected change alike: the confirmed level,
        if any, is kept, and a short window on the current road beats a long one on the old)."""
        self.detector.reset()
        self._ref = None
        self._refill = True

    def forget_segments(self, keep: int) -> None:
        """Keep only the newest ``keep`` segment spectra in the window (a road change).

        The window is re-estimated on them and the segments that follow; the confirmed
        level stays, and until the window holds ``k_min`` segments again its estimates are
        provisional. The fused classifier calls this on the body when the axle detects a
        change.
        """
        self._ring_count = min(self._ring_count, keep)
        self._half_slot = self._half_slot and self._ring_count > 0
        self._forget_reference()

    @property
    def hop_pending(self) -> bool:
        """Whether a deferred hop waits for the next :meth:`push_sample` call."""
        return self._deferred is not None

    def last_window(self) -> WindowDetail | None:
        """The last successful evaluation's per-bin road PSD, line, table level and costs.

        Read-only debug/study view (paper Figures 11-14), made by the kernels only when
        asked, so the ECU path pays nothing for it; None before the first estimate since
        :meth:`reset`. It is kept across later invalid outputs (a stall, a filling window),
        so compare ``n_segments``/the output's ``valid`` when it matters.
        """
        if self._last is None:
            return None
        return self.kernels.window_detail(*self._last)

    # ----------------------------------------------------------------- per cycle
    def push_sample(self, acc_raw: int | None, speed_uq8_8: int | None,
                    defer_hop: bool = False) -> ClassifierOutput | None:
        """Feed one control cycle; a :class:`ClassifierOutput` when a hop completes, else None.

        With ``defer_hop`` a hop that completes in this cycle (segment spectrum, Welch
        average, fits) is postponed to the start of the next call, which returns its output
        (a halt in that same call wins: its output is returned, the window restarts anyway).
        A caller running two classifiers staggers them so at most one hop runs per cycle
        (bounded work; ``hop_ran`` tells whether one ran in this call). At most one hop runs
        per call whatever the flags.

        Parameters
        ----------
        acc_raw : int or None
            Raw acceleration of the configured sensor (int16; axle LSB 2^-6 (Q9.6), body
            2^-10 (Q5.10) m/s^2). None = no valid sample this cycle (frame missing, late or
            failed its checks): the last valid sample is held for up to ``hold_max_cycles``
            consecutive cycles, then the window restarts.
        speed_uq8_8 : int or None
            Latest vehicle speed, LSB 2^-8 m/s; None = speed stale.
        """
        self.hop_ran = False
        done = None
        if self._deferred is not None:
            seg_speed, held, clip, half = self._deferred
            self._deferred = None
            self.hop_ran = True
            done = self._run_hop(seg_speed, held, clip, half)
        out = self._intake(acc_raw, speed_uq8_8, defer_hop or self.hop_ran)
        return out if out is not None else done

    def _intake(self, acc_raw: int | None, speed_uq8_8: int | None, defer: bool) -> ClassifierOutput | None:
        """One cycle's input checks, gap hold, band, FIR; a hop when a half segment completes."""
        if speed_uq8_8 is None:
            return self._halt(FAULT_STALE)
        # type(v) is int: the common case, without _is_int's call (a bool is not of type int)
        if not (type(speed_uq8_8) is int or _is_int(speed_uq8_8)) or not self._speed_lo_raw <= speed_uq8_8 <= self._speed_hi_raw:
            return self._halt(FAULT_SPEED_RANGE)
        if acc_raw is None:
            acc_raw = self.hold.repeat()
            if acc_raw is None:
                return self._halt(FAULT_STALE)
            self._half_held += 1
        else:
            if not (type(acc_raw) is int or _is_int(acc_raw)) or not INT16_MIN <= acc_raw <= INT16_MAX:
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
        if not self._keep_lo_raw <= speed < self._keep_hi_raw:
            # outside the current band's edges widened by the hysteresis: select_band's own
            # first test, kept here so the common cycle (the band kept) needs no call
            band = select_band(self._bands, self._band, speed, self._hyst_raw)
            if band != self._band:
                decimation = self._bands[band].decimation
                if self._fir is None or decimation != self._fir.decimation:
                    self._fir = self.kernels.decimator(decimation)
                    self._reset_window()
                self._band = band
                b = self._bands[band]
                self._keep_lo_raw, self._keep_hi_raw = b.lo_raw - self._hyst_raw, b.hi_raw + self._hyst_raw
        y = self._fir.push(acc_raw)
        if y is None:
            return None
        self._seg.append(y)
        self._half_speed_sum += speed
        self._half_count += 1
        if self._half_count < self._hop:
            return None
        return self._half_segment_done(defer)

    def _half_segment_done(self, defer: bool) -> ClassifierOutput | None:
        """Close a half segment; a hop (now or deferred) when it completes a segment."""
        self._half_count = 0
        prev, self._half_speed_prev = self._half_speed_prev, self._half_speed_sum
        self._half_speed_sum = 0
        # held / clipped input cycles per half segment; a segment counts its two halves
        held, self._half_held_prev = self._half_held_prev + self._half_held, self._half_held
        clip, self._half_clip_prev = self._half_clip_prev + self._half_clip, self._half_clip
        self._half_held = self._half_clip = 0
        # after a restart, the first half segment alone already gives a spectrum (half-length
        # taper, zero padded) when the window may give provisional estimates
        half = (len(self._seg) == self._hop and self._ring_count == 0 and self._refill
                and self.config.restart_half_segment)
        if len(self._seg) < self._n and not half:
            return None
        seg_speed = div_round(prev + self._half_speed_prev, self._n) if not half else \
            div_round(self._half_speed_prev, self._hop)
        if defer:
            self._deferred = (seg_speed, held, clip, half)
            return None
        self.hop_ran = True
        return self._run_hop(seg_speed, held, clip, half)

    # ----------------------------------------------------------------- per hop
    def _run_hop(self, seg_speed: int, held: int, clip: int, half: bool = False) -> ClassifierOutput:
        """Segment spectrum into the ring (then drop the segment's older half), evaluate.

        ``half``: the first half segment after a restart. Its samples stay in the segment
        buffer (they are the next segment's older half), and its slot is the one the next
        segment overwrites: the half segment serves one provisional estimate and is then
        replaced by the full segment that contains it, so the windows that follow are those
        of full segments only.
        """
        i = self._ring_next
        self.kernels.store_spectrum(i, self._seg, self._bands[self._band])
        self._ring_speed[i] = seg_speed
        self._ring_held[i] = held
        self._ring_clip[i] = clip
        self._ring_len[i] = self._hop if half else self._n
        if half:
            self._ring_count = 1
        else:
            del self._seg[:self._hop]
            self._ring_count = min(self._ring_count + (0 if self._half_slot else 1), self.config.k_max)
        self._half_slot = half
        self._ring_next = (i + (0 if half else 1)) % self.config.k_max
        return self._evaluate(i)

    def _evaluate(self, newest: int) -> ClassifierOutput:
        cfg = self.config
        band = self._bands[self._band]
        self._changed = cfg.change_detect and self._detect(band, newest)
        k = min(self._ring_count, segments_for_window(cfg, band, self._ring_speed[newest]))
        provisional = k < cfg.k_min
        if k < (cfg.provisional_k_min if self._refill else cfg.k_min):
            self._pending |= FAULT_FILLING
            return self._invalid_output(self._confirm[0], n_segments=k)
        slots = [(newest - i) % cfg.k_max for i in range(k)]
        speeds = [self._ring_speed[i] for i in slots]
        v_raw = div_round(sum(speeds), k)
        if (max(speeds) - min(speeds)) * 100 > cfg.speed_unsteady_pct * v_raw:
            self._pending |= FAULT_SPEED_UNSTEADY
        span = sum(self._ring_len[i] for i in slots) * band.decimation
        held = sum(self._ring_held[i] for i in slots)
        clip = sum(self._ring_clip[i] for i in slots)
        if held * 100 > cfg.held_max_pct * span:
            self._pending |= FAULT_HELD
        j_lo, j_hi = fit_bins(cfg, band, v_raw)
        if j_hi - j_lo + 1 < cfg.fit_min_bins:
            return self._fit_failed(k)
        window = self.kernels.window(slots, band, j_lo - self._bin0, j_hi - self._bin0 + 1, v_raw)
        if window is None:
            return self._fit_failed(k)
        fits = []
        level = cfg.first_pass_level
        for _ in range(PASSES):
            table_level = level
            fit = self.kernels.fit(window, level)
            if fit is None:
                return self._fit_failed(k)
            fits.append(fit)
            level = fit.level
        first, second = fits
        self._last = (window, second, table_level)
        if not provisional:
            self._refill = False
        if k >= cfg.change_arm_segments:
            self._ref = second
        self._confirm = confirm_fit(self._confirm, second, cfg.confirm_margin_q6,
                                    1 if provisional else cfg.confirm_hops, cfg.confirm_hops_weak)
        bits = self._pending
        self._pending = 0
        return self.kernels.output_type(
            level=self._confirm[0], error_q6=second.error_q6, log_gd_q10=second.log_gd_q10,
            first_pass_level=first.level, sensor=cfg.sensor_code, valid=True, fault_bits=bits,
            raw_level=second.level, n_segments=k, band=band.index, road_change=self._take_changed(),
            provisional=provisional,
            held_permille=(held * 1000 + span // 2) // span,
            clipped_permille=(clip * 1000 + span // 2) // span, **second.output_extras())

    def _detect(self, band: Any, newest: int) -> bool:
        """The newest segment alone against the long window's reference: True on a change.

        One pass over the segment's own fit bins with the table of the reference's level;
        nothing happens without a reference (a window of ``change_arm_segments`` since the
        last restart) or when the segment gives no fit. On a change the window keeps the
        newest ``change_keep_segments`` segments.
        """
        cfg = self.config
        ref = self._ref
        if ref is None:
            return False
        v_raw = self._ring_speed[newest]
        j_lo, j_hi = fit_bins(cfg, band, v_raw)
        if j_hi - j_lo + 1 < cfg.fit_min_bins:
            return False
        seg = self.kernels.window([newest], band, j_lo - self._bin0, j_hi - self._bin0 + 1, v_raw)
        fit = self.kernels.fit(seg, ref.level) if seg is not None else None
        if fit is None or not self.detector.step(fit.log_gd_delta_q10(ref)):
            return False
        self.forget_segments(cfg.change_keep_segments)
        return True

    # ----------------------------------------------------------------- halt, invalid output
    def _fit_failed(self, k: int) -> ClassifierOutput:
        """Too few fit bins, a bin without power or a degenerate fit: no estimate, level unknown."""
        self._pending |= FAULT_FIT
        self._confirm = NO_CONFIRM
        return self._invalid_output(LEVEL_UNKNOWN, n_segments=k)

    def _halt(self, bits: int) -> ClassifierOutput | None:
        """Stop the pipeline (bad input): level unknown; output now, then every stall_cycles."""
        self._pending |= bits
        first = not self._halted
        self._halted = True
        self._band = -1
        self._keep_lo_raw, self._keep_hi_raw = 1, 0
        self._fir = None
        self.hold.reset()
        self._confirm = NO_CONFIRM
        self._stall = self._stall + 1 if not first else 0
        if first or self._stall >= self.config.stall_cycles:
            self._stall = 0
            return self._invalid_output(LEVEL_UNKNOWN)
        return None

    def _invalid_output(self, level: int, n_segments: int = 0) -> ClassifierOutput:
        bits = self._pending
        self._pending = 0
        return self.kernels.output_type(level=level, error_q6=ERROR_Q6_NONE, log_gd_q10=LOG_GD_Q10_NONE,
                                        first_pass_level=LEVEL_UNKNOWN, sensor=self.config.sensor_code,
                                        valid=False, fault_bits=bits, n_segments=n_segments, band=self._band,
                                        road_change=self._take_changed())

    def _take_changed(self) -> bool:
        """Whether a change was detected since the last output (then cleared)."""
        changed, self._changed = self._changed, False
        return changed
