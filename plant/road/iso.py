"""ISO 8608 road classes and the first-order road model's roughness (the paper's Eqs. 5-6).

Class ``K`` (A=0 .. H=7) has the geometric-mean ``Gd_K(n0) = 16e-6 * 4**K m^3`` at
``n0 = 0.1 cycles/m``; ``rho`` is chosen so that the first-order PSD passes through
``Gd(n0)`` at ``n0`` (:func:`rho_m_from_gd`). The paper's Table 2 rho values are ten times
too large and are never used (see ``docs/model.md``).
"""

from __future__ import annotations

import math
from numbers import Integral

import numpy as np

from dbc.validate import positive
from plant.errors import ParameterError

#: ISO 8608 reference spatial frequency, cycles/m.
N0_CYCLES_PER_M = 0.1
#: ISO 8608 waviness: ``Gd(n) = Gd(n0)*(n/n0)**-W`` for the ISO classes.
WAVINESS = 2.0
#: Paper's road characteristic parameter (Table 2), 1/m (in space, so v in m/s in time).
ALPHA_1PM = 0.111
#: Geometric-mean ``Gd(n0)`` of class A, m^3; each class up is four times rougher.
GD_CLASS_A_M3 = 16e-6
#: Number of ISO classes, A..H.
N_LEVELS = 8
#: Letters of the ISO classes, index = level.
LEVEL_NAMES = "ABCDEFGH"


def _check_level(level: object, name: str = "level") -> int:
    """Return ``level`` as an int 0..7 (a letter 'A'..'H' is accepted), else raise."""
    if isinstance(level, str):
        letter = level.strip().upper()
        if len(letter) == 1 and letter in LEVEL_NAMES:
            return LEVEL_NAMES.index(letter)
        raise ParameterError(f"{name} must be an ISO class letter A..H or an int 0..7, got {level!r}")
    if isinstance(level, bool) or not isinstance(level, Integral):
        raise ParameterError(f"{name} must be an int 0..7 (A..H), got {level!r}")
    if not 0 <= int(level) < N_LEVELS:
        raise ParameterError(f"{name} must be in 0..7 (A..H), got {level!r}")
    return int(level)


def iso_gd_n0_m3(level: int | str) -> float:
    """Geometric-mean ISO 8608 displacement PSD of a class at ``n0 = 0.1`` cycles/m.

    Parameters
    ----------
    level : int or str
        ISO class, 0..7 for A..H (a letter is accepted).

    Returns
    -------
    float
        ``Gd(n0) = 16e-6 * 4**level``, m^3 (m^2 per cycle/m).
    """
    return GD_CLASS_A_M3 * 4.0 ** _check_level(level)


def class_bounds_gd_n0_m3(level: int | str) -> tuple[float, float]:
    """Lower (inclusive) and upper (exclusive) ``Gd(n0)`` of a class, m^3.

    The boundaries are the geometric midpoints between class centres, ``Gd_K/2`` and
    ``2*Gd_K``. ISO 8608 leaves A open below and H open above; here they get the same
    factor-of-two width so that :func:`draw_gd_in_class` has a finite range for every class.
    """
    centre = iso_gd_n0_m3(level)
    return centre / 2.0, centre * 2.0


# Upper boundaries of A..G (the lower boundaries of B..H): 32e-6, 128e-6, ...
_UPPER_BOUNDS_M3 = np.array([2.0 * GD_CLASS_A_M3 * 4.0**k for k in range(N_LEVELS - 1)])


def level_of_gd(gd_n0_m3: float | np.ndarray) -> int | np.ndarray:
    """ISO class of a ``Gd(n0)``: A below 32e-6 m^3, B below 128e-6, ..., H above.

    Parameters
    ----------
    gd_n0_m3 : float or ndarray
        Displacement PSD at ``n0 = 0.1`` cycles/m, m^3, finite and > 0.

    Returns
    -------
    int or ndarray of int
        Level 0..7 (A..H); a boundary value belongs to the rougher class.
    """
    gd = np.asarray(gd_n0_m3, dtype=float)
    if not np.all(np.isfinite(gd)) or np.any(gd <= 0.0):
        raise ParameterError(f"gd_n0_m3 must be finite and > 0, got {gd_n0_m3!r}")
    levels = np.searchsorted(_UPPER_BOUNDS_M3, gd, side="right")
    if levels.ndim == 0:
        return int(levels)
    return levels.astype(np.int64)


def rho_m_from_gd(gd_n0_m3: float, alpha_1pm: float = ALPHA_1PM) -> float:
    """Standard deviation ``rho`` of the first-order road whose PSD is ``Gd(n0)`` at ``n0``.

    ``rho = sqrt(Gd(n0)*(alpha**2 + (2*pi*n0)**2)/(4*alpha))``, the inverse of
    :func:`psd_first_order_m3` at ``n = n0``. Class A gives 3.83 mm, class C 15.3 mm (the
    paper's Table 2 divided by ten, within 3 %).

    Parameters
    ----------
    gd_n0_m3 : float
        Displacement PSD at ``n0 = 0.1`` cycles/m, m^3.
    alpha_1pm : float
        Spatial corner of the first-order model, 1/m.

    Returns
    -------
    float
        ``rho``, m (the stationary rms road height).
    """
    gd = positive("gd_n0_m3", gd_n0_m3, ParameterError)
    alpha = positive("alpha_1pm", alpha_1pm, ParameterError)
    return math.sqrt(gd * (alpha**2 + (2.0 * math.pi * N0_CYCLES_PER_M) ** 2) / (4.0 * alpha))


def psd_first_order_m3(n_cycles_per_m: float | np.ndarray, rho_m: float,
                       alpha_1pm: float = ALPHA_1PM) -> float | np.ndarray:
    """One-sided spatial PSD of the first-order road, ``4*rho**2*alpha/(alpha**2+(2*pi*n)**2)``.

    Parameters
    ----------
    n_cycles_per_m : float or ndarray
        Spatial frequency, cycles/m.
    rho_m : float
        Stationary rms road height, m.
    alpha_1pm : float
        Spatial corner, 1/m.

    Returns
    -------
    float or ndarray
        PSD, m^3 (m^2 per cycle/m); integrates to ``rho**2`` over ``n`` in [0, inf).
    """
    rho = positive("rho_m", rho_m, ParameterError)
    alpha = positive("alpha_1pm", alpha_1pm, ParameterError)
    n = np.asarray(n_cycles_per_m, dtype=float)
    psd = 4.0 * rho**2 * alpha / (alpha**2 + (2.0 * np.pi * n) ** 2)
    return float(psd) if psd.ndim == 0 else psd


def draw_gd_in_class(level: int | str, rng: np.random.Generator) -> float:
    """Draw a ``Gd(n0)`` log-uniformly anywhere inside an ISO class.

    Tests and studies that only use class centres never see the class-boundary cases, where
    a classifier is most likely wrong; this covers the whole class.

    Parameters
    ----------
    level : int or str
        ISO class 0..7 (A..H).
    rng : numpy.random.Generator
        Source of the draw (one uniform).

    Returns
    -------
    float
        ``Gd(n0)`` in ``[Gd_K/2, 2*Gd_K)``, m^3; ``level_of_gd`` of it is ``level``.
    """
    level_i = _check_level(level)
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    lower, upper = class_bounds_gd_n0_m3(level_i)
    gd = lower * 4.0 ** rng.uniform(0.0, 1.0)
    # Rounding may land exactly on the exclusive upper boundary; stay inside the class.
    return min(gd, float(np.nextafter(upper, 0.0)))
