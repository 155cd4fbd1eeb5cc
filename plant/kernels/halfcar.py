"""The plant's per-cycle integration compiled with numba: one call per 2 ms cycle.

A second implementation of :meth:`plant.app.cycle.PlantApp.integrate`'s substep loop (the
valve lag of :mod:`plant.app.valve` and :meth:`plant.simulate.HalfCarPlant.advance`, RK4
with the currents held) and of :meth:`~plant.simulate.HalfCarPlant.sample`'s outputs, with
the closures' arithmetic in the same order, so every float is bit for bit the one of the
pure path (tests/unit/test_plant_kernels.py checks it on random states, every branch).
What keeps the bits:

- the expressions are the closures' own, in their order (numba compiles Python's
  evaluation order; no fastmath, so LLVM neither reorders nor contracts into FMA);
- ``math.expm1`` compiles to a call of the C library's ``expm1``, which CPython's
  ``math.expm1`` calls too;
- ``max(n, 0.0)`` is written as Python evaluates it (``0.0 if 0.0 > n else n``).

Importing this module imports numba (only the compiled path does, see :mod:`plant.kernels`).
The state lives in one float64 array :data:`N_OUT` long (layout ``OUT_*``); the kernel
writes it only when every substep stayed finite, so on a non-finite state the caller still
has the cycle's start and reruns the pure path, which raises the pure path's error.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from plant.damper import force_coefficients
from plant.params import VehicleParams

# -- the constants array (par) -------------------------------------------------------------
(P_M3, P_M1, P_M2, P_I3, P_L1, P_L2, P_KS, P_DELTA, P_KT, P_N1S, P_N2S, P_UNI, P_A0P, P_A1P, P_KP, P_A0M,
 P_A1M, P_KM, P_STOPS, P_BUMP, P_REBOUND, P_KSTOP, P_ONSET, P_TWO_ONSET, P_HALF_ONSET, P_H, P_HH, P_H6,
 P_KEEP, P_MKEEP) = range(30)
N_PAR = 30

# -- the state and outputs array (out) -------------------------------------------------------
#: 0..7 the state (plant.model.STATE_NAMES order), then the valve currents at the cycle's
#: end, the currents held over the last substep, the road at the cycle's end, then the
#: sample's outputs (flags as 0.0 / 1.0)
OUT_STATE = 0
(OUT_I_FRONT, OUT_I_REAR, OUT_HELD_FRONT, OUT_HELD_REAR, OUT_Q1, OUT_Q2, OUT_A3, OUT_ATH, OUT_A1, OUT_A2,
 OUT_ABF, OUT_ABR, OUT_D1, OUT_D2, OUT_N1, OUT_N2, OUT_LIFT1, OUT_LIFT2, OUT_STOP1, OUT_STOP2) = range(8, 28)
N_OUT = 28


def constants(params: VehicleParams, dt_s: float, keep: float, mean_keep: float) -> np.ndarray:
    """The kernel's constants: those :meth:`plant.simulate.HalfCarPlant._build` binds, and the valve lag's."""
    p = params
    a0p, a1p, kp, a0m, a1m, km = force_coefficients(p.damper)
    par = np.empty(N_PAR)
    par[[P_M3, P_M1, P_M2, P_I3, P_L1, P_L2, P_KS, P_DELTA, P_KT, P_N1S, P_N2S]] = (
        p.m3_kg, p.m1_kg, p.m2_kg, p.i3_kgm2, p.l1_m, p.l2_m, p.ks_npm, p.delta_1pm2, p.kt_npm,
        p.static_tyre_load_front_n, p.static_tyre_load_rear_n)
    par[P_UNI] = 1.0 if p.unilateral_tyre else 0.0
    par[[P_A0P, P_A1P, P_KP, P_A0M, P_A1M, P_KM]] = a0p, a1p, kp, a0m, a1m, km
    par[P_STOPS] = 1.0 if p.has_stops else 0.0
    par[[P_BUMP, P_REBOUND, P_KSTOP]] = p.bump_travel_m, p.rebound_travel_m, p.stop_stiffness_npm
    par[[P_ONSET, P_TWO_ONSET, P_HALF_ONSET]] = p.stop_onset_m, 2.0 * p.stop_onset_m, 0.5 * p.stop_onset_m
    par[[P_H, P_HH, P_H6]] = dt_s, 0.5 * dt_s, dt_s / 6.0
    par[[P_KEEP, P_MKEEP]] = keep, mean_keep
    return par


_jit = numba.njit(cache=True, nogil=True)


@_jit
def _stop(par, d):
    rebound, bump = par[P_REBOUND], par[P_BUMP]
    if d > rebound:
        e = d - rebound
        return par[P_KSTOP] * (e * e / par[P_TWO_ONSET] if e < par[P_ONSET] else e - par[P_HALF_ONSET])
    if d < -bump:
        e = -bump - d
        return -(par[P_KSTOP] * (e * e / par[P_TWO_ONSET] if e < par[P_ONSET] else e - par[P_HALF_ONSET]))
    return 0.0


@_jit
def _strut(par, d, u, gp, gm):
    # one side's f1 / f2 of HalfCarPlant's rhs_held: the progressive spring, then the damper
    # (rebound, compression, at rest) with its held current terms gp, gm
    spring = par[P_KS] * d * (1.0 + par[P_DELTA] * d * d)
    if u > 0.0:
        return spring + gp * -math.expm1(-par[P_KP] * u)
    if u < 0.0:
        return spring + gm * -math.expm1(par[P_KM] * u)
    return spring + 0.0


@_jit
def _rhs_held(par, y3, th, y1, y2, v3, w, v1, v2, q1, q2, gp1, gm1, gp2, gm2):
    l1, l2, kt = par[P_L1], par[P_L2], par[P_KT]
    d1 = y3 + l1 * th - y1
    d2 = y3 - l2 * th - y2
    f1 = _strut(par, d1, v3 + l1 * w - v1, gp1, gm1)
    f2 = _strut(par, d2, v3 - l2 * w - v2, gp2, gm2)
    if par[P_STOPS] != 0.0:
        f1 = f1 + _stop(par, d1)
        f2 = f2 + _stop(par, d2)
    t1 = -kt * (y1 - q1)
    t2 = -kt * (y2 - q2)
    if par[P_UNI] != 0.0:
        if t1 < -par[P_N1S]:
            t1 = -par[P_N1S]
        if t2 < -par[P_N2S]:
            t2 = -par[P_N2S]
    return -(f1 + f2) / par[P_M3], (l2 * f2 - l1 * f1) / par[P_I3], (f1 + t1) / par[P_M1], (f2 + t2) / par[P_M2]


@_jit
def cycle(par, out, q1, q2, j, spc, cf, cr):
    """One control cycle: ``spc`` RK4 substeps from road index ``j`` with the valve lag towards
    the targets ``cf``, ``cr`` [A]; then the sample at the cycle's end, all into ``out``.

    Returns -1, or the substep (0-based) whose state went non-finite (``out`` unchanged).
    """
    y3, th, y1, y2, v3, w, v1, v2 = out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7]
    i_f, i_r = out[OUT_I_FRONT], out[OUT_I_REAR]
    keep, mkeep = par[P_KEEP], par[P_MKEEP]
    a0p, a1p, a0m, a1m = par[P_A0P], par[P_A1P], par[P_A0M], par[P_A1M]
    h, hh, h6 = par[P_H], par[P_HH], par[P_H6]
    hf = out[OUT_HELD_FRONT]
    hr = out[OUT_HELD_REAR]
    for n in range(spc):
        hf = cf + (i_f - cf) * mkeep
        hr = cr + (i_r - cr) * mkeep
        qa1, qb1, qa2, qb2 = q1[j + n], q1[j + n + 1], q2[j + n], q2[j + n + 1]
        qm1 = 0.5 * (qa1 + qb1)
        qm2 = 0.5 * (qa2 + qb2)
        # HalfCarPlant.advance: the held currents' force terms once for the 4 stages
        gp1, gm1, gp2, gm2 = a0p + a1p * hf, a0m + a1m * hf, a0p + a1p * hr, a0m + a1m * hr
        a3, ath, a1, a2 = _rhs_held(par, y3, th, y1, y2, v3, w, v1, v2, qa1, qa2, gp1, gm1, gp2, gm2)
        y3b, thb, y1b, y2b = y3 + hh * v3, th + hh * w, y1 + hh * v1, y2 + hh * v2
        v3b, wb, v1b, v2b = v3 + hh * a3, w + hh * ath, v1 + hh * a1, v2 + hh * a2
        b3, bth, b1, b2 = _rhs_held(par, y3b, thb, y1b, y2b, v3b, wb, v1b, v2b, qm1, qm2, gp1, gm1, gp2, gm2)
        y3c, thc, y1c, y2c = y3 + hh * v3b, th + hh * wb, y1 + hh * v1b, y2 + hh * v2b
        v3c, wc, v1c, v2c = v3 + hh * b3, w + hh * bth, v1 + hh * b1, v2 + hh * b2
        c3, cth, c1, c2 = _rhs_held(par, y3c, thc, y1c, y2c, v3c, wc, v1c, v2c, qm1, qm2, gp1, gm1, gp2, gm2)
        y3d, thd, y1d, y2d = y3 + h * v3c, th + h * wc, y1 + h * v1c, y2 + h * v2c
        v3d, wd, v1d, v2d = v3 + h * c3, w + h * cth, v1 + h * c1, v2 + h * c2
        d3, dth, dd1, dd2 = _rhs_held(par, y3d, thd, y1d, y2d, v3d, wd, v1d, v2d, qb1, qb2, gp1, gm1, gp2, gm2)
        y3n = y3 + h6 * (v3 + 2.0 * v3b + 2.0 * v3c + v3d)
        thn = th + h6 * (w + 2.0 * wb + 2.0 * wc + wd)
        y1n = y1 + h6 * (v1 + 2.0 * v1b + 2.0 * v1c + v1d)
        y2n = y2 + h6 * (v2 + 2.0 * v2b + 2.0 * v2c + v2d)
        v3n = v3 + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        wn = w + h6 * (ath + 2.0 * bth + 2.0 * cth + dth)
        v1n = v1 + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + dd1)
        v2n = v2 + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + dd2)
        s = y3n + thn + y1n + y2n + v3n + wn + v1n + v2n
        if s - s != 0.0:  # nan or inf anywhere, as HalfCarPlant.advance tests it
            return n
        y3, th, y1, y2, v3, w, v1, v2 = y3n, thn, y1n, y2n, v3n, wn, v1n, v2n
        i_f = cf + (i_f - cf) * keep
        i_r = cr + (i_r - cr) * keep
    qe1, qe2 = q1[j + spc], q2[j + spc]
    out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7] = y3, th, y1, y2, v3, w, v1, v2
    out[OUT_I_FRONT], out[OUT_I_REAR], out[OUT_HELD_FRONT], out[OUT_HELD_REAR] = i_f, i_r, hf, hr
    out[OUT_Q1], out[OUT_Q2] = qe1, qe2
    sample(par, out)
    return -1


@_jit
def sample(par, out):
    """:meth:`HalfCarPlant.sample`'s outputs for the state, held currents and road in ``out``."""
    y3, th, y1, y2, v3, w, v1, v2 = out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7]
    q1, q2 = out[OUT_Q1], out[OUT_Q2]
    i1, i2 = out[OUT_HELD_FRONT], out[OUT_HELD_REAR]
    a0p, a1p, a0m, a1m = par[P_A0P], par[P_A1P], par[P_A0M], par[P_A1M]
    a3, ath, a1, a2 = _rhs_held(par, y3, th, y1, y2, v3, w, v1, v2, q1, q2, a0p + a1p * i1, a0m + a1m * i1,
                                a0p + a1p * i2, a0m + a1m * i2)
    n1 = par[P_N1S] - par[P_KT] * (y1 - q1)
    n2 = par[P_N2S] - par[P_KT] * (y2 - q2)
    lift1, lift2 = n1 < 0.0, n2 < 0.0
    if par[P_UNI] != 0.0:
        n1 = 0.0 if 0.0 > n1 else n1  # max(n1, 0.0) as Python evaluates it
        n2 = 0.0 if 0.0 > n2 else n2
    l1, l2 = par[P_L1], par[P_L2]
    d1, d2 = y3 + l1 * th - y1, y3 - l2 * th - y2
    bump, rebound = par[P_BUMP], par[P_REBOUND]
    out[OUT_A3], out[OUT_ATH], out[OUT_A1], out[OUT_A2] = a3, ath, a1, a2
    out[OUT_ABF], out[OUT_ABR] = a3 + l1 * ath, a3 - l2 * ath
    out[OUT_D1], out[OUT_D2], out[OUT_N1], out[OUT_N2] = d1, d2, n1, n2
    out[OUT_LIFT1] = 1.0 if lift1 else 0.0
    out[OUT_LIFT2] = 1.0 if lift2 else 0.0
    out[OUT_STOP1] = 1.0 if d1 > rebound or d1 < -bump else 0.0
    out[OUT_STOP2] = 1.0 if d2 > rebound or d2 < -bump else 0.0
