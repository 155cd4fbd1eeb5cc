"""Integer hybrid controller: law, beta schedule, limits, failsafe state machine."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.config import LEVEL_UNKNOWN, EcuConfig
from ecu.controller import (BETA_ONE_Q15, BetaScheduleQ, ControlMode, HybridControllerQ, SensorSampleQ,
                            beta_to_q15, hybrid_force_q15_16, slew_limit_ma)
from ecu.controller_float import hybrid_force_n

CFG = EcuConfig()
CYCLE = CFG.cycle_ns
ZERO = SensorSampleQ(0, 0, 0, 0)
V = st.integers(-(1 << 25), 1 << 25)  # +-2 m/s in Q7.24


@settings(max_examples=500, deadline=None)
@given(V, V, V, st.sampled_from([1.0, 0.6, 0.3, 0.0]))
def test_hybrid_force_matches_float_law(vb: int, vw: int, vd: int, beta: float) -> None:
    bq = beta_to_q15(beta)
    got = hybrid_force_q15_16(vb, vw, vd, bq, 3000, 3000, 300) / 2**16
    ref = hybrid_force_n(vb / 2**24, vw / 2**24, vd / 2**24, bq / 2**15, 3000, 3000, 300)
    # same beta; branch forces and the blend each round by at most half an LSB (2^-17 N)
    assert abs(got - ref) <= 2 * 2**-16


def test_law_branches_are_dissipative() -> None:
    s = 1 << 21  # 0.125 m/s
    # body up, damper extending: skyhook c_sky*vb, positive force
    assert hybrid_force_q15_16(s, 0, s, BETA_ONE_Q15, 3000, 3000, 300) == 375 << 16
    # body up, damper compressing: c_min*V (negative, passive)
    assert hybrid_force_q15_16(s, 0, -2 * s, BETA_ONE_Q15, 3000, 3000, 300) == -75 << 16
    # groundhook: wheel up, damper compressing: -c_grd*vw
    assert hybrid_force_q15_16(0, s, -s, 0, 3000, 3000, 300) == -375 << 16
    # groundhook: wheel up, damper extending: c_min*V
    assert hybrid_force_q15_16(0, s, s, 0, 3000, 3000, 300) == 75 << 15


def test_slew_limit() -> None:
    assert slew_limit_ma(1600, 800, 200) == 1000
    assert slew_limit_ma(300, 800, 200) == 600
    assert slew_limit_ma(900, 800, 200) == 900


def test_beta_schedule_levels_unknown_and_hold() -> None:
    s = BetaScheduleQ(CFG)
    assert s.beta_q15(LEVEL_UNKNOWN) == (beta_to_q15(0.6), True)  # start-up default
    assert s.beta_q15(0) == (BETA_ONE_Q15, False)
    assert s.beta_q15(4) == (beta_to_q15(0.6), False)
    assert s.beta_q15(5) == (beta_to_q15(0.3), False)
    assert s.beta_q15(7) == (beta_to_q15(0.3), False)
    assert s.beta_q15(LEVEL_UNKNOWN) == (beta_to_q15(0.3), True)  # held
    assert s.beta_q15(9) == (beta_to_q15(0.3), True)             # any other code: unknown
    s2 = BetaScheduleQ(dataclasses.replace(CFG, hold_beta_on_unknown=False, beta_unknown=0.5))
    s2.beta_q15(0)
    assert s2.beta_q15(LEVEL_UNKNOWN) == (beta_to_q15(0.5), True)


def _drive(ctrl, samples, t0=0, level=2):
    outs = []
    for k, s in enumerate(samples):
        outs.append(ctrl.step(t0 + k * CYCLE, s, level))
    return outs


def test_slew_and_range_hold_on_every_cycle() -> None:
    import numpy as np
    rng = np.random.default_rng(5)
    ctrl = HybridControllerQ(CFG)
    prev = (CFG.failsafe_current_ma,) * 2
    for k in range(3000):
        s = SensorSampleQ(*(int(x) for x in rng.integers(-3000, 3000, 2)),
                          *(int(x) for x in rng.integers(-2000, 2000, 2)))
        o = ctrl.step(k * CYCLE, s, int(rng.integers(0, 8)))
        for i, p in zip((o.i_front_ma, o.i_rear_ma), prev):
            assert CFG.current_min_ma <= i <= CFG.current_max_ma
            assert abs(i - p) <= CFG.slew_ma_per_cycle
        prev = (o.i_front_ma, o.i_rear_ma)


def test_failsafe_hold_ramp_fault_and_recovery() -> None:
    c = dataclasses.replace(CFG, failsafe_hold_ns=10 * CYCLE, failsafe_ramp_ma_per_cycle=50, recover_cycles=20)
    ctrl = HybridControllerQ(c)
    # at rest V = 0: the law commands the soft end, reached through the slew limit
    outs = _drive(ctrl, [ZERO] * 20)
    assert outs[-1].i_front_ma == c.current_max_ma and outs[-1].mode == ControlMode.NORMAL
    t0 = 20 * CYCLE
    outs = _drive(ctrl, [None] * 40, t0=t0)
    # hold: 10 cycles after the last valid sample (t0 - CYCLE) the current is held
    held = [o for o in outs if o.mode == ControlMode.HOLD]
    assert len(held) == 10 and all(o.i_front_ma == c.current_max_ma and o.inputs_degraded for o in held)
    assert not any(o.failsafe_active for o in held)
    fs = [o for o in outs if o.mode == ControlMode.FAILSAFE]
    assert fs and all(o.failsafe_active for o in fs)
    ramp = [o.i_front_ma for o in fs]
    assert ramp[0] == c.current_max_ma - 50 and all(a - b == 50 for a, b in zip(ramp, ramp[1:]) if b > 800)
    assert ramp[-1] == c.failsafe_current_ma and outs[-1].i_rear_ma == c.failsafe_current_ma
    # valid frames return: recover_cycles on the failsafe current, then the law again
    outs = _drive(ctrl, [ZERO] * 30, t0=t0 + 40 * CYCLE)
    assert [o.mode for o in outs[:19]] == [ControlMode.RECOVER] * 19
    assert all(o.i_front_ma == c.failsafe_current_ma and o.failsafe_active for o in outs[:19])
    assert outs[19].mode == ControlMode.NORMAL and not outs[19].failsafe_active
    assert outs[19].i_front_ma == c.failsafe_current_ma + c.slew_ma_per_cycle


def test_failsafe_restarts_the_velocities_and_keeps_the_learned_offsets() -> None:
    """Entering FAILSAFE zeroes the stale velocity integrators once; the DC blockers keep the
    sensor offsets learned before the outage, so the recovery has no offset transient."""
    c = dataclasses.replace(CFG, failsafe_hold_ns=10 * CYCLE, recover_cycles=20)
    ctrl = HybridControllerQ(c)
    offset = SensorSampleQ(13, 13, 200, 200)  # ~0.2 m/s^2 on every channel
    _drive(ctrl, [offset] * 30_000)  # 60 s: the blockers have learned the offset
    dc = list(ctrl.estimator._dc)
    assert all(d != 0 for d in dc) and any(v != 0 for v in ctrl.estimator._v)
    _drive(ctrl, [None] * 20, t0=30_000 * CYCLE)
    assert ctrl.mode == ControlMode.FAILSAFE
    assert ctrl.estimator._v == [0, 0, 0, 0] and ctrl.estimator._dc == dc
    outs = _drive(ctrl, [offset] * 500, t0=30_020 * CYCLE)
    worst = max(abs(x) for o in outs for x in (o.velocities.vb_front, o.velocities.vw_rear))
    assert worst * 2.0 ** -24 < 1e-3  # m/s: no offset transient after the recovery


def test_single_lost_sample_only_holds() -> None:
    ctrl = HybridControllerQ(CFG)
    _drive(ctrl, [ZERO] * 10)
    o = ctrl.step(10 * CYCLE, None, 2)
    assert o.mode == ControlMode.HOLD and o.inputs_degraded and not o.failsafe_active
    o = ctrl.step(11 * CYCLE, ZERO, 2)
    assert o.mode == ControlMode.NORMAL and o.cmd_status & 0b101 == 0


def test_startup_is_failsafe_current_without_the_failsafe_bit() -> None:
    c = dataclasses.replace(CFG, failsafe_hold_ns=10 * CYCLE, failsafe_ramp_ma_per_cycle=50, recover_cycles=20)
    ctrl = HybridControllerQ(c)
    # no valid sample since reset, far beyond the hold time: start-up, not a fault
    outs = _drive(ctrl, [None] * 100, level=LEVEL_UNKNOWN)
    assert all(o.mode == ControlMode.STARTUP and not o.failsafe_active for o in outs)
    assert all(o.i_front_ma == o.i_rear_ma == c.failsafe_current_ma for o in outs)
    assert all(o.cmd_status & 0b111 == 0b110 for o in outs)  # level unknown, inputs degraded
    # the first valid sample goes straight to the law (no RECOVER), slewing from the failsafe current
    outs = _drive(ctrl, [ZERO] * 10, t0=100 * CYCLE)
    assert all(o.mode == ControlMode.NORMAL and not o.failsafe_active for o in outs)
    assert outs[0].i_front_ma == c.failsafe_current_ma + c.slew_ma_per_cycle
    # a later loss is a fault: HOLD, then FAILSAFE with its bit, then RECOVER
    outs = _drive(ctrl, [None] * 20, t0=110 * CYCLE)
    assert [o.mode for o in outs[:10]] == [ControlMode.HOLD] * 10
    assert outs[-1].mode == ControlMode.FAILSAFE and outs[-1].failsafe_active
    o = ctrl.step(130 * CYCLE, ZERO, 2)
    assert o.mode == ControlMode.RECOVER and o.failsafe_active
    ctrl.reset()
    assert ctrl.mode == ControlMode.STARTUP


def test_reset_restores_start_state() -> None:
    ctrl = HybridControllerQ(CFG)
    a = [(o.i_front_ma, o.i_rear_ma) for o in _drive(ctrl, [SensorSampleQ(900, -700, 300, 100)] * 50)]
    ctrl.reset()
    b = [(o.i_front_ma, o.i_rear_ma) for o in _drive(ctrl, [SensorSampleQ(900, -700, 300, 100)] * 50)]
    assert a == b


def test_memory_bytes_counts_state_and_tables() -> None:
    m = HybridControllerQ(CFG).memory_bytes()
    assert set(m) == {"ram", "rom"}
    assert 32 < m["ram"] < 256          # a few dozen int32 words
    assert m["rom"] > 4 * 385           # at least the secant table


@pytest.mark.parametrize("level", [0, 3, 5, LEVEL_UNKNOWN])
def test_outputs_are_plain_ints(level: int) -> None:
    o = HybridControllerQ(CFG).step(0, SensorSampleQ(1000, -1000, 200, -200), level)
    assert type(o.i_front_ma) is int and type(o.i_rear_ma) is int and type(o.beta_q15) is int


def test_current_limited_not_set_by_the_soft_end() -> None:
    # At rest the law asks ~0 N: the soft end i_max is physics, not a limit. Once the slew
    # limit has brought the current there, the bit must clear.
    ctrl = HybridControllerQ(CFG)
    outs = _drive(ctrl, [ZERO] * 40)
    assert outs[0].current_limited  # slewing up from the failsafe current
    assert outs[-1].i_front_ma == CFG.current_max_ma and not outs[-1].current_limited
    assert outs[-1].cmd_status & 0b1000 == 0


def test_current_limited_set_by_a_genuine_saturation() -> None:
    # a huge slew limit takes the slew out; a hard request beyond the hardest setting remains
    c = dataclasses.replace(CFG, slew_ma_per_cycle=2500, c_sky_nspm=65535, c_grd_nspm=65535)
    ctrl = HybridControllerQ(c)
    f = ctrl.damper_map
    vd = 1 << 23  # 0.5 m/s rebound
    i, sat = f.current_and_saturated_ma(1 << 30, vd)  # 16384 N: beyond the hard end
    assert i == c.current_min_ma and sat
    i, sat = f.current_and_saturated_ma(1 << 16, vd)  # 1 N: softer than the soft end
    assert i == c.current_max_ma and not sat
    i, sat = f.current_and_saturated_ma(-(1000 << 16), vd)  # a push in rebound: active force
    assert i == c.current_max_ma and sat


_I32 = st.integers(-(1 << 31), (1 << 31) - 1) | st.integers(-(1 << 22), 1 << 22)


@settings(max_examples=300, deadline=None)
@given(_I32, _I32, _I32, st.integers(0, BETA_ONE_Q15), st.integers(0, 20_000), st.integers(0, 20_000),
       st.integers(0, 20_000))
def test_inlined_force_arithmetic_is_the_fixed_point_helpers(vb, vw, vd, beta, c_sky, c_grd, c_min) -> None:
    """damping_force_q15_16 and the blend of hybrid_force_q15_16 (their rounding shifts and
    saturations inlined) give the integers of ecu.fixed_point's rshift_round and sat_int32."""
    from ecu.controller import damping_force_q15_16
    from ecu.fixed_point import rshift_round, sat_int32

    def force(c, v):
        return sat_int32(rshift_round(c * v, 8))

    assert damping_force_q15_16(c_sky, vb) == force(c_sky, vb)
    f_sky = force(c_sky, vb) if (vb >= 0 and vd >= 0) or (vb <= 0 and vd <= 0) else force(c_min, vd)
    f_grd = -force(c_grd, vw) if (vw >= 0 and vd <= 0) or (vw <= 0 and vd >= 0) else force(c_min, vd)
    want = sat_int32(rshift_round(beta * f_sky + (BETA_ONE_Q15 - beta) * f_grd, 15))
    assert hybrid_force_q15_16(vb, vw, vd, beta, c_sky, c_grd, c_min) == want
