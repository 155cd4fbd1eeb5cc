"""Suspension spring and tyre: forces about static equilibrium.

docs/model.md#spring and docs/model.md#tyre-and-lift-off give the equations.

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
