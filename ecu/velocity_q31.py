"""Velocity estimates from the accelerometer integers: leaky (band-limited) integrators.

An ECU has accelerometers only; the hybrid law needs the body-corner velocities
``y3_i'``, the wheel velocities ``y_i'`` and the damper velocities ``V_i = y3_i' - y_i'``
(docs/model.md#velocity-estimation). Each channel runs, once per control cycle ``dt``,

    DC blocker:      dc[k] = dc[k-1] + alpha*(x[k] - dc[k-1]);   h[k] = x[k] - dc[k]
    leaky integrator: v[k] = a*v[k-1] + dt*h[k]

with ``a = exp(-2*pi*f_c*dt)`` (corner ``f_c``, ~0.1-0.3 Hz) and
``alpha = 1 - exp(-2*pi*f_dc*dt)`` (``f_dc = 0`` switches the blocker off). The leak bounds
the drift of a pure integrator; the blocker removes an accelerometer offset that the leak
alone would turn into a constant velocity error of ``offset/(2*pi*f_c)``. Near the body
mode (1 Hz) the pair leads the true velocity by ~14 degrees at the defaults (0.2/0.05 Hz).

Start and restart. The ECU may start, and restarts after every failsafe, while the car is
moving. Everything starts at zero: the DC blockers at the offset a calibrated sensor has
(zero), the integrators at the mean velocity (zero). Seeding the blockers with the first
sample instead, as for a sensor at rest, takes one instantaneous acceleration on a moving
car (10-20 m/s^2 on a rough road, mostly wheel hop) for an offset, and the integrators turn
that into velocity errors of several m/s that decay over seconds: measured in closed loop,
the commands then sat at the hard end for 2-7 s after every start and recovery. From zero,
an offset ``b`` costs at most ``~0.5*b`` m/s (0.1 m/s for 0.2 m/s^2, peak after ~1.5 s)
while the blockers learn it, and a velocity ``v0`` at the restart decays with the leak's
time constant (0.8 s at 0.2 Hz). A restart after an outage (:meth:`VelocityEstimatorQ31.restart`)
zeroes the stale velocities but keeps the DC blockers: the offsets they have learned belong
to the sensors and do not change during an outage (with a 0.2 m/s^2 offset, restarting the
blockers too doubled the body-velocity error for seconds after a recovery). A start-up
schedule of faster leak corners was tried and not kept: it shortened the wheels' restart
error but distorted the body velocities (a 1.6 Hz leak halves and advances the 1 Hz body
mode), with no gain in comfort or in the time at the hard end.

Number formats (all state is int32, all products are formed in int64, as in C):

- accelerations in: the CAN raw integers, in the formats the DBC gives them
  (:data:`ACC_AXLE`, :data:`ACC_BODY`): axle LSB 2^-6 m/s^2 (Q9.6, +-512 m/s^2), body LSB
  2^-10 m/s^2 (Q5.10), int16;
- DC-blocker state and output: the input LSB times 2^-15 (axle Q9.21, body Q5.25), int32
  (the axle state must hold +-512 m/s^2; its rounding to 2^-21 m/s^2 costs ~3e-6 m/s against
  the float reference, tests/unit/test_velocity_q31.py);
- velocities out: Q7.24 m/s (LSB 2^-24 m/s = 6.0e-8 m/s, range +-128 m/s), int32;
- coefficients ``a``, ``alpha`` and the input gain ``dt * 2^(24 - f - 15)`` (f = 6 or 10)
  are Q31 (unsigned fractions < 1 held in int32).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dbc import MSG_ACCEL_AXLE, MSG_ACCEL_BODY
from dbc.signals import signal_spec
from ecu.fixed_point import INT32_MAX, INT32_MIN, rshift_round, sat_int32

#: Fractional bits of the velocity estimates (Q7.24 m/s).
VEL_FRAC_BITS = 24
#: Extra fractional bits of the DC-blocker state over the input LSB.
DC_EXTRA_BITS = 15
#: The CAN raw accelerations (front and rear share the format): LSB, fractional bits, range.
ACC_AXLE = signal_spec(MSG_ACCEL_AXLE, "AccAxleFront")
ACC_BODY = signal_spec(MSG_ACCEL_BODY, "AccBodyFront")
#: Channel order of :class:`VelocityEstimatorQ31`.
CHANNELS = ("body_front", "body_rear", "wheel_front", "wheel_rear")


def leak_coefficient_q31(corner_hz: float, cycle_s: float) -> int:
    """``a = exp(-2*pi*corner_hz*cycle_s)`` in Q31, rounded to nearest, at most 2^31 - 1."""
    return min(INT32_MAX, int(math.floor(math.exp(-2.0 * math.pi * corner_hz * cycle_s) * (1 << 31) + 0.5)))


def dc_block_coefficient_q31(corner_hz: float, cycle_s: float) -> int:
    """``alpha = 1 - exp(-2*pi*corner_hz*cycle_s)`` in Q31, rounded; 0 when ``corner_hz`` is 0."""
    if corner_hz <= 0.0:
        return 0
    return int(math.floor(-math.expm1(-2.0 * math.pi * corner_hz * cycle_s) * (1 << 31) + 0.5))


def input_gain_q31(cycle_s: float, acc_frac_bits: int) -> int:
    """Gain from the DC-blocker output (input LSB * 2^-15) to Q7.24 m/s per cycle, in Q31.

    ``gain = cycle_s * 2^(24 - acc_frac_bits - 15)``: 0.016 for the axle (Q9.6) and 0.001
    for the body (Q5.10) at 2 ms, held as ``round(gain * 2^31)`` (relative rounding error
    1e-8 for the axle, 2e-7 for the body).
    """
    gain = cycle_s * 2.0 ** (VEL_FRAC_BITS - acc_frac_bits - DC_EXTRA_BITS)
    out = int(math.floor(gain * (1 << 31) + 0.5))
    if not 0 < out <= INT32_MAX:
        raise ValueError(f"cycle_s={cycle_s} gives an input gain outside Q31")
    return out


def dc_block_step_q(x_raw: int, dc_q: int, alpha_q31: int) -> tuple[int, int]:
    """One DC-blocker step: returns ``(h_q, dc_q')`` in the input LSB * 2^-15.

    Scaling: ``x_raw`` (int16 CAN raw) is shifted up by 15 bits (exact, |x| < 2^30).
    ``dc' = dc + round(alpha_q31 * (x<<15 - dc) / 2^31)``; the product is int64
    (< 2^62), rounding is half up (add 2^30, arithmetic shift), ``dc'`` stays within the
    int32 range because it moves towards ``x<<15``. ``h = sat32(x<<15 - dc')``
    (saturates only if a +-full-scale step meets an opposite-full-scale state).
    With ``alpha_q31 == 0`` the blocker is off: ``dc`` stays 0 and ``h = x<<15``.
    """
    xs = x_raw << DC_EXTRA_BITS
    if alpha_q31:
        dc_q = dc_q + rshift_round(alpha_q31 * (xs - dc_q), 31)
    return sat_int32(xs - dc_q), dc_q


def leaky_integrator_step_q7_24(v_q7_24: int, h_q: int, a_q31: int, gain_q31: int) -> int:
    """One leaky-integrator step: ``v' = a*v + gain*h`` in Q7.24 m/s.

    Scaling: both products are int64 with 62 fractional-plus-integer bits at most
    (``a_q31 * v`` < 2^62, ``gain_q31 * h`` < 2^57: gain < 2^26 for the Q9.6 axle at 2 ms,
    |h| <= 2^31), summed in int64 (no overflow),
    rounded half up once (add 2^30, arithmetic shift by 31) and saturated to int32
    (+-128 m/s; reached only with a pathological input).
    """
    return sat_int32(rshift_round(a_q31 * v_q7_24 + gain_q31 * h_q, 31))


@dataclass(frozen=True)
class VelocityCoefficientsQ31:
    """The Q31 coefficients of the four channels (ROM in a C port).

    Attributes
    ----------
    a_q31 : int
        Leak coefficient, the same for every channel.
    alpha_q31 : int
        DC-blocker coefficient (0: off).
    gain_axle_q31, gain_body_q31 : int
        Input gains for the Q9.6 axle and the Q5.10 body accelerations.
    """

    a_q31: int
    alpha_q31: int
    gain_axle_q31: int
    gain_body_q31: int

    @classmethod
    def design(cls, *, corner_hz: float, dc_block_hz: float, cycle_s: float) -> "VelocityCoefficientsQ31":
        """Coefficients for an integrator corner, a DC-blocker corner (0 = off) and a cycle [s]."""
        return cls(a_q31=leak_coefficient_q31(corner_hz, cycle_s),
                   alpha_q31=dc_block_coefficient_q31(dc_block_hz, cycle_s),
                   gain_axle_q31=input_gain_q31(cycle_s, ACC_AXLE.frac_bits),
                   gain_body_q31=input_gain_q31(cycle_s, ACC_BODY.frac_bits))


@dataclass(frozen=True)
class CornerVelocitiesQ7_24:
    """Velocity estimates of one cycle, Q7.24 m/s (positive up / extension).

    ``vb_*`` body above the axle (``y3_i'``), ``vw_*`` wheel (``y_i'``), ``vd_*`` damper
    (``V_i = y3_i' - y_i'``, saturated to int32).
    """

    vb_front: int
    vb_rear: int
    vw_front: int
    vw_rear: int
    vd_front: int
    vd_rear: int


_VEL_FIELDS = ("vb_front", "vb_rear", "vw_front", "vw_rear", "vd_front", "vd_rear")
_ROUND_31 = 1 << 30  # half of 2^31: rshift_round(x, 31) == (x + _ROUND_31) >> 31


def corner_velocities(values) -> CornerVelocitiesQ7_24:
    """A :class:`CornerVelocitiesQ7_24` of six integers in field order, made fast.

    A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__`` (about
    2 us for this one); the instance's fields are set at once instead: the same object
    (equality, repr, ``dataclasses`` functions). Once per control cycle on both kernel paths.
    """
    v = object.__new__(CornerVelocitiesQ7_24)
    v.__dict__.update(zip(_VEL_FIELDS, values))
    return v


class VelocityEstimatorQ31:
    """Four leaky integrators (body front/rear, wheel front/rear) with DC blockers.

    After :meth:`reset` the DC blockers and the integrators start from zero; :meth:`restart`
    zeroes the integrators only (the module docstring says why).

    Parameters
    ----------
    coeffs : VelocityCoefficientsQ31
    """

    #: int32 state words: per channel one velocity and one DC-blocker state.
    STATE_WORDS = 2 * len(CHANNELS)

    def __init__(self, coeffs: VelocityCoefficientsQ31) -> None:
        self.coeffs = coeffs
        self.reset()

    def reset(self) -> None:
        """Power-on state: velocities and DC blockers 0."""
        self._dc = [0, 0, 0, 0]
        self.restart()

    def restart(self) -> None:
        """After an outage: velocities 0 (they are stale), the learned DC-blocker offsets kept."""
        self._v = [0, 0, 0, 0]

    def step(self, acc_axle_front_q9_6: int, acc_axle_rear_q9_6: int,
             acc_body_front_q5_10: int, acc_body_rear_q5_10: int) -> CornerVelocitiesQ7_24:
        """Advance one control cycle with the raw CAN accelerations; return the estimates.

        Parameters
        ----------
        acc_axle_front_q9_6, acc_axle_rear_q9_6 : int
            Axle accelerations, raw int16, LSB 2^-6 m/s^2.
        acc_body_front_q5_10, acc_body_rear_q5_10 : int
            Body accelerations above the axles, raw int16, LSB 2^-10 m/s^2.
        """
        c = self.coeffs
        xs = (acc_body_front_q5_10, acc_body_rear_q5_10, acc_axle_front_q9_6, acc_axle_rear_q9_6)
        gains = (c.gain_body_q31, c.gain_body_q31, c.gain_axle_q31, c.gain_axle_q31)
        v = self._v
        dc = self._dc
        alpha, a = c.alpha_q31, c.a_q31
        for k in range(4):
            # dc_block_step_q then leaky_integrator_step_q7_24 (the reference functions above,
            # tests/unit/test_velocity_q31.py), inlined: their rshift_round by 31 and sat_int32
            x = xs[k] << DC_EXTRA_BITS
            d = dc[k]
            if alpha:
                d += (alpha * (x - d) + _ROUND_31) >> 31
                dc[k] = d
            h = x - d
            h = INT32_MAX if h > INT32_MAX else INT32_MIN if h < INT32_MIN else h
            y = (a * v[k] + gains[k] * h + _ROUND_31) >> 31
            v[k] = INT32_MAX if y > INT32_MAX else INT32_MIN if y < INT32_MIN else y
        return corner_velocities((v[0], v[1], v[2], v[3], sat_int32(v[0] - v[2]), sat_int32(v[1] - v[3])))

    def memory_bytes(self) -> dict[str, int]:
        """Bytes a C port needs: RAM = int32 state, ROM = four int32 coefficients."""
        return {"ram": 4 * self.STATE_WORDS, "rom": 4 * 4}
