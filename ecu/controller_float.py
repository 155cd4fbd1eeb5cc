"""Float reference of the ECU control path, for back-to-back tests of the integer path.

Same structure as :mod:`ecu.velocity_q31`, :mod:`ecu.damper_map` and :mod:`ecu.controller`
(DC blocker, leaky integrator, hybrid law, inverse map with deadband and range, slew limit,
command rounded to integer mA), but in double precision with the exact coefficients and the
exact damper shape ``-expm1(-x)`` instead of the table. The failsafe state machine is
integer logic with no numeric content and is not duplicated here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ecu.config import N_LEVELS, EcuConfig
from ecu.velocity_q31 import ACC_AXLE, ACC_BODY


@dataclass(frozen=True)
class CornerVelocitiesFloat:
    """Velocity estimates [m/s]: body ``vb_*``, wheel ``vw_*``, damper ``vd_* = vb - vw``."""

    vb_front: float
    vb_rear: float
    vw_front: float
    vw_rear: float
    vd_front: float
    vd_rear: float


class VelocityEstimatorFloat:
    """Float twin of :class:`ecu.velocity_q31.VelocityEstimatorQ31` (inputs in m/s^2).

    The same start and restart: DC blockers and velocities from zero; :meth:`restart` zeroes
    the velocities and keeps the DC blockers.
    """

    def __init__(self, *, corner_hz: float, dc_block_hz: float, cycle_s: float) -> None:
        self.a = math.exp(-2.0 * math.pi * corner_hz * cycle_s)
        self.alpha = -math.expm1(-2.0 * math.pi * dc_block_hz * cycle_s) if dc_block_hz > 0.0 else 0.0
        self.dt = cycle_s
        self.reset()

    def reset(self) -> None:
        self._dc = np.zeros(4)
        self.restart()

    def restart(self) -> None:
        self._v = np.zeros(4)

    def step(self, acc_axle_front_mps2: float, acc_axle_rear_mps2: float,
             acc_body_front_mps2: float, acc_body_rear_mps2: float) -> CornerVelocitiesFloat:
        x = np.array([acc_body_front_mps2, acc_body_rear_mps2, acc_axle_front_mps2, acc_axle_rear_mps2])
        if self.alpha:
            self._dc = self._dc + self.alpha * (x - self._dc)
        self._v = self.a * self._v + self.dt * (x - self._dc)
        v = self._v
        return CornerVelocitiesFloat(vb_front=v[0], vb_rear=v[1], vw_front=v[2], vw_rear=v[3],
                                     vd_front=v[0] - v[2], vd_rear=v[1] - v[3])


def hybrid_force_n(vb_mps: float, vw_mps: float, vd_mps: float, beta: float,
                   c_sky_nspm: float, c_grd_nspm: float, c_min_nspm: float) -> float:
    """Hybrid skyhook/groundhook force [N] of one corner (docs/model.md#hybrid-law)."""
    f_sky = c_sky_nspm * vb_mps if vb_mps * vd_mps >= 0.0 else c_min_nspm * vd_mps
    f_grd = -c_grd_nspm * vw_mps if vw_mps * vd_mps <= 0.0 else c_min_nspm * vd_mps
    return beta * f_sky + (1.0 - beta) * f_grd


def inverse_current_ma(force_n: float, vd_mps: float, config: EcuConfig) -> float:
    """Exact inverse damper map [mA, unrounded]: ``clip((F/g - a0s)/a1s)``, soft end in the deadband."""
    c = config
    if abs(vd_mps) < c.damper_deadband_mps or vd_mps == 0.0:
        return float(c.current_max_ma)
    if vd_mps > 0.0:
        g = -math.expm1(-c.damper_b0p * vd_mps / c.damper_v0p_mps)
        a0, a1 = c.damper_a0p_n, c.damper_a1p_n_per_a
    else:
        g = -math.expm1(c.damper_b0m * vd_mps / c.damper_v0m_mps)
        a0, a1 = c.damper_a0m_n, c.damper_a1m_n_per_a
    i_ma = 1000.0 * (force_n / g - a0) / a1
    return min(float(c.current_max_ma), max(float(c.current_min_ma), i_ma))


def round_ma(i_ma: float) -> int:
    """Round to integer mA, halves away from zero (as the integer path's division)."""
    return int(math.copysign(math.floor(abs(i_ma) + 0.5), i_ma))


class HybridControllerFloat:
    """Float reference of the control path (no failsafe): estimator, law, map, range, slew.

    The previous command used by the slew limit is the integer mA that was sent, as in a
    float ECU that must put an integer on the bus.
    """

    def __init__(self, config: EcuConfig) -> None:
        self.config = config
        self.estimator = VelocityEstimatorFloat(corner_hz=config.velocity_corner_hz,
                                                dc_block_hz=config.velocity_dc_block_hz,
                                                cycle_s=config.cycle_s)
        self.reset()

    def reset(self) -> None:
        self.estimator.reset()
        fs = self.config.failsafe_current_ma
        self._prev_ma = [fs, fs]
        self._beta = self.config.beta_unknown

    def beta(self, level: int) -> float:
        """Beta for a level code with the same unknown policy as the integer schedule."""
        c = self.config
        if 0 <= level < N_LEVELS:
            self._beta = c.beta_by_level[level]
            return self._beta
        return self._beta if c.hold_beta_on_unknown else c.beta_unknown

    def step_raw(self, acc_axle_front_q9_6: int, acc_axle_rear_q9_6: int,
                 acc_body_front_q5_10: int, acc_body_rear_q5_10: int, level: int) -> tuple[int, int]:
        """One cycle from the CAN raw integers; returns the commanded currents [mA]."""
        ax, bd = ACC_AXLE.lsb, ACC_BODY.lsb  # the DBC factors [m/s^2 per count]
        v = self.estimator.step(acc_axle_front_q9_6 * ax, acc_axle_rear_q9_6 * ax,
                                acc_body_front_q5_10 * bd, acc_body_rear_q5_10 * bd)
        return self.command(v, self.beta(level))

    def command(self, v: CornerVelocitiesFloat, beta: float) -> tuple[int, int]:
        """Law, map, range and slew for given velocity estimates; returns currents [mA]."""
        c = self.config
        out = []
        for k, (vb, vw, vd) in enumerate(((v.vb_front, v.vw_front, v.vd_front),
                                          (v.vb_rear, v.vw_rear, v.vd_rear))):
            f = hybrid_force_n(vb, vw, vd, beta, c.c_sky_nspm, c.c_grd_nspm, c.c_min_nspm)
            target = round_ma(inverse_current_ma(f, vd, c))
            p = self._prev_ma[k]
            out.append(min(p + c.slew_ma_per_cycle, max(p - c.slew_ma_per_cycle, target)))
        self._prev_ma = out
        return out[0], out[1]
