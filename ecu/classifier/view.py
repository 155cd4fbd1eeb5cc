"""Dequantisation of the integer classifier's last window for :class:`WindowDetail`.

Floats live here, not in :mod:`ecu.classifier.kernels_q` (whose source a test holds to
integers): the pipeline keeps references to its last window and fit, and the integer kernels
call :func:`window_detail_q` only when someone asks (a study, a plot, a debugger), so the ECU
path pays nothing per cycle and nothing per hop beyond keeping a few references.
"""

from __future__ import annotations

import math

import numpy as np

from ecu.classifier.config import SPEED_SIGNAL
from ecu.classifier.fit_q import FitQ
from ecu.classifier.types import WindowDetail

_Q16 = float(1 << 16)
_LOG10_2 = math.log10(2.0)


def window_detail_q(u_q12: np.ndarray, y_q16: np.ndarray, log2_speed_q16: int, log2_rate_over_n_q16: int,
                    v_raw: int, fit: FitQ, table_level: int, n_segments: int) -> WindowDetail:
    """A :class:`WindowDetail` from the integer second pass.

    Parameters
    ----------
    u_q12 : int array
        log2 of the fitted bin indices (Q4.12).
    y_q16 : int array
        log2 of the road's temporal PSD per bin (Q16.16, Welch bias corrected, H removed).
    log2_speed_q16, log2_rate_over_n_q16 : int
        log2 v [log2 m/s] and log2(fs_c / N) (Q16.16): x = log2 j + log2(fs_c/N) - log2 v,
        and the spatial PSD adds log2 v (G = v G_t).
    v_raw : int
        Mean segment speed (uq8_8).
    fit : FitQ
        The second pass's fit; ``table_level`` the level whose H it used.
    """
    log2_n = np.asarray(u_q12, dtype=np.float64) / 4096.0 + (log2_rate_over_n_q16 - log2_speed_q16) / _Q16
    log10_g = (np.asarray(y_q16, dtype=np.float64) + log2_speed_q16) / _Q16 * _LOG10_2
    x10 = log2_n * _LOG10_2
    slope = fit.slope_q16 / _Q16
    # the integer line passes through the points' centroid (its OLS intercept)
    intercept = float(np.mean(log10_g) - slope * np.mean(x10))
    return WindowDetail(n_cpm=np.power(2.0, log2_n), log10_road_psd=log10_g, slope=slope, intercept=intercept,
                        table_level=int(table_level), costs=tuple(c / 64.0 for c in fit.costs_q6),
                        log_gd=fit.log_gd_q10 / 1024.0, speed_mps=v_raw * SPEED_SIGNAL.lsb,
                        n_segments=int(n_segments))
