"""Integer least-squares line and ISO 8608 costs (docs/model.md#least-squares), integers only.

The fit works in log2 (a log2-log2 slope equals the log10-log10 slope; offsets convert by
log10(2)). With the fit-band abscissa ``x_j = log2 n_j`` and ordinate
``y_j = log2 G(n_j)``, and ``e_K`` the offset of the best ISO-slope line from class K's
line, the paper's 101-point cost is exactly::

    cost_K = sum_{k=0..100} (A X_k + B - Y_K(X_k))^2
           = (log10 2)^2 * (101 * e_K^2 + 85850 * ((A + 2) * W / 100)^2)

with X_k the 101-point grid over the fit band (width W in log2) and
``85850 = sum_{k=0..100} (k - 50)^2``: the grid is symmetric about its centre, so the
cross term vanishes. The float reference sums the 101 points explicitly; a test holds both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ecu.classifier.types import COST_GRID_POINTS, N_LEVELS
from ecu.fixed_point import UINT16_MAX, div_round, div_trunc, rshift_round, sat_int16, sat_signed, sat_uint16

#: sum_{k=0..100} (k-50)^2 over the cost grid's 101 points.
GRID_SPREAD = 85850
#: Costs above this (Q32, log2 units^2) saturate; 2^46 is > 1024 cost units in log10, so
#: the Q6 output (max 65535 = 1024) saturates before it.
_COST_Q32_MAX = 1 << 46
_OFFSET_Q16_MAX = 64 << 16


@dataclass(frozen=True)
class EstimateQ:
    """An integer estimate of the road: its ISO costs, the level they choose, log10 Gd(n0).

    ``costs_q6``: per level in log10 units, LSB 2^-6, uint16; ``level``: argmin (lowest
    index on ties); ``log_gd_q10``: log10 Gd(n0), LSB 2^-10, int16.
    """

    costs_q6: tuple[int, ...]
    level: int
    log_gd_q10: int

    @property
    def error_q6(self) -> int:
        """Cost of the chosen level, LSB 2^-6, uint16 (the output's ``error_q6``)."""
        return min(UINT16_MAX, self.costs_q6[self.level])

    def cost_gain_q6(self, level: int) -> int:
        """``costs_q6[level] - costs_q6[self.level]``: how much the chosen level beats ``level``."""
        return self.costs_q6[level] - self.costs_q6[self.level]

    def log_gd_delta_q10(self, ref: "EstimateQ") -> int:
        """``log_gd_q10 - ref.log_gd_q10`` (LSB 2^-10 decades): the change detector's deviation."""
        return self.log_gd_q10 - ref.log_gd_q10

    def output_extras(self) -> dict:
        """The integer output has no fields beyond :class:`ClassifierOutput`."""
        return {}


@dataclass(frozen=True)
class FitQ(EstimateQ):
    """Result of one integer fit: an :class:`EstimateQ` and the line behind it.

    ``slope_q16``: A (Q16.16, dimensionless); ``log2_gd_q16``: log2 Gd(n0) of the best
    ISO-slope line (Q16.16, log2 m^3); ``costs_q32``: per level, log2 units^2 in Q32 (the
    argmin uses these, exact).
    """

    slope_q16: int
    log2_gd_q16: int
    costs_q32: tuple[int, ...]


def fit_iso_q(u_q12: np.ndarray, y_q16: np.ndarray, log2_speed_q16: int, log2_rate_over_n_q16: int,
              log2_gd_a_q16: int, log2_n0_q16: int, log10_2_q30: int, log10_2_sq_q16: int) -> FitQ | None:
    """Least-squares line through the fit-band points and the ISO costs of the 8 levels.

    Parameters
    ----------
    u_q12 : int64 array
        log2 of the bin indices j (Q4.12), increasing.
    y_q16 : int64 array
        log2 of the road's temporal PSD at those bins (Q16.16; acceleration PSD minus
        log2 H plus the Welch bias correction) [log2 m^2/Hz].
    log2_speed_q16 : int
        log2 v [log2 m/s], Q16.16.
    log2_rate_over_n_q16 : int
        log2(fs_c / N), Q16.16: with ``log2 j`` it makes log2 f_j; minus log2 v, log2 n_j.
    log2_gd_a_q16, log2_n0_q16, log10_2_q30, log10_2_sq_q16 : int
        ROM constants (:mod:`ecu.classifier.rom`).

    Returns
    -------
    FitQ or None
        None when the fit is degenerate (fewer than 2 distinct abscissae).

    Scaling: u centred (Q12, |du| < 2^15), y centred (Q16, |dy| < 2^23 after saturation),
    ``Sdd`` Q24 and ``Sdy`` Q28 in int64 (<= 2^57 for 256 bins); slope
    ``A = div_round(Sdy << 12, Sdd)`` Q16. Spatial conversion: G = v G_t and n = f / v shift
    x by ``log2(fs/N) - log2 v`` and y by ``+log2 v``. Rounding: div_round (ties away from
    zero) for means and slope, rshift_round elsewhere. Saturation: offsets to +-64 log2,
    costs to 2^46 (Q32), outputs to uint16 / int16.
    """
    m = int(u_q12.shape[0])
    if m < 2:
        return None
    su = int(u_q12.sum())
    sy = int(y_q16.sum())
    u_mean = div_round(su, m)
    y_mean = div_round(sy, m)
    du = u_q12 - u_mean
    dy = np.clip(y_q16 - y_mean, -(1 << 23), (1 << 23) - 1)
    sdd = int((du * du).sum())
    if sdd <= 0:
        return None
    sdy = int((du * dy).sum())
    slope_q16 = div_round(sdy << 12, sdd)

    u_lo = int(u_q12[0])
    u_hi = int(u_q12[-1])
    cx_q16 = log2_rate_over_n_q16 - log2_speed_q16
    # best ISO-slope offset: c = ybar + A (x_c - xbar) + 2 x_c, all in log2 of the spatial PSD
    xc_minus_xbar_q12 = rshift_round(u_lo + u_hi - 2 * u_mean, 1)
    x_c_q16 = ((u_lo + u_hi) << 3) + cx_q16
    c_q16 = (y_mean + log2_speed_q16 + rshift_round(slope_q16 * xc_minus_xbar_q12, 12) + 2 * x_c_q16)
    log2_gd_q16 = sat_signed(c_q16 - 2 * log2_n0_q16, 32)

    w_q16 = (u_hi - u_lo) << 4
    aw_q16 = sat_signed(rshift_round((slope_q16 + (2 << 16)) * w_q16, 16), 32)
    slope_term_q32 = div_trunc(GRID_SPREAD * aw_q16 * aw_q16, 10000)
    costs_q32 = []
    for k in range(N_LEVELS):
        e = log2_gd_q16 - log2_gd_a_q16 - (2 * k << 16)
        e = max(-_OFFSET_Q16_MAX, min(_OFFSET_Q16_MAX, e))
        costs_q32.append(min(_COST_Q32_MAX, COST_GRID_POINTS * e * e + slope_term_q32))
    costs_q6 = tuple(sat_uint16(rshift_round(c * log10_2_sq_q16, 42)) for c in costs_q32)
    level = min(range(N_LEVELS), key=lambda k: (costs_q32[k], k))
    log_gd_q10 = sat_int16(rshift_round(log2_gd_q16 * log10_2_q30, 36))
    return FitQ(slope_q16=slope_q16, log2_gd_q16=log2_gd_q16, costs_q32=tuple(costs_q32),
                costs_q6=costs_q6, level=level, log_gd_q10=log_gd_q10)
