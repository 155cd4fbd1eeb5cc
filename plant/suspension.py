"""Suspension spring, bump and rebound stops, and tyre: forces about static equilibrium.

docs/model.md#spring, docs/model.md#bump-and-rebound-stops and docs/model.md#tyre-and-lift-off
give the equations.

All functions broadcast with numpy. Displacements are measured from static equilibrium,
so gravity appears only in the reported tyre load ``N_i``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def spring_force_n(d_m: ArrayLike, ks_npm: ArrayLike, delta_1pm2: ArrayLike) -> np.ndarray:
    """Nonlinear spring force ``Fs = Ks*d + delta*Ks*d^3`` [N] (Eq. 4).

    Parameters
    ----------
    d_m : array_like
        Suspension deflection from static, ``y3_i - y_i`` [m] (> 0 = extension).
    ks_npm : array_like
        Linear rate [N/m].
    delta_1pm2 : array_like
        Cubic coefficient [1/m^2].

    Returns
    -------
    numpy.ndarray
        Force [N] that the spring puts on the wheel (up) and on the body (down) for d > 0.
    """
    d = np.asarray(d_m, dtype=float)
    return ks_npm * d * (1.0 + delta_1pm2 * d * d)


def stop_ramp_m(p_m: ArrayLike, onset_m: ArrayLike) -> np.ndarray:
    """The stop's force per unit rate [m] at a penetration ``p`` (0 where ``p <= 0``).

    ``p^2/(2*s)`` for ``0 < p < s``, ``p - s/2`` beyond (``s = onset_m``): zero with zero
    slope at contact, the full rate from ``p = s`` on, continuously differentiable throughout.
    """
    p = np.maximum(np.asarray(p_m, dtype=float), 0.0)
    return np.where(p < onset_m, p * p / (2.0 * onset_m), p - 0.5 * onset_m)


def stop_force_n(d_m: ArrayLike, bump_travel_m: ArrayLike, rebound_travel_m: ArrayLike,
                 stiffness_npm: ArrayLike, onset_m: ArrayLike) -> np.ndarray:
    """Bump and rebound stop force [N], in the spring's sign convention (> 0 pulls the body down).

    Zero within the free travel ``-bump_travel_m <= d <= rebound_travel_m``; beyond it a
    stiff, smooth spring: ``k * ramp(d - rebound_travel_m)`` in rebound and
    ``-k * ramp(-bump_travel_m - d)`` in bump, with :func:`stop_ramp_m`. An infinite travel is
    no stop. Within the free travel the force is exactly 0.0, so a run that never reaches a
    stop gives the same numbers as the stop-free model.

    Parameters
    ----------
    d_m : array_like
        Suspension deflection from static [m] (> 0 = extension).
    bump_travel_m, rebound_travel_m : array_like
        Free travel in compression and extension [m], > 0 (``inf``: no stop).
    stiffness_npm : array_like
        Rate of the fully engaged stop [N/m].
    onset_m : array_like
        Penetration over which the rate rises from 0 to ``stiffness_npm`` [m].
    """
    d = np.asarray(d_m, dtype=float)
    return stiffness_npm * (stop_ramp_m(d - rebound_travel_m, onset_m) - stop_ramp_m(-bump_travel_m - d, onset_m))


def on_stop(d_m: ArrayLike, bump_travel_m: ArrayLike, rebound_travel_m: ArrayLike) -> np.ndarray:
    """True where the suspension is beyond its free travel (on the bump or the rebound stop)."""
    d = np.asarray(d_m, dtype=float)
    return (d > rebound_travel_m) | (d < -np.asarray(bump_travel_m, dtype=float))


def tyre_load_n(y_m: ArrayLike, q_m: ArrayLike, kt_npm: ArrayLike, static_load_n: ArrayLike,
                unilateral: ArrayLike = False) -> np.ndarray:
    """Tyre load ``N_i = N_static - Kt*(y_i - q_i)`` [N], clipped at 0 for a unilateral tyre.

    Parameters
    ----------
    y_m, q_m : array_like
        Wheel displacement and road height under the wheel [m], from static.
    kt_npm : array_like
        Tyre stiffness [N/m].
    static_load_n : array_like
        Static load ``(m_i + m3_i)*g`` [N].
    unilateral : array_like of bool
        Whether the tyre can only push (per case).

    Returns
    -------
    numpy.ndarray
        The load [N]; a bilateral tyre reports negative values when it would lift off.
    """
    n = static_load_n - kt_npm * (np.asarray(y_m, dtype=float) - q_m)
    return np.where(unilateral, np.maximum(n, 0.0), n)


def tyre_dynamic_force_n(y_m: ArrayLike, q_m: ArrayLike, kt_npm: ArrayLike, static_load_n: ArrayLike,
                         unilateral: ArrayLike = False) -> np.ndarray:
    """Tyre force on the wheel about static equilibrium, ``N_i - N_static`` [N] (up > 0).

    Bilateral: ``-Kt*(y - q)``. Unilateral: ``max(-N_static, -Kt*(y - q))`` so the road
    never pulls the wheel down.
    """
    f = -kt_npm * (np.asarray(y_m, dtype=float) - q_m)
    return np.where(unilateral, np.maximum(f, -np.asarray(static_load_n, dtype=float)), f)


def lift_off(y_m: ArrayLike, q_m: ArrayLike, kt_npm: ArrayLike, static_load_n: ArrayLike) -> np.ndarray:
    """True where the wheel is off the road: ``N_static - Kt*(y - q) < 0``."""
    return (static_load_n - kt_npm * (np.asarray(y_m, dtype=float) - q_m)) < 0.0
