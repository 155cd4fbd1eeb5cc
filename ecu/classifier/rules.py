"""The integer decision rules of the road classifier, shared by both kernel sets.

Band selection with hysteresis, the number of Welch segments per window, the fit-band bin
limits and the confirmation rule are pure integer functions of the configuration and raw
speeds: the pipeline (:mod:`ecu.classifier.pipeline`) calls them whichever kernels it runs,
so back-to-back tests compare numerics and not two readings of a rule. Integers only (a test
scans this module).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ecu.classifier.config import SPEED_SIGNAL, Band, ClassifierConfig
from ecu.classifier.types import LEVEL_UNKNOWN

if TYPE_CHECKING:
    from ecu.classifier.kernel import Fit

def select_band(bands: tuple[Band, ...], current: int, speed_raw: int, hyst_raw: int) -> int:
    """Band index for ``speed_raw`` given the current band (-1: none yet), with hysteresis.

    Integer comparisons only. The current band is kept while the speed stays within its
    edges widened by ``hyst_raw``; otherwise the band whose nominal edges contain the speed
    is taken (the first band also takes everything below it, the last everything above).
    """
    if 0 <= current < len(bands):
        b = bands[current]
        if b.lo_raw - hyst_raw <= speed_raw < b.hi_raw + hyst_raw:
            return current
    for b in bands:
        if speed_raw < b.hi_raw:
            return b.index
    return bands[-1].index


def segments_for_window(cfg: ClassifierConfig, band: Band, speed_raw: int) -> int:
    """Welch segments (50 % overlap) that cover ``window_m`` at ``speed_raw``, clipped.

    K segments cover ``(K + 1) * L_seg / 2`` metres with ``L_seg = N * D * v / 500``, so
    ``K = floor(2 * window / L_seg) - 1 = floor(1000 * W * 256 / (N * D * v_raw)) - 1``
    (integer division), clipped to ``[k_min, k_max]``.
    """
    if speed_raw <= 0:
        return cfg.k_max
    k = (1000 * cfg.window_m * (1 << SPEED_SIGNAL.frac_bits)) // (cfg.fft_len * band.decimation * speed_raw) - 1
    return max(cfg.k_min, min(cfg.k_max, k))


def fit_bins(cfg: ClassifierConfig, band: Band, speed_raw: int) -> tuple[int, int]:
    """First and last FFT bin of the fit band at ``speed_raw`` (inclusive), integers only.

    Bin j is at ``n_j = j * 500 / (N * D * v)`` cycles/m. Low end: ``max(fit_min_bin,
    ceil(n_min * N * D * v / 500))``; high end: ``min(floor(n_max * N * D * v / 500),
    Nyquist fraction, band.bin_hi)``. n in milli-cycles/m, v in uq8_8.
    """
    den = 500 * 1000 * (1 << SPEED_SIGNAL.frac_bits)
    num = cfg.fft_len * band.decimation * speed_raw
    lo = -((-cfg.fit_n_min_mcpm * num) // den)  # ceil
    hi = (cfg.fit_n_max_mcpm * num) // den
    nyq_bin = cfg.fft_len // 2 * cfg.fit_nyquist_fraction_pct // 100
    return max(cfg.fit_min_bin, lo), min(hi, nyq_bin, band.bin_hi)


#: Confirmation state with no level confirmed and no candidate: (level, candidate, wins by
#: the margin in a row, wins in a row).
NO_CONFIRM = (LEVEL_UNKNOWN, LEVEL_UNKNOWN, 0, 0)


def confirm_level(state: tuple[int, int, int, int], raw_level: int, cost_gain_q6: int | float,
                  margin_q6: int, hops: int, hops_weak: int) -> tuple[int, int, int, int]:
    """Confirmation rule against chattering; returns the new ``(level, candidate, strong, weak)``.

    ``state`` is (confirmed level or LEVEL_UNKNOWN, candidate or LEVEL_UNKNOWN, the
    candidate's wins in a row by at least ``margin_q6``, its wins in a row by any margin).
    With no confirmed level the first valid estimate is taken at once. Otherwise a level
    different from the confirmed one is the candidate while it keeps winning the argmin
    (``cost_gain_q6 = cost[confirmed] - cost[raw]`` >= 0, both LSB 2^-6); it replaces the
    confirmed level after ``hops`` wins in a row by at least the margin (a clear change:
    the estimate lies about ``margin`` beyond the class boundary), or after ``hops_weak``
    wins in a row by any margin (persistence: a road just inside a class, whose estimate
    seldom clears the margin). A win below the margin restarts only the first count; a hop
    that the confirmed level wins, or another candidate, restarts both
    (docs/model.md#confirmation).
    """
    level, cand, strong, weak = state
    if level == LEVEL_UNKNOWN:
        return raw_level, LEVEL_UNKNOWN, 0, 0
    if raw_level == level:
        return level, LEVEL_UNKNOWN, 0, 0
    if raw_level != cand:
        strong = weak = 0
    weak += 1
    strong = strong + 1 if cost_gain_q6 >= margin_q6 else 0
    if strong >= hops or weak >= hops_weak:
        return raw_level, LEVEL_UNKNOWN, 0, 0
    return level, raw_level, strong, weak


def confirm_fit(state: tuple[int, int, int, int], fit: Fit, margin_q6: int, hops: int,
                hops_weak: int) -> tuple[int, int, int, int]:
    """:func:`confirm_level` for an estimate: its level, and its cost gain over the confirmed level."""
    cur = state[0]
    gain = fit.cost_gain_q6(cur) if cur != LEVEL_UNKNOWN else 0
    return confirm_level(state, fit.level, gain, margin_q6, hops, hops_weak)
