"""Hybrid skyhook/groundhook controller in integers, with beta schedule, limits and failsafe.

Per corner i (front, rear), every control cycle (docs/model.md#hybrid-law):

    skyhook:    F_sky = c_sky*y3_i'  if y3_i'*V_i >= 0  else c_min*V_i
    groundhook: F_grd = -c_grd*y_i'  if y_i'*V_i <= 0   else c_min*V_i
    hybrid:     F_d = beta*F_sky + (1 - beta)*F_grd
    current = slew(clip(inverse_map(F_d, V_i)))

The velocities come from :class:`ecu.velocity_q31.VelocityEstimatorQ31`, the inverse map
from :class:`ecu.damper_map.InverseDamperMapQ`, beta from the level table of
:class:`ecu.config.EcuConfig`. The output is integer mA, the unit of ECU_DamperCmd.

Failsafe (docs/design.md#ecu): a cycle without a valid sensor sample holds the last current
for ``failsafe_hold_ns`` after the last valid sample ("inputs degraded"); after that the
currents ramp at ``failsafe_ramp_ma_per_cycle`` to ``failsafe_current_ma`` (medium-hard:
low current = hard) and the failsafe bit is set, and the velocity estimator restarts (its
stale velocities from zero, its learned sensor offsets kept:
:meth:`ecu.velocity_q31.VelocityEstimatorQ31.restart`), so the law it returns to has
settled estimates within about a second instead of locking the dampers hard.
The controller recovers by itself after ``recover_cycles`` consecutive valid samples, then
slews from the failsafe current back to the control law.

Start-up is not a fault: from reset until the first valid sample the mode is STARTUP, the
command is the failsafe current (the safe medium-hard value) but the failsafe bit is
clear (the E2E receivers need a few frames before their window is valid; a clean run
must report no failsafe). The first valid sample goes straight to NORMAL, slewing from
the failsafe current to the law. Once a valid sample has been seen, a loss goes
HOLD -> FAILSAFE -> RECOVER as above.

Number formats: velocities Q7.24 m/s, forces Q15.16 N, beta Q1.15 (1.0 = 32768, held in
int32), damping constants integer N s/m, currents integer mA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

from ecu.config import N_LEVELS, EcuConfig
from ecu.damper_map import InverseDamperMapQ
from ecu.fixed_point import INT32_MAX, INT32_MIN
from ecu.velocity_q31 import CornerVelocitiesQ7_24, VelocityCoefficientsQ31, VelocityEstimatorQ31

BETA_ONE_Q15 = 1 << 15
#: Velocity (Q7.24) times damping (N s/m) gives Q.24 N; forces are Q15.16 N.
_FORCE_SHIFT = 24 - 16
_FORCE_HALF, _BLEND_HALF = 1 << (_FORCE_SHIFT - 1), 1 << 14  # rshift_round(x, n) == (x + half) >> n


def beta_to_q15(beta: float) -> int:
    """Beta in [0, 1] as Q1.15 (1.0 = 32768), rounded to nearest."""
    return int(math.floor(min(1.0, max(0.0, beta)) * BETA_ONE_Q15 + 0.5))


def damping_force_q15_16(c_nspm: int, v_q7_24: int) -> int:
    """``c*v`` in Q15.16 N: int64 product (< 2^47) rounded half up by 8 bits, saturated to int32."""
    y = (c_nspm * v_q7_24 + _FORCE_HALF) >> _FORCE_SHIFT  # rshift_round, inlined (twice per corner)
    return INT32_MAX if y > INT32_MAX else INT32_MIN if y < INT32_MIN else y  # sat_int32


def hybrid_force_q15_16(vb_q7_24: int, vw_q7_24: int, vd_q7_24: int, beta_q15: int,
                        c_sky_nspm: int, c_grd_nspm: int, c_min_nspm: int) -> int:
    """Hybrid skyhook/groundhook force of one corner [Q15.16 N] (docs/model.md#hybrid-law).

    The sign tests ``y3'*V >= 0`` and ``y'*V <= 0`` are done on signs (no product).
    Scaling and rounding: each branch force by :func:`damping_force_q15_16`; the blend
    ``(beta*F_sky + (32768 - beta)*F_grd) >> 15`` in int64 (< 2^48), rounded half up,
    saturated to int32.
    """
    if (vb_q7_24 >= 0 and vd_q7_24 >= 0) or (vb_q7_24 <= 0 and vd_q7_24 <= 0):
        f_sky = damping_force_q15_16(c_sky_nspm, vb_q7_24)
    else:
        f_sky = damping_force_q15_16(c_min_nspm, vd_q7_24)
    if (vw_q7_24 >= 0 and vd_q7_24 <= 0) or (vw_q7_24 <= 0 and vd_q7_24 >= 0):
        f_grd = -damping_force_q15_16(c_grd_nspm, vw_q7_24)
    else:
        f_grd = damping_force_q15_16(c_min_nspm, vd_q7_24)
    y = (beta_q15 * f_sky + (BETA_ONE_Q15 - beta_q15) * f_grd + _BLEND_HALF) >> 15  # rshift_round, inlined
    return INT32_MAX if y > INT32_MAX else INT32_MIN if y < INT32_MIN else y  # sat_int32


def slew_limit_ma(target_ma: int, prev_ma: int, slew_ma: int) -> int:
    """``target`` clamped to ``[prev - slew, prev + slew]`` (integers, exact)."""
    if target_ma > prev_ma + slew_ma:
        return prev_ma + slew_ma
    if target_ma < prev_ma - slew_ma:
        return prev_ma - slew_ma
    return target_ma


class SensorSampleQ(NamedTuple):
    """One control cycle's accelerations as CAN raw integers (positive up).

    ``acc_axle_*_q9_6``: LSB 2^-6 m/s^2; ``acc_body_*_q5_10``: LSB 2^-10 m/s^2 (above the axles).
    """

    acc_axle_front_q9_6: int
    acc_axle_rear_q9_6: int
    acc_body_front_q5_10: int
    acc_body_rear_q5_10: int


def control_output(**fields) -> "ControlOutputQ":
    """A :class:`ControlOutputQ` of all its fields by name, made fast (as
    :func:`ecu.velocity_q31.corner_velocities`: the frozen dataclass's fields set at once,
    the same object). Once per control cycle on both kernel paths."""
    o = object.__new__(ControlOutputQ)
    o.__dict__.update(fields)
    return o


class ControlMode(IntEnum):
    """Failsafe state of :class:`HybridControllerQ`."""

    NORMAL = 0      #: control law active
    HOLD = 1        #: sample missing, last current held (inputs degraded)
    FAILSAFE = 2    #: ramping to / holding the failsafe current
    RECOVER = 3     #: valid samples again, estimator settling, still on the failsafe current
    STARTUP = 4     #: no valid sample since reset yet: failsafe current, failsafe bit clear


@dataclass(frozen=True)
class ControlOutputQ:
    """One cycle's command and status.

    Attributes
    ----------
    i_front_ma, i_rear_ma : int
        Commanded currents [mA].
    beta_q15 : int
        Beta in use, Q1.15.
    mode : ControlMode
    failsafe_active : bool
        CmdStatus bit0 / FaultBits bit3: failsafe current commanded or being ramped to after
        a loss of valid samples (FAILSAFE, RECOVER); clear in STARTUP, which commands the
        failsafe current before the first valid sample since reset.
    level_unknown : bool
        CmdStatus bit1: no confirmed level this cycle (beta from the unknown policy).
    inputs_degraded : bool
        CmdStatus bit2: this cycle had no valid sample.
    current_limited : bool
        CmdStatus bit3: on a corner this cycle the slew limit was active or the force
        request genuinely saturated (the unclipped inverse-map current below
        ``current_min_ma`` or beyond the zero-force current, see
        :meth:`ecu.damper_map.InverseDamperMapQ.current_and_saturated_ma`); a soft request
        ending at ``current_max_ma`` (physics, the designed soft end) does not set it.
    velocities : CornerVelocitiesQ7_24 or None
        The estimates of this cycle (None when the estimator did not run).
    """

    i_front_ma: int
    i_rear_ma: int
    beta_q15: int
    mode: ControlMode
    failsafe_active: bool
    level_unknown: bool
    inputs_degraded: bool
    current_limited: bool
    velocities: CornerVelocitiesQ7_24 | None = None

    @property
    def cmd_status(self) -> int:
        """The ECU_DamperCmd.CmdStatus bit list."""
        return (int(self.failsafe_active) | int(self.level_unknown) << 1
                | int(self.inputs_degraded) << 2 | int(self.current_limited) << 3)


class BetaScheduleQ:
    """Level -> beta (Q1.15) with the unknown-level policy of :class:`EcuConfig`."""

    def __init__(self, config: EcuConfig) -> None:
        self.table_q15 = tuple(beta_to_q15(b) for b in config.beta_by_level)
        self.unknown_q15 = beta_to_q15(config.beta_unknown)
        self.hold = config.hold_beta_on_unknown
        self.reset()

    def reset(self) -> None:
        self._last_q15 = self.unknown_q15

    def beta_q15(self, level: int) -> tuple[int, bool]:
        """Return ``(beta_q15, level_unknown)`` for a level code (0..7 known, anything else unknown)."""
        if 0 <= level < N_LEVELS:
            self._last_q15 = self.table_q15[level]
            return self._last_q15, False
        return (self._last_q15 if self.hold else self.unknown_q15), True


class HybridControllerQ:
    """The integer control path of both corners: estimator, law, map, limits, failsafe.

    Parameters
    ----------
    config : EcuConfig
    """

    def __init__(self, config: EcuConfig) -> None:
        self.config = config
        self.coeffs = VelocityCoefficientsQ31.design(corner_hz=config.velocity_corner_hz,
                                                     dc_block_hz=config.velocity_dc_block_hz,
                                                     cycle_s=config.cycle_s)
        self.estimator = VelocityEstimatorQ31(self.coeffs)
        self.damper_map = InverseDamperMapQ(config)
        self.schedule = BetaScheduleQ(config)
        self.reset()

    def reset(self) -> None:
        """Start state: STARTUP, estimator at rest, currents at the failsafe (medium-hard) value."""
        self.estimator.reset()
        self.schedule.reset()
        fs = self.config.failsafe_current_ma
        self._prev_ma = [fs, fs]
        self._mode = ControlMode.STARTUP
        self._last_valid_t_ns: int | None = None
        self._valid_run = 0

    @property
    def mode(self) -> ControlMode:
        return self._mode

    def _law(self, v: CornerVelocitiesQ7_24, beta_q15: int) -> tuple[list[int], bool]:
        c = self.config
        limited = False
        out = []
        for k, (vb, vw, vd) in enumerate(((v.vb_front, v.vw_front, v.vd_front),
                                          (v.vb_rear, v.vw_rear, v.vd_rear))):
            f = hybrid_force_q15_16(vb, vw, vd, beta_q15, c.c_sky_nspm, c.c_grd_nspm, c.c_min_nspm)
            target, saturated = self.damper_map.current_and_saturated_ma(f, vd)
            i = slew_limit_ma(target, self._prev_ma[k], c.slew_ma_per_cycle)
            # not "target at a range end": every soft request ends at i_max by physics
            limited = limited or i != target or saturated
            out.append(i)
        return out, limited

    def _ramp_to_failsafe(self) -> list[int]:
        c = self.config
        return [slew_limit_ma(c.failsafe_current_ma, p, c.failsafe_ramp_ma_per_cycle) for p in self._prev_ma]

    def step(self, t_ns: int, sample: SensorSampleQ | None, level: int) -> ControlOutputQ:
        """One control cycle at time ``t_ns`` [ns].

        Parameters
        ----------
        t_ns : int
            Time of the cycle (the node's or the plant's clock), non-decreasing.
        sample : SensorSampleQ or None
            This cycle's valid accelerations, or None when the cycle has no valid sample
            (frame missing, stale, failed E2E or out of range: the app decides).
        level : int
            Confirmed road level code (0..7 = A..H, 15 or anything else = unknown).

        Returns
        -------
        ControlOutputQ
        """
        c = self.config
        beta_q15, unknown = self.schedule.beta_q15(level)
        v = None
        limited = False
        if sample is not None:
            v = self.estimator.step(*sample)
            self._last_valid_t_ns = t_ns
            self._valid_run += 1
            if self._mode in (ControlMode.FAILSAFE, ControlMode.RECOVER) and self._valid_run < c.recover_cycles:
                self._mode = ControlMode.RECOVER
                out = self._ramp_to_failsafe()
            else:
                self._mode = ControlMode.NORMAL
                out, limited = self._law(v, beta_q15)
        elif self._mode is ControlMode.STARTUP:
            # no valid sample since reset: not a fault, the failsafe current without its bit
            out = self._ramp_to_failsafe()
        else:
            self._valid_run = 0
            age = None if self._last_valid_t_ns is None else t_ns - self._last_valid_t_ns
            if self._mode in (ControlMode.NORMAL, ControlMode.HOLD) and age is not None \
                    and age <= c.failsafe_hold_ns:
                self._mode = ControlMode.HOLD
                out = list(self._prev_ma)
            else:
                if self._mode != ControlMode.FAILSAFE:
                    # The integrators are stale after an outage: restart them from rest; the
                    # learned sensor offsets stay valid.
                    self.estimator.restart()
                self._mode = ControlMode.FAILSAFE
                out = self._ramp_to_failsafe()
        self._prev_ma = out
        fs = self._mode in (ControlMode.FAILSAFE, ControlMode.RECOVER)
        return control_output(i_front_ma=out[0], i_rear_ma=out[1], beta_q15=beta_q15, mode=self._mode,
                              failsafe_active=fs, level_unknown=unknown,
                              inputs_degraded=sample is None, current_limited=limited, velocities=v)

    def memory_bytes(self) -> dict[str, int]:
        """Bytes a C port needs, by the C types of the state and tables.

        RAM: estimator state, two int16 previous currents, mode (uint8), last valid time
        (int64), valid-run counter (uint16), last beta (int32). ROM: velocity coefficients,
        damper map table and constants, beta table (8 x int32 + unknown), limits and
        timings of the config used on the path (12 x int32).
        """
        est = self.estimator.memory_bytes()
        dmap = self.damper_map.memory_bytes()
        ram = est["ram"] + 2 * 2 + 1 + 8 + 2 + 4
        rom = est["rom"] + dmap["rom"] + 4 * (N_LEVELS + 1) + 4 * 12
        return {"ram": ram, "rom": rom}
