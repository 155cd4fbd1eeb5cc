"""numba twins of the classifier's integer arithmetic (imports numba: loaded only for the
compiled kernels, :mod:`ecu.classifier.kernels_compiled`).

Each function repeats, in the same order, the integers of its pure reference:

- :func:`fir_push`: :meth:`ecu.classifier.psd_q.FirDecimatorQ.push` on a doubled ring buffer;
- :func:`taper_q31` and :func:`power_mantissas`: :func:`ecu.classifier.psd_q.segment_power_q`
  before and after the CMSIS-DSP FFT (which stays the library's own call);
- :func:`welch_log2`: :func:`ecu.classifier.psd_q.welch_log2_q16` with
  :func:`ecu.fixed_point.log2_q16_array`;
- :func:`fit_iso`: :func:`ecu.classifier.fit_q.fit_iso_q`.

Why int64 is enough. Where the reference computes in numpy int64 (FIR dot products are
Python ints but ``< 2^38``: ``|h| <= 2^15``, ``|a| <= 2^15``, at most 2^8 taps; taper, BFP
shift, power, mantissas, Welch sums, log2), these functions do the same int64 operations, so
they agree by construction and the bounds of the module docstrings of
:mod:`ecu.classifier.psd_q` apply. The fit's scalar steps are Python ints in the reference;
:func:`fit_iso` proves its own range at run time: it returns status 2 ("not proven") when
``|Sdy| >= 2^50`` (then ``Sdy << 12`` could leave int64), ``|A| >= 2^40`` (then
``A * (x_c - xbar)`` could) or ``|A W| > 2^22`` (then ``85850 (A W)^2`` could), and the
caller runs the pure fit for that call. Below those bounds: ``A (x_c - xbar) < 2^40 * 2^17``,
``(A + 2) W < 2^41 * 2^20``, ``85850 (A W)^2 < 2^17 * 2^44``, ``101 e^2 < 2^7 * 2^44``,
``cost * (log10 2)^2_q16 < 2^46 * 2^13``, ``log2 Gd * log10(2)_q30 < 2^31 * 2^29``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ecu.classifier.fit_q import _COST_Q32_MAX, _OFFSET_Q16_MAX, GRID_SPREAD
from ecu.classifier.psd_q import DEC_FRAC_BITS
from ecu.classifier.types import COST_GRID_POINTS, N_LEVELS
from ecu.fixed_point import LOG2_TABLE_Q16
from ecu.fixed_point_nb import U32_MAX, bit_length, div, rshift_round, sat32

#: :func:`fir_push`'s "no output this call"; a FIR output is an int32
NO_OUTPUT = -(1 << 63)
_LOG2_T = np.array(LOG2_TABLE_Q16, dtype=np.int64)
_FIR_SHIFT = 15 - DEC_FRAC_BITS
# the fit's constants (ecu.classifier.fit_q, ecu.classifier.types)
_N_LEVELS, _GRID_POINTS, _GRID_SPREAD = N_LEVELS, COST_GRID_POINTS, GRID_SPREAD
#: fit status codes
FIT_NONE, FIT_OK, FIT_UNPROVEN = 0, 1, 2
#: layout of :func:`fit_iso`'s result array
FIT_WORDS = 4 + 2 * _N_LEVELS


@njit(cache=True, nogil=True)
def fir_push(line, st, h_rev, a_raw):
    """One input of the decimator: ``line`` holds the delay line twice (``2 L`` int64),
    ``st = [inputs so far, decimation]``; returns the output or :data:`NO_OUTPUT`."""
    n = h_rev.shape[0]
    c = st[0]
    pos = c % n
    line[pos] = a_raw
    line[pos + n] = a_raw
    c += 1
    st[0] = c
    if c % st[1] != 0 or c < n:
        return NO_OUTPUT
    acc = np.int64(0)
    base = pos + 1  # the oldest sample of the window line[base:base + n]
    for i in range(n):
        acc += h_rev[i] * line[base + i]
    return sat32(rshift_round(acc, _FIR_SHIFT))


@njit(cache=True, nogil=True)
def taper_q31(seg, hann, x31):
    """Taper and block floating point into ``x31`` (int32); returns the shift ``s`` and
    whether the segment has any power (all zero: False, ``x31`` untouched)."""
    n = seg.shape[0]
    x = seg * hann
    peak = np.int64(0)
    for i in range(n):
        v = x[i] if x[i] >= 0 else -x[i]
        if v > peak:
            peak = v
    if peak == 0:
        return 0, False
    s = 30 - (bit_length(peak) - 1)
    for i in range(n):
        if s >= 0:
            v = x[i] << s
        else:
            v = (x[i] + (np.int64(1) << (-s - 1))) >> (-s)
        x31[i] = sat32(v)
    return s, True


@njit(cache=True, nogil=True)
def power_mantissas(spec, bin_lo, bin_hi, out):
    """Power of bins ``bin_lo..bin_hi`` of the interleaved int32 spectrum as uint32 mantissas
    into ``out``; returns the mantissa shift ``r``."""
    nb = bin_hi - bin_lo + 1
    pmax = np.int64(0)
    for j in range(nb):
        re = np.int64(spec[2 * (bin_lo + j)])
        im = np.int64(spec[2 * (bin_lo + j) + 1])
        p = re * re + im * im
        out[j] = p
        if j == 0 or p > pmax:
            pmax = p
    r = bit_length(pmax) - 32 if pmax > 0 else 0
    if r < 0:
        r = 0
    for j in range(nb):
        p = out[j]
        if r > 0:
            p = (p + (np.int64(1) << (r - 1))) >> r
        out[j] = p if p < U32_MAX else U32_MAX
    return r


@njit(cache=True, nogil=True)
def _log2_q16(x):
    """:func:`ecu.fixed_point.log2_q16` for ``0 < x < 2^63`` (the table's interpolation)."""
    e = bit_length(x) - 1
    if e <= 30:
        u = x << (30 - e)
    else:
        u = x >> (e - 30)
    idx = (u >> 24) & 63
    rem = u & 0xFFFFFF
    t0 = _LOG2_T[idx]
    return (e << 16) + t0 + (((_LOG2_T[idx + 1] - t0) * rem + (1 << 23)) >> 24)


@njit(cache=True, nogil=True)
def welch_log2(ring, ring_exp, slots, a, z, add_q16, out):
    """The Welch log2 PSD of the ``slots`` of ``ring`` over bins ``a:z`` into ``out`` plus
    ``add_q16`` (the band constant and the bias correction); False if a bin has no power."""
    k = slots.shape[0]
    emax = ring_exp[slots[0]]
    for i in range(1, k):
        if ring_exp[slots[i]] > emax:
            emax = ring_exp[slots[i]]
    base = (emax << 16) - _log2_q16(np.int64(k)) + add_q16
    for j in range(z - a):
        acc = np.int64(0)
        for i in range(k):
            m = ring[slots[i], a + j]
            sh = emax - ring_exp[slots[i]]
            if sh == 0:
                acc += m
            elif sh < 63:
                acc += (m + (np.int64(1) << (sh - 1))) >> sh
        if acc <= 0:
            return False
        out[j] = _log2_q16(acc) + base
    return True


@njit(cache=True, nogil=True)
def fit_iso(u, lpsd, h_row, a, log2_speed, log2_rate_over_n, log2_gd_a, log2_n0, log10_2_q30,
            log10_2_sq_q16, out):
    """:func:`ecu.classifier.fit_q.fit_iso_q` of ``y = lpsd - h_row[a:a + len(u)]``.

    Returns a status (:data:`FIT_NONE`, :data:`FIT_OK`, :data:`FIT_UNPROVEN`); with FIT_OK
    ``out`` holds ``slope, log2_gd, level, log_gd_q10, costs_q32[8], costs_q6[8]``.
    """
    m = u.shape[0]
    if m < 2:
        return FIT_NONE
    su = np.int64(0)
    sy = np.int64(0)
    for i in range(m):
        su += u[i]
        sy += lpsd[i] - h_row[a + i]
    u_mean = div(su, m, True)
    y_mean = div(sy, m, True)
    sdd = np.int64(0)
    sdy = np.int64(0)
    for i in range(m):
        du = u[i] - u_mean
        dy = lpsd[i] - h_row[a + i] - y_mean
        if dy < -(1 << 23):
            dy = -(1 << 23)
        elif dy > (1 << 23) - 1:
            dy = (1 << 23) - 1
        sdd += du * du
        sdy += du * dy
    if sdd <= 0:
        return FIT_NONE
    if sdy >= (np.int64(1) << 50) or sdy <= -(np.int64(1) << 50):
        return FIT_UNPROVEN
    slope = div(sdy << 12, sdd, True)
    if slope >= (np.int64(1) << 40) or slope <= -(np.int64(1) << 40):
        return FIT_UNPROVEN
    u_lo = u[0]
    u_hi = u[m - 1]
    cx = log2_rate_over_n - log2_speed
    xcmx = rshift_round(u_lo + u_hi - 2 * u_mean, 1)
    x_c = ((u_lo + u_hi) << 3) + cx
    c = y_mean + log2_speed + rshift_round(slope * xcmx, 12) + 2 * x_c
    gd = sat32(c - 2 * log2_n0)
    w = (u_hi - u_lo) << 4
    aw = sat32(rshift_round((slope + (2 << 16)) * w, 16))
    if aw > (1 << 22) or aw < -(1 << 22):
        return FIT_UNPROVEN
    slope_term = div(_GRID_SPREAD * aw * aw, 10000, False)
    level = 0
    for k in range(_N_LEVELS):
        e = gd - log2_gd_a - ((2 * k) << 16)
        if e < -_OFFSET_Q16_MAX:
            e = -_OFFSET_Q16_MAX
        elif e > _OFFSET_Q16_MAX:
            e = _OFFSET_Q16_MAX
        cost = _GRID_POINTS * e * e + slope_term
        if cost > _COST_Q32_MAX:
            cost = _COST_Q32_MAX
        out[4 + k] = cost
        if cost < out[4 + level]:
            level = k
        q6 = rshift_round(cost * log10_2_sq_q16, 42)
        out[4 + _N_LEVELS + k] = q6 if q6 < 65535 else 65535
    q10 = rshift_round(gd * log10_2_q30, 36)
    if q10 > 32767:
        q10 = 32767
    elif q10 < -32768:
        q10 = -32768
    out[0] = slope
    out[1] = gd
    out[2] = level
    out[3] = q10
    return FIT_OK
