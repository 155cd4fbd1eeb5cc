"""The controller's whole cycle as one numba function: the second implementation of
:meth:`ecu.controller.HybridControllerQ.step` (velocity estimate, beta schedule, law,
inverse damper map, slew limit, failsafe state machine), bit for bit the same integers.

Imported only when the compiled kernels are selected (:mod:`ecu.kernels`): this module
imports numba. The pure modules (:mod:`ecu.velocity_q31`, :mod:`ecu.controller`,
:mod:`ecu.damper_map`, :mod:`ecu.fixed_point`) are the reference and say what each step
means; this one repeats their arithmetic in the same order on int64 state in two arrays,
``state`` (RAM, layout ``S_*``) and ``rom`` (constants, layout ``R_*``, then the beta table
and the secant table), so one call per cycle does it all
(:class:`ecu.controller_compiled.HybridControllerCompiled` is the Python side).

Why int64 is enough (Python ints are unbounded, numba's int64 wraps). The inputs are
int16 (the CAN raw accelerations; checked here, a ValueError otherwise) and the constants
are held to the bounds of :func:`rom_bounds_ok` at construction; then every intermediate is
bounded as follows (``|v|, |vd|, |F| <= 2^31`` because each is saturated to int32):

- DC blocker: ``xs = x << 15``, ``|xs| <= 2^30``; ``alpha * (xs - dc)`` with
  ``alpha < 2^31``, ``|xs - dc| <= 2^31``: ``< 2^62``. ``dc`` moves towards ``xs`` by at most
  the distance (``alpha / 2^31 < 1``), so ``|dc| <= 2^30`` stays.
- leaky integrator: ``a * v + gain * h`` with ``a, gain <= 2^31 - 1`` and
  ``|v|, |h| <= 2^31``: ``<= 2^63 - 2^32``, plus ``2^30`` for the rounding: ``< 2^63``.
- forces: ``c * v`` with ``c <= 65535`` (EcuConfig) and ``|v| <= 2^31``: ``< 2^47``; the blend
  ``beta * F + (2^15 - beta) * F`` with ``0 <= beta <= 2^15``: ``<= 2^46``.
- shape: ``rate * |vd|`` with ``rate < 2^31`` (:func:`rom_bounds_ok`): ``< 2^62``; table
  interpolation ``< 2^30 * 2^19``; ``s * x < 2^30 * 12 * 2^24 < 2^58``.
- inverse: ``F << 30 <= 2^61`` (plus ``g / 2 < 2^30`` in the rounding division);
  ``1000 * (fg - a0)`` with ``|a0| < 2^40``: ``< 2^51``; ``|a1| < 2^40``.
- currents, slew and ramp: mA within 16 bits (EcuConfig); times: ns, ``t_ns`` an int64
  (the app's), ``age`` a difference of two of them; the valid-run counter counts cycles.

The scalar helpers are :mod:`ecu.fixed_point_nb` (numba twins of :mod:`ecu.fixed_point`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ecu.config import N_LEVELS
from ecu.controller import BETA_ONE_Q15, ControlMode
from ecu.damper_map import G_FRAC_BITS, X_FRAC_BITS, X_MAX, X_STEP_BITS
from ecu.fixed_point_nb import div, rshift_round, sat32

# --- state (RAM), int64 words
S_DC = 0            # 4 DC-blocker states (body front, body rear, wheel front, wheel rear)
S_V = 4             # 4 velocities Q7.24 in the same order
S_PREV = 8          # 2 previous currents [mA] (front, rear)
S_MODE = 10         # ControlMode value
S_HAS_VALID = 11    # 1 once a valid sample was seen (the pure _last_valid_t_ns is not None)
S_LAST_VALID_T = 12  # time of the last valid sample [ns]
S_VALID_RUN = 13    # consecutive valid samples
S_LAST_BETA = 14    # the schedule's last known-level beta, Q1.15
STATE_WORDS = 15

# --- constants (ROM), int64 words; the beta table (8) and the secant table follow
R_A, R_ALPHA, R_GAIN_AXLE, R_GAIN_BODY = 0, 1, 2, 3
R_C_SKY, R_C_GRD, R_C_MIN = 4, 5, 6
R_SLEW, R_FS_CURRENT, R_FS_HOLD_NS, R_FS_RAMP, R_RECOVER = 7, 8, 9, 10, 11
R_I_MIN, R_I_MAX, R_DEADBAND = 12, 13, 14
R_RATE_REB, R_A0_REB, R_A1_REB, R_RATE_CMP, R_A0_CMP, R_A1_CMP = 15, 16, 17, 18, 19, 20
R_BETA_UNKNOWN, R_HOLD = 21, 22
R_BETA_TABLE = 23   # N_LEVELS entries
R_SECANT = R_BETA_TABLE + N_LEVELS

# mode codes (ecu.controller.ControlMode)
NORMAL, HOLD, FAILSAFE, RECOVER, STARTUP = (int(m) for m in (ControlMode.NORMAL, ControlMode.HOLD,
                                                               ControlMode.FAILSAFE, ControlMode.RECOVER,
                                                               ControlMode.STARTUP))

_I16_MAX = (1 << 15) - 1
_I16_MIN = -(1 << 15)
_BETA_ONE = BETA_ONE_Q15
_X_MAX_Q24 = X_MAX << X_FRAC_BITS
_IDX_SHIFT = X_FRAC_BITS - X_STEP_BITS
_G_ONE = 1 << G_FRAC_BITS
_IDX_MASK = (1 << _IDX_SHIFT) - 1
#: bounds of :func:`rom_bounds_ok` (module docstring)
RATE_Q24_MAX = (1 << 31) - 1
FORCE_CONST_Q16_MAX = (1 << 40) - 1


def rom_bounds_ok(rate_q24: int, a0_q16: int, a1_q16: int) -> bool:
    """Whether one damper side's constants lie within the bounds the int64 proof uses."""
    return 0 <= rate_q24 <= RATE_Q24_MAX and abs(a0_q16) <= FORCE_CONST_Q16_MAX \
        and 0 < abs(a1_q16) <= FORCE_CONST_Q16_MAX


