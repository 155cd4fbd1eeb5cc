"""The compiled integer kernels of the road classifier: :class:`ecu.classifier.kernels_q.IntegerKernels`
with its per-sample FIR and its per-hop arithmetic in numba (:mod:`ecu.classifier.kernels_nb`),
bit for bit the same integers (tests/b2b/test_classifier_compiled_b2b.py).

A third implementation of :class:`ecu.classifier.kernel.ClassifierKernels`, built only for
the compiled kernels (:mod:`ecu.kernels`; it imports numba). It keeps the integer set's ROM,
ring and CMSIS-DSP FFT (the FFT stays the library's call between two compiled ones), its
number formats and its output types; it replaces:

- the decimator (:class:`FirDecimatorCompiled`: one compiled call per input sample);
- :meth:`store_spectrum`: taper and block floating point, FFT, power mantissas;
- :meth:`window`: the Welch average in log2 with its constants;
- :meth:`fit`: the line and the ISO costs (the pure fit for a call whose range the compiled
  one cannot prove, see :func:`ecu.classifier.kernels_nb.fit_iso`).

Construction compiles (or loads from numba's cache) every function and runs it once on
scratch data, so no compile lands inside a cycle.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ecu.classifier import kernels_nb as nb
from ecu.classifier.config import SPEED_SIGNAL, Band, ClassifierConfig
from ecu.classifier.fit_q import FitQ
from ecu.classifier.kernels_q import IntegerKernels, WindowQ
from ecu.classifier.tables import TransferTables
from ecu.fixed_point import log2_q16

_NO_OUTPUT = nb.NO_OUTPUT
_N = 8  # levels


class FirDecimatorCompiled:
    """:class:`ecu.classifier.psd_q.FirDecimatorQ` with its state in int64 arrays and one
    compiled call per input (:func:`ecu.classifier.kernels_nb.fir_push`)."""

    __slots__ = ("decimation", "_h", "_line", "_st", "_push")

    def __init__(self, h_q15: tuple[int, ...], decimation: int) -> None:
        self._h = np.array(tuple(reversed(h_q15)), dtype=np.int64)
        self.decimation = decimation
        self._line = np.zeros(2 * len(h_q15), dtype=np.int64)
        self._st = np.array([0, decimation], dtype=np.int64)
        self._push = nb.fir_push

    def push(self, a_raw: int) -> int | None:
        """Feed one raw int16 sample; the decimated output or None (as FirDecimatorQ.push)."""
        y = self._push(self._line, self._st, self._h, a_raw)
        return None if y == _NO_OUTPUT else y

    @property
    def taps(self) -> int:
        """Number of FIR taps."""
        return len(self._h)


class CompiledIntegerKernels(IntegerKernels):
    """:class:`IntegerKernels` with compiled arithmetic (module docstring); same parameters.

    Its :attr:`name` stays ``"q"``: the name says which arithmetic (the integer ECU's, its
    output type and its fusion), not how it is computed.
    """

    def __init__(self, config: ClassifierConfig, tables: TransferTables) -> None:
        super().__init__(config, tables)
        self._x31 = np.zeros(config.fft_len, dtype=np.int32)
        self._fit_out = np.zeros(nb.FIT_WORDS, dtype=np.int64)
        self._exp_arr = np.zeros(config.k_max, dtype=np.int64)
        self._warm_up(config)

    def _warm_up(self, config: ClassifierConfig) -> None:
        """Every compiled function once on scratch data (compile or cache load, not in a cycle)."""
        d = next(iter(self._rom.fir_q15))
        dec = FirDecimatorCompiled(self._rom.fir_q15[d], d)
        for _ in range(dec.taps + d):
            dec.push(1)
        seg = np.ones(config.fft_len, dtype=np.int64)
        s, nz = nb.taper_q31(seg, self._hann, np.zeros_like(self._x31))
        row = np.zeros(self._ring.shape[1], dtype=np.int64)
        nb.power_mantissas(self._fft(self._x31), self._bin0, self._bin1, row)
        ring = np.ones((1, row.size), dtype=np.int64)
        out = np.zeros(row.size, dtype=np.int64)
        nb.welch_log2(ring, np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), 0, row.size, 0, out)
        nb.fit_iso(self._u_q12, out, self._h_q16[0][0], 0, 0, 0, 0, 0, 0, 0, np.zeros_like(self._fit_out))

    def decimator(self, decimation: int) -> FirDecimatorCompiled:
        """A fresh compiled FIR decimator (the ROM's Q15 taps)."""
        return FirDecimatorCompiled(self._rom.fir_q15[decimation], decimation)

    def store_spectrum(self, slot: int, segment: Sequence[int], band: Band) -> None:
        """As :meth:`IntegerKernels.store_spectrum` (half segments included)."""
        seg = np.array(segment, dtype=np.int64)
        half = seg.size == self._pad.size
        if half:
            seg = np.concatenate([seg, self._pad])
        x31 = self._x31
        s, nonzero = nb.taper_q31(seg, self._hann_half if half else self._hann, x31)
        row = self._ring[slot]
        if not nonzero:
            row[:] = 0
            self._ring_exp[slot] = int(half)
            return
        r = nb.power_mantissas(self._fft(x31), self._bin0, self._bin1, row)
        self._ring_exp[slot] = r - 2 * s + int(half)

    def window(self, slots: list[int], band: Band, a: int, z: int, v_raw: int) -> WindowQ | None:
        """As :meth:`IntegerKernels.window`: the Welch log2 PSD, bias corrected, or None."""
        k = len(slots)
        exps = self._exp_arr
        exps[:] = self._ring_exp
        lpsd = np.empty(z - a, dtype=np.int64)
        add = self._rom.psd_const_q16[band.index] + self._rom.bias_q16[k]
        if not nb.welch_log2(self._ring, exps, np.array(slots, dtype=np.int64), a, z, add, lpsd):
            return None
        return WindowQ(band=band.index, a=a, z=z, log2_psd_q16=lpsd, u_q12=self._u_q12[a:z],
                       log2_speed_q16=log2_q16(v_raw) - (SPEED_SIGNAL.frac_bits << 16), v_raw=v_raw, n_segments=k)

    def fit(self, w: WindowQ, level: int) -> FitQ | None:
        """As :meth:`IntegerKernels.fit`; the pure fit where the compiled one is not proven."""
        rom = self._rom
        out = self._fit_out
        status = nb.fit_iso(w.u_q12, w.log2_psd_q16, self._h_q16[w.band][level], w.a, w.log2_speed_q16,
                            rom.log2_rate_over_n_q16[w.band], rom.log2_gd_a_q16, rom.log2_n0_q16,
                            rom.log10_2_q30, rom.log10_2_sq_q16, out)
        if status == nb.FIT_NONE:
            return None
        if status == nb.FIT_UNPROVEN:
            return super().fit(w, level)
        r = out.tolist()
        return FitQ(slope_q16=r[0], log2_gd_q16=r[1], costs_q32=tuple(r[4:4 + _N]),
                    costs_q6=tuple(r[4 + _N:4 + 2 * _N]), level=r[2], log_gd_q10=r[3])

