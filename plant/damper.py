"""CDC damper force map (paper Eq. 2, docs/model.md#damper) and its saturating inverse.

Array functions broadcast with numpy; the ``*_scalar`` twins use plain floats and
:mod:`math` for the single-case stepper, where numpy's per-call overhead would dominate.
Both use ``expm1`` so that ``1 - exp(-x)`` keeps full precision at small damper
velocities, which makes the force/inverse round trip exact to machine precision.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from plant.params import DamperParams


def cdc_force_n(current_a: ArrayLike, v_mps: ArrayLike, damper: DamperParams) -> np.ndarray:
    """Damper force [N] for a current [A] and a damper velocity [m/s] (extension > 0).

    ``V > 0``: ``F = (a0p + a1p*i) * (1 - exp(-b0p*V/V0p))``;
    ``V < 0``: ``F = (a0m + a1m*i) * (1 - exp(b0m*V/V0m))``; ``V = 0``: ``F = 0``.
    The current is not clipped here: the caller commands a current in range.

    Parameters
    ----------
    current_a, v_mps : array_like
        Broadcast against each other.
    damper : DamperParams

    Returns
    -------
    numpy.ndarray
        Force [N], positive in rebound (the force resists extension).
    """
    i = np.asarray(current_a, dtype=float)
    v = np.asarray(v_mps, dtype=float)
    d = damper
    # (b0/V0)*V, in that order, so the float twins below round identically.
    f_p = (d.a0p_n + d.a1p_n_per_a * i) * -np.expm1(-(d.b0p / d.v0p_mps) * np.maximum(v, 0.0))
    f_m = (d.a0m_n + d.a1m_n_per_a * i) * -np.expm1((d.b0m / d.v0m_mps) * np.minimum(v, 0.0))
    # One of the two shape factors is exactly zero, so the sum is the active branch.
    return f_p + f_m


def cdc_inverse_current_a(force_n: ArrayLike, v_mps: ArrayLike, damper: DamperParams) -> np.ndarray:
    """Current [A] that makes the damper produce ``force_n`` at ``v_mps``, saturated to range.

    ``g = 1 - exp(-b0s*|V|/V0s)``, ``i = clip((F/g - a0s)/a1s, i_min, i_max)`` with the
    rebound (s = p) or compression (s = m) coefficients by the sign of V. A force that
    cannot be made (wrong sign, too large, or V = 0 where no force is possible) gives the
    nearest end of the range; at V = 0 that is the soft end ``i_max``.

    Parameters
    ----------
    force_n, v_mps : array_like
        Desired force [N] and damper velocity [m/s], broadcast against each other.
    damper : DamperParams

    Returns
    -------
    numpy.ndarray
        Current [A] in ``[damper.i_min_a, damper.i_max_a]``.
    """
    f = np.asarray(force_n, dtype=float)
    v = np.asarray(v_mps, dtype=float)
    d = damper
    reb = v > 0.0
    g = np.where(reb, -np.expm1(-(d.b0p / d.v0p_mps) * np.abs(v)), -np.expm1(-(d.b0m / d.v0m_mps) * np.abs(v)))
    a0 = np.where(reb, d.a0p_n, d.a0m_n)
    a1 = np.where(reb, d.a1p_n_per_a, d.a1m_n_per_a)
    ok = g > 0.0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        i = (f / np.where(ok, g, 1.0) - a0) / a1
    i = np.where(ok, i, d.i_max_a)
    return np.clip(i, d.i_min_a, d.i_max_a)


def cdc_force_scalar_n(current_a: float, v_mps: float, damper: DamperParams) -> float:
    """Float twin of :func:`cdc_force_n` (same formula, :mod:`math`)."""
    d = damper
    if v_mps > 0.0:
        return (d.a0p_n + d.a1p_n_per_a * current_a) * -math.expm1(-(d.b0p / d.v0p_mps) * v_mps)
    if v_mps < 0.0:
        return (d.a0m_n + d.a1m_n_per_a * current_a) * -math.expm1((d.b0m / d.v0m_mps) * v_mps)
    return 0.0


def cdc_inverse_current_scalar_a(force_n: float, v_mps: float, damper: DamperParams) -> float:
    """Float twin of :func:`cdc_inverse_current_a`."""
    d = damper
    if v_mps > 0.0:
        g = -math.expm1(-(d.b0p / d.v0p_mps) * v_mps)
        i = (force_n / g - d.a0p_n) / d.a1p_n_per_a if g > 0.0 else d.i_max_a
    elif v_mps < 0.0:
        g = -math.expm1((d.b0m / d.v0m_mps) * v_mps)
        i = (force_n / g - d.a0m_n) / d.a1m_n_per_a if g > 0.0 else d.i_max_a
    else:
        i = d.i_max_a
    if i < d.i_min_a:
        return d.i_min_a
    if i > d.i_max_a:
        return d.i_max_a
    return i


def small_velocity_slope_nspm(current_a: float, damper: DamperParams) -> tuple[float, float]:
    """Damping slope dF/dV at V -> 0+ and V -> 0- [N s/m] for a current [A].

    docs/model.md#force-map: about 9.2 kN s/m at 0.3 A and 3.9 kN s/m at 1.6 A (rebound),
    which is why a 300 N s/m soft request always saturates at ``i_max``.
    """
    d = damper
    return ((d.a0p_n + d.a1p_n_per_a * current_a) * d.b0p / d.v0p_mps,
            -(d.a0m_n + d.a1m_n_per_a * current_a) * d.b0m / d.v0m_mps)


def force_coefficients(damper: DamperParams) -> tuple[float, float, float, float, float, float]:
    """``(a0p, a1p, kp, a0m, a1m, km)`` of :func:`cdc_force_scalar_n`: rebound
    ``(a0p + a1p*i) * -expm1(-kp*v)`` for v > 0, compression ``(a0m + a1m*i) * -expm1(km*v)``
    for v < 0 (the plant's stepper computes the current terms once per step)."""
    return (damper.a0p_n, damper.a1p_n_per_a, damper.b0p / damper.v0p_mps,
            damper.a0m_n, damper.a1m_n_per_a, damper.b0m / damper.v0m_mps)


def make_force_scalar(damper: DamperParams):
    """Return ``force(current_a, v_mps) -> force_n``: :func:`cdc_force_scalar_n` with the
    coefficients bound as locals."""
    a0p, a1p, kp, a0m, a1m, km = force_coefficients(damper)
    expm1 = math.expm1

    def force(current_a: float, v_mps: float) -> float:
        if v_mps > 0.0:
            return (a0p + a1p * current_a) * -expm1(-kp * v_mps)
        if v_mps < 0.0:
            return (a0m + a1m * current_a) * -expm1(km * v_mps)
        return 0.0

    return force


def make_inverse_scalar(damper: DamperParams):
    """Return ``inverse(force_n, v_mps) -> current_a``: :func:`cdc_inverse_current_scalar_a`
    with the coefficients bound as locals."""
    a0p, a1p, kp = damper.a0p_n, damper.a1p_n_per_a, damper.b0p / damper.v0p_mps
    a0m, a1m, km = damper.a0m_n, damper.a1m_n_per_a, damper.b0m / damper.v0m_mps
    i_min, i_max = damper.i_min_a, damper.i_max_a
    expm1 = math.expm1

    def inverse(force_n: float, v_mps: float) -> float:
        if v_mps > 0.0:
            g = -expm1(-kp * v_mps)
            if g <= 0.0:
                return i_max
            i = (force_n / g - a0p) / a1p
        elif v_mps < 0.0:
            g = -expm1(km * v_mps)
            if g <= 0.0:
                return i_max
            i = (force_n / g - a0m) / a1m
        else:
            return i_max
        if i < i_min:
            return i_min
        if i > i_max:
            return i_max
        return i

    return inverse
