"""Back to back: the integer control path against its float reference on the same integers.

Both are fed the same raw accelerometer integers every 2 ms cycle (the integer ECU drives
the plant in closed loop, the float reference runs alongside). The commanded currents must
agree within :data:`CURRENT_TOL_LSB` after quantisation to the command frame's 1 mA, and the
velocity estimates within :data:`VELOCITY_TOL_MPS`. The integer path runs on both kernel
sets (:mod:`ecu.kernels`: the pure controller and the compiled one).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecu.config import EcuConfig
from ecu.controller import SensorSampleQ
from ecu.controller_float import HybridControllerFloat
from ecu.kernels import controller_for
from plant.params import NOMINAL
from plant.road import RoadSegment, temporal_road_inputs
from plant.sensors import axle_config, body_config, measure, raw_counts
from plant.simulate import HalfCarPlant

#: currents: integer ECU vs float reference rounded to mA (the command's LSB)
CURRENT_TOL_LSB = 1
#: velocity estimates: Q7.24 rounding accumulated by the leak (~4e-6 m/s) plus, on the wheel
#: channels, the rounding of the Q9.21 DC-blocker state of the Q9.6 axle input (~3e-6 m/s
#: over these 4 s runs; tests/unit/test_velocity_q31.py VEL_B2B_MAX_LSB_AXLE)
VELOCITY_TOL_MPS = 256 * 2.0 ** -24
PLANT_DT_S = 1e-3
DURATION_S = 4.0
SPEED_MPS = 50.0 / 3.6


@pytest.fixture(params=["pure", "compiled"])
def kernels(request) -> str:
    if request.param == "compiled":
        pytest.importorskip("numba")
    return request.param


def _closed_loop(level: int, speed_mps: float, seed: int, cfg: EcuConfig, kernels: str):
    _, q1, q2 = temporal_road_inputs(RoadSegment(length_m=speed_mps * DURATION_S + 5.0, level=level),
                                     speed_mps, PLANT_DT_S, DURATION_S, seed, NOMINAL.l1_m + NOMINAL.l2_m)
    plant = HalfCarPlant(NOMINAL, PLANT_DT_S)
    s = plant.reset(float(q1[0]), float(q2[0]))
    ctrl_q = controller_for(cfg, kernels)
    ctrl_f = HybridControllerFloat(cfg)
    rng = np.random.default_rng(seed)
    ax, bd = axle_config(0.05), body_config(0.05)
    cmd = (cfg.failsafe_current_ma,) * 2
    d_i, d_v, n_mid = [], [], 0
    for k in range(len(q1) - 1):
        if k % 2 == 0:
            m = measure(np.array([s.acc_y1_mps2, s.acc_y2_mps2]), ax, rng)
            mb = measure(np.array([s.acc_body_front_mps2, s.acc_body_rear_mps2]), bd, rng)
            ra, rb = raw_counts(m, ax), raw_counts(mb, bd)  # Q9.6 axle, Q5.10 body integers
            raw = SensorSampleQ(int(ra[0]), int(ra[1]), int(rb[0]), int(rb[1]))
            o = ctrl_q.step(k * 1_000_000, raw, level)
            fi = ctrl_f.step_raw(*raw, level)
            d_i.append((o.i_front_ma - fi[0], o.i_rear_ma - fi[1]))
            vq = o.velocities
            vf = ctrl_f.estimator  # state after the step
            d_v.append(np.max(np.abs(np.array([vq.vb_front, vq.vb_rear, vq.vw_front, vq.vw_rear]) * 2.0 ** -24
                                     - vf._v)))
            n_mid += sum(cfg.current_min_ma < i < cfg.current_max_ma for i in (o.i_front_ma, o.i_rear_ma))
            cmd_next = (o.i_front_ma, o.i_rear_ma)
            i_apply, cmd = cmd, cmd_next  # one cycle of transport delay
        s = plant.step(i_apply[0] / 1000.0, i_apply[1] / 1000.0, float(q1[k]), float(q1[k + 1]),
                       float(q2[k]), float(q2[k + 1]))
    return np.array(d_i), np.array(d_v), n_mid


@pytest.mark.parametrize("level,speed_kmh", [(2, 50), (3, 80), (5, 50), (0, 120)])
def test_currents_within_one_lsb_in_closed_loop(level: int, speed_kmh: float, kernels: str) -> None:
    cfg = EcuConfig()
    d_i, d_v, n_mid = _closed_loop(level, speed_kmh / 3.6, seed=level + 11, cfg=cfg, kernels=kernels)
    worst = int(np.max(np.abs(d_i)))
    print(f"\nlevel {level} {speed_kmh} km/h: max |dI| {worst} mA, "
          f"{np.mean(d_i != 0) * 100:.2f} % of commands differ, max |dv| {np.max(d_v):.2e} m/s, "
          f"{n_mid} commands inside the range")
    assert worst <= CURRENT_TOL_LSB
    assert np.max(d_v) <= VELOCITY_TOL_MPS
    # the comparison must exercise the map, not only the saturated ends
    assert n_mid > 0.1 * d_i.size


def test_currents_within_one_lsb_with_other_settings(kernels: str) -> None:
    cfg = EcuConfig(current_min_ma=0, current_max_ma=2000, velocity_corner_hz=0.3,
                    velocity_dc_block_hz=0.0, slew_ma_per_cycle=2000)
    d_i, _, _ = _closed_loop(3, SPEED_MPS, seed=5, cfg=cfg, kernels=kernels)
    assert int(np.max(np.abs(d_i))) <= CURRENT_TOL_LSB


def test_random_accelerations_b2b(kernels: str) -> None:
    """Full-scale-ish random integers (not a plant signal): still within one LSB."""
    cfg = EcuConfig()
    rng = np.random.default_rng(99)
    q, f = controller_for(cfg, kernels), HybridControllerFloat(cfg)
    n = 5000
    t = np.arange(n) * cfg.cycle_s
    ax = np.round(rng.standard_normal((n, 2)) * 800 + 1500 * np.sin(2 * math.pi * 11 * t)[:, None]).astype(int)
    bd = np.round(rng.standard_normal((n, 2)) * 300 + 1000 * np.sin(2 * math.pi * t)[:, None]).astype(int)
    worst = 0
    for k in range(n):
        raw = SensorSampleQ(int(ax[k, 0]), int(ax[k, 1]), int(bd[k, 0]), int(bd[k, 1]))
        o = q.step(k * cfg.cycle_ns, raw, k // 1000 % 8)
        r = f.step_raw(*raw, k // 1000 % 8)
        worst = max(worst, abs(o.i_front_ma - r[0]), abs(o.i_rear_ma - r[1]))
    assert worst <= CURRENT_TOL_LSB
