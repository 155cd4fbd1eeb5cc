"""The compiled controller: :class:`ecu.controller.HybridControllerQ` with its whole cycle
in one numba call (:func:`ecu.controller_kernel.controller_step`).

Same constructor, API and outputs as the pure class, which stays the reference: the
constants come from the same objects (:class:`ecu.velocity_q31.VelocityCoefficientsQ31`,
:class:`ecu.damper_map.InverseDamperMapQ`, :class:`ecu.controller.BetaScheduleQ`), copied
once into an int64 ROM array; the state (estimator, previous currents, failsafe state
machine, the schedule's held beta) lives in an int64 RAM array. Tests hold both classes to
the same integers cycle by cycle (tests/unit/test_controller_compiled.py).

Building one imports numba and compiles (or loads from numba's cache) the kernel, and runs
one warm-up cycle on a scratch state, so no compile lands inside a timed cycle.
"""

from __future__ import annotations

import numpy as np

from ecu.config import N_LEVELS, EcuConfig
from ecu.controller import (BetaScheduleQ, ControlMode, ControlOutputQ, HybridControllerQ, SensorSampleQ,
                            control_output)
from ecu.damper_map import InverseDamperMapQ
from ecu.errors import ConfigError
from ecu.velocity_q31 import VelocityCoefficientsQ31, corner_velocities

_MODES = tuple(ControlMode)


def compiled_bounds_ok(config: EcuConfig) -> bool:
    """Whether ``config``'s damper constants lie within the int64 proof's bounds
    (:func:`ecu.controller_kernel.rom_bounds_ok`; the defaults are far inside)."""
    from ecu.controller_kernel import rom_bounds_ok

    m = InverseDamperMapQ(config)
    return all(rom_bounds_ok(s.rate_q24, s.a0_q16, s.a1_q16) for s in (m.rebound, m.compression))


def build_rom(config: EcuConfig) -> np.ndarray:
    """The kernel's constants (layout ``R_*`` of :mod:`ecu.controller_kernel`) for ``config``.

    Raises
    ------
    ConfigError
        A damper constant outside the bounds the compiled kernel's int64 arithmetic is
        proven for (use the pure kernels for such a configuration).
    """
    from ecu import controller_kernel as k

    c = config
    coeffs = VelocityCoefficientsQ31.design(corner_hz=c.velocity_corner_hz, dc_block_hz=c.velocity_dc_block_hz,
                                            cycle_s=c.cycle_s)
    dmap = InverseDamperMapQ(c)
    sched = BetaScheduleQ(c)
    for s in (dmap.rebound, dmap.compression):
        if not k.rom_bounds_ok(s.rate_q24, s.a0_q16, s.a1_q16):
            raise ConfigError(f"the compiled controller needs damper constants within its int64 bounds "
                              f"(rate_q24 {s.rate_q24}, a0_q16 {s.a0_q16}, a1_q16 {s.a1_q16}); "
                              f"use --kernels pure")
    head = [0] * k.R_BETA_TABLE
    for idx, value in ((k.R_A, coeffs.a_q31), (k.R_ALPHA, coeffs.alpha_q31), (k.R_GAIN_AXLE, coeffs.gain_axle_q31),
                       (k.R_GAIN_BODY, coeffs.gain_body_q31), (k.R_C_SKY, c.c_sky_nspm), (k.R_C_GRD, c.c_grd_nspm),
                       (k.R_C_MIN, c.c_min_nspm), (k.R_SLEW, c.slew_ma_per_cycle),
                       (k.R_FS_CURRENT, c.failsafe_current_ma), (k.R_FS_HOLD_NS, c.failsafe_hold_ns),
                       (k.R_FS_RAMP, c.failsafe_ramp_ma_per_cycle), (k.R_RECOVER, c.recover_cycles),
                       (k.R_I_MIN, dmap.current_min_ma), (k.R_I_MAX, dmap.current_max_ma),
                       (k.R_DEADBAND, dmap.deadband_q7_24),
                       (k.R_RATE_REB, dmap.rebound.rate_q24), (k.R_A0_REB, dmap.rebound.a0_q16),
                       (k.R_A1_REB, dmap.rebound.a1_q16), (k.R_RATE_CMP, dmap.compression.rate_q24),
                       (k.R_A0_CMP, dmap.compression.a0_q16), (k.R_A1_CMP, dmap.compression.a1_q16),
                       (k.R_BETA_UNKNOWN, sched.unknown_q15), (k.R_HOLD, int(sched.hold))):
        head[idx] = value
    return np.array(head + list(sched.table_q15) + list(dmap.table_q30), dtype=np.int64)


