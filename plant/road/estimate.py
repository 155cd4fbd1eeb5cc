"""A reference estimate of a road profile's ``Gd(n0)`` (Welch PSD and a log-log line), for checks."""

from __future__ import annotations

import math

import numpy as np

from dbc.validate import positive
from plant.errors import ParameterError
from plant.road.iso import N0_CYCLES_PER_M


def welch_gd_n0_m3(q_m: np.ndarray, ds_m: float, band_cycles_per_m: tuple[float, float] = (0.05, 1.0),
                   segment_m: float = 100.0) -> tuple[float, float]:
    """Reference estimate of ``Gd(n0)`` of a road profile, for checks and studies.

    A Hann-windowed Welch PSD (50 % overlap, segments of ``segment_m``) and an ordinary
    least-squares line through ``log10 PSD`` against ``log10 n`` over the band, read at
    ``n0``. Welch averaging makes the log bias of single periodogram bins negligible (less
    than 0.005 decades with a 10 km road). For the first-order model the line through the
    exact PSD over 0.05..1 cycles/m reads 0.9985 Gd(n0) at n0 (-0.0007 decades).

    Parameters
    ----------
    q_m : ndarray
        Heights on a uniform grid, m.
    ds_m : float
        Grid step, m.
    band_cycles_per_m : (float, float)
        Fit band, cycles/m.
    segment_m : float
        Welch segment length, m (sets the resolution 1/segment_m cycles/m).

    Returns
    -------
    (gd_n0_m3, slope)
        The estimate, m^3, and the fitted log-log slope (-2 for an ISO road).
    """
    ds = positive("ds_m", ds_m, ParameterError)
    seg = positive("segment_m", segment_m, ParameterError)
    q = np.asarray(q_m, dtype=float)
    nperseg = int(round(seg / ds))
    if q.ndim != 1 or nperseg < 8 or q.size < nperseg:
        raise ParameterError(f"q_m must be 1-D and at least segment_m/ds_m = {nperseg} samples, "
                             f"got shape {q.shape}")
    lo, hi = (float(b) for b in band_cycles_per_m)
    import scipy.signal  # a check's and study's tool: not imported by every plant start

    n, psd = scipy.signal.welch(q, fs=1.0 / ds, window="hann", nperseg=nperseg)
    band = (n >= lo) & (n <= hi)
    if np.count_nonzero(band) < 3 or not np.all(psd[band] > 0.0):
        raise ParameterError(f"band_cycles_per_m {band_cycles_per_m!r} holds fewer than 3 PSD bins")
    slope, offset = np.polyfit(np.log10(n[band]), np.log10(psd[band]), 1)
    return float(10.0 ** (slope * math.log10(N0_CYCLES_PER_M) + offset)), float(slope)