@njit(cache=True, nogil=True)
def _force(c, v):
    return sat32(rshift_round(c * v, 8))


@njit(cache=True, nogil=True)
def _hybrid_force(vb, vw, vd, beta, rom):
    if (vb >= 0 and vd >= 0) or (vb <= 0 and vd <= 0):
        f_sky = _force(rom[R_C_SKY], vb)
    else:
        f_sky = _force(rom[R_C_MIN], vd)
    if (vw >= 0 and vd <= 0) or (vw <= 0 and vd >= 0):
        f_grd = -_force(rom[R_C_GRD], vw)
    else:
        f_grd = _force(rom[R_C_MIN], vd)
    return sat32(rshift_round(beta * f_sky + (_BETA_ONE - beta) * f_grd, 15))


@njit(cache=True, nogil=True)
def _current(force, vd, rom):
    """(current mA, saturated) of :meth:`ecu.damper_map.InverseDamperMapQ.current_and_saturated_ma`."""
    avd = vd if vd >= 0 else -vd
    i_max = rom[R_I_MAX]
    if avd < rom[R_DEADBAND]:
        return i_max, False
    side = R_RATE_REB if vd > 0 else R_RATE_CMP
    x = rshift_round(rom[side] * avd, 24)
    if x >= _X_MAX_Q24:
        g = np.int64(_G_ONE)
    else:
        k = x >> _IDX_SHIFT
        frac = x & _IDX_MASK
        s0 = rom[R_SECANT + k]
        s = s0 + rshift_round((rom[R_SECANT + k + 1] - s0) * frac, _IDX_SHIFT)
        g = rshift_round(s * x, 24)
    if g <= 0:
        return i_max, False
    a0 = rom[side + 1]
    a1 = rom[side + 2]
    fg = sat32(div(force << G_FRAC_BITS, g, True))
    i_ma = div(1000 * (fg - a0), a1, True)
    if i_ma < rom[R_I_MIN]:
        return rom[R_I_MIN], True
    if i_ma > i_max:
        return i_max, i_ma > div(-1000 * a0, a1, True)
    return i_ma, False


@njit(cache=True, nogil=True)
def _slew(target, prev, slew):
    if target > prev + slew:
        return prev + slew
    if target < prev - slew:
        return prev - slew
    return target