class _ScheduleView:
    """``controller.schedule`` of the compiled controller: :meth:`BetaScheduleQ.beta_q15` on
    the kernel's state (the app asks it for the unknown level's beta before the first cycle)."""

    def __init__(self, owner: "HybridControllerCompiled") -> None:
        self._owner = owner

    def beta_q15(self, level: int) -> tuple[int, bool]:
        from ecu import controller_kernel as k

        o = self._owner
        if 0 <= level < N_LEVELS:
            beta = int(o._rom[k.R_BETA_TABLE + level])
            o._state[k.S_LAST_BETA] = beta
            return beta, False
        if o._rom[k.R_HOLD]:
            return int(o._state[k.S_LAST_BETA]), True
        return int(o._rom[k.R_BETA_UNKNOWN]), True


class HybridControllerCompiled:
    """:class:`ecu.controller.HybridControllerQ` as one compiled call per cycle (module docstring).

    Parameters
    ----------
    config : EcuConfig

    Raises
    ------
    ConfigError
        The configuration's damper constants lie outside the compiled kernel's bounds.
    ImportError
        numba is missing (the app checks this first and raises its own error).
    """

    def __init__(self, config: EcuConfig) -> None:
        from ecu import controller_kernel as k

        self.config = config
        self._k = k
        self._step = k.controller_step
        self._rom = build_rom(config)
        self._state = np.zeros(k.STATE_WORDS, dtype=np.int64)
        self.schedule = _ScheduleView(self)
        self.warm_up()
        self.reset()

    def warm_up(self) -> None:
        """Compile (or load) the kernel for the argument types of :meth:`step`, on scratch state."""
        scratch = np.zeros_like(self._state)
        for has in (True, False):
            self._step(scratch, self._rom, 0, has, 0, 0, 0, 0, 0)

    def reset(self) -> None:
        """Start state: STARTUP, estimator at rest, currents at the failsafe value (as the pure class)."""
        k = self._k
        st = self._state
        st[:] = 0
        st[k.S_PREV] = st[k.S_PREV + 1] = self.config.failsafe_current_ma
        st[k.S_MODE] = int(ControlMode.STARTUP)
        st[k.S_LAST_BETA] = self._rom[k.R_BETA_UNKNOWN]
        self._mode = ControlMode.STARTUP

    @property
    def mode(self) -> ControlMode:
        return self._mode

    def step(self, t_ns: int, sample: SensorSampleQ | None, level: int) -> ControlOutputQ:
        """One control cycle (:meth:`ecu.controller.HybridControllerQ.step`)."""
        if sample is None:
            r = self._step(self._state, self._rom, t_ns, False, 0, 0, 0, 0, level)
            v = None
        else:
            r = self._step(self._state, self._rom, t_ns, True, sample[0], sample[1], sample[2], sample[3], level)
            v = corner_velocities(r[6:12])
        mode = _MODES[r[3]]
        self._mode = mode
        return control_output(i_front_ma=r[0], i_rear_ma=r[1], beta_q15=r[2], mode=mode,
                              failsafe_active=mode is ControlMode.FAILSAFE or mode is ControlMode.RECOVER,
                              level_unknown=r[4], inputs_degraded=sample is None, current_limited=r[5],
                              velocities=v)

    def memory_bytes(self) -> dict[str, int]:
        """The C port's bytes: the pure class's accounting (the same state and tables)."""
        return HybridControllerQ(self.config).memory_bytes()
