"""Window bookkeeping shared by the integer and float road classifiers.

The two classifiers differ only in their numeric kernels (FIR, spectrum, fit); the cycle
driver, the halt rule and the invalid output are the same state machine and live here
once, so a fix reaches both and the back-to-back tests compare kernels, not two copies of
the bookkeeping. Integers only (this module is scanned as part of the integer path).

A subclass provides ``config``, ``_band``, ``_pending``, ``_halted``, ``_stall``,
``_confirm``, ``_deferred``, ``hop_ran``, ``hold``, ``_intake(acc, speed, defer)``,
``_run_hop(seg, speed, held, clip)``, ``_drop_filter()`` and the class attribute
``_OUTPUT`` (the output type).
"""

from __future__ import annotations

from ecu.classifier.types import ERROR_Q6_NONE, LEVEL_UNKNOWN, LOG_GD_Q10_NONE, ClassifierOutput


class ClassifierWindowMixin:
    """Cycle driver, halt and invalid output of a road classifier (see the module docstring)."""

    _OUTPUT: type = ClassifierOutput

    def push_sample(self, acc_raw: int | None, speed_uq8_8: int | None,
                    defer_hop: bool = False) -> ClassifierOutput | None:
        """Feed one control cycle; a :class:`ClassifierOutput` when a hop completes, else None.

        With ``defer_hop`` a hop that completes in this cycle (segment spectrum, Welch
        average, fits) is postponed to the start of the next call, which returns its output
        (a halt in that same call wins: its output is returned, the window restarts anyway).
        A caller running two classifiers staggers them so at most one hop runs per cycle
        (bounded work; ``hop_ran`` tells whether one ran in this call). The segment buffer
        is intact for one cycle since the next decimated sample comes D >= 2 cycles later.
        At most one hop runs per call whatever the flags.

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
            seg, seg_speed, held, clip = self._deferred
            self._deferred = None
            self.hop_ran = True
            done = self._run_hop(seg, seg_speed, held, clip)
        out = self._intake(acc_raw, speed_uq8_8, defer_hop or self.hop_ran)
        return out if out is not None else done

    def _reset_window_counts(self) -> None:
        """Empty the segment buffer, the half-segment sums and the ring of segment spectra."""
        self._seg = []
        self._half_speed_sum = 0
        self._half_speed_prev = 0
        self._half_count = 0
        self._half_held = self._half_held_prev = 0
        self._half_clip = self._half_clip_prev = 0
        self._ring_count = 0
        self._ring_next = 0

    def _halt(self, bits: int) -> ClassifierOutput | None:
        """Stop the pipeline (bad input): level unknown; output now, then every stall_cycles."""
        self._pending |= bits
        first = not self._halted
        self._halted = True
        self._band = -1
        self._drop_filter()
        self.hold.reset()
        self._confirm = (LEVEL_UNKNOWN, LEVEL_UNKNOWN, 0)
        self._stall = self._stall + 1 if not first else 0
        if first or self._stall >= self.config.stall_cycles:
            self._stall = 0
            return self._invalid_output(LEVEL_UNKNOWN)
        return None

    def _invalid_output(self, level: int, n_segments: int = 0) -> ClassifierOutput:
        bits = self._pending
        self._pending = 0
        return self._OUTPUT(level=level, error_q6=ERROR_Q6_NONE, log_gd_q10=LOG_GD_Q10_NONE,
                            first_pass_level=LEVEL_UNKNOWN, sensor=self.config.sensor_code,
                            valid=False, fault_bits=bits, n_segments=n_segments, band=self._band)