@njit(cache=True, nogil=True)
def _estimate(state, rom, acc_axle_front, acc_axle_rear, acc_body_front, acc_body_rear):
    """:meth:`ecu.velocity_q31.VelocityEstimatorQ31.step` on ``state``."""
    alpha = rom[R_ALPHA]
    a = rom[R_A]
    for k in range(4):
        if k == 0:
            x, gain = acc_body_front, rom[R_GAIN_BODY]
        elif k == 1:
            x, gain = acc_body_rear, rom[R_GAIN_BODY]
        elif k == 2:
            x, gain = acc_axle_front, rom[R_GAIN_AXLE]
        else:
            x, gain = acc_axle_rear, rom[R_GAIN_AXLE]
        xs = x << 15
        dc = state[S_DC + k]
        if alpha != 0:
            dc = dc + rshift_round(alpha * (xs - dc), 31)
            state[S_DC + k] = dc
        h = sat32(xs - dc)
        state[S_V + k] = sat32(rshift_round(a * state[S_V + k] + gain * h, 31))


@njit(cache=True, nogil=True)
def controller_step(state, rom, t_ns, has_sample, acc_axle_front, acc_axle_rear, acc_body_front,
                    acc_body_rear, level):
    """One cycle of :meth:`ecu.controller.HybridControllerQ.step` on ``state``.

    Returns ``(i_front_ma, i_rear_ma, beta_q15, mode, level_unknown, current_limited,
    vb_front, vb_rear, vw_front, vw_rear, vd_front, vd_rear)``; the velocities are those of
    this cycle when ``has_sample`` (else zeros, and the caller reports none).
    """
    if has_sample:
        for x in (acc_axle_front, acc_axle_rear, acc_body_front, acc_body_rear):
            if x < _I16_MIN or x > _I16_MAX:
                raise ValueError("compiled controller: accelerations must be int16 raw values")
    # beta schedule (BetaScheduleQ.beta_q15)
    if 0 <= level < N_LEVELS:
        beta = rom[R_BETA_TABLE + level]
        state[S_LAST_BETA] = beta
        unknown = False
    else:
        beta = state[S_LAST_BETA] if rom[R_HOLD] != 0 else rom[R_BETA_UNKNOWN]
        unknown = True
    mode = state[S_MODE]
    limited = False
    fs_cur = rom[R_FS_CURRENT]
    ramp = rom[R_FS_RAMP]
    p0 = state[S_PREV]
    p1 = state[S_PREV + 1]
    vd0 = np.int64(0)
    vd1 = np.int64(0)
    if has_sample:
        _estimate(state, rom, acc_axle_front, acc_axle_rear, acc_body_front, acc_body_rear)
        vd0 = sat32(state[S_V] - state[S_V + 2])
        vd1 = sat32(state[S_V + 1] - state[S_V + 3])
        state[S_HAS_VALID] = 1
        state[S_LAST_VALID_T] = t_ns
        state[S_VALID_RUN] += 1
        if (mode == FAILSAFE or mode == RECOVER) and state[S_VALID_RUN] < rom[R_RECOVER]:
            mode = RECOVER
            o0 = _slew(fs_cur, p0, ramp)
            o1 = _slew(fs_cur, p1, ramp)
        else:
            mode = NORMAL
            slew = rom[R_SLEW]
            f0 = _hybrid_force(state[S_V], state[S_V + 2], vd0, beta, rom)
            t0, sat0 = _current(f0, vd0, rom)
            o0 = _slew(t0, p0, slew)
            f1 = _hybrid_force(state[S_V + 1], state[S_V + 3], vd1, beta, rom)
            t1, sat1 = _current(f1, vd1, rom)
            o1 = _slew(t1, p1, slew)
            limited = o0 != t0 or sat0 or o1 != t1 or sat1
    elif mode == STARTUP:
        o0 = _slew(fs_cur, p0, ramp)
        o1 = _slew(fs_cur, p1, ramp)
    else:
        state[S_VALID_RUN] = 0
        if (mode == NORMAL or mode == HOLD) and state[S_HAS_VALID] != 0 \
                and t_ns - state[S_LAST_VALID_T] <= rom[R_FS_HOLD_NS]:
            mode = HOLD
            o0 = p0
            o1 = p1
        else:
            if mode != FAILSAFE:
                for k in range(4):
                    state[S_V + k] = 0
            mode = FAILSAFE
            o0 = _slew(fs_cur, p0, ramp)
            o1 = _slew(fs_cur, p1, ramp)
    state[S_PREV] = o0
    state[S_PREV + 1] = o1
    state[S_MODE] = mode
    return (o0, o1, beta, mode, unknown, limited, state[S_V], state[S_V + 1], state[S_V + 2],
            state[S_V + 3], vd0, vd1)
