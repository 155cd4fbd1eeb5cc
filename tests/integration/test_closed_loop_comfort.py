"""The ECU's integer controller in closed loop with the plant, no bus: Table 4's comfort gain.

The loop is the SIL's lockstep timing without the bus: the plant integrates at 1 kHz; every
2 ms cycle it samples its accelerometers (the plant's sensor model: noise, then quantised to
the CAN LSBs and saturated, so ``value/LSB`` is the raw integer the ECU decodes), the ECU
computes the currents, and they apply from the next cycle on (one cycle of transport delay)
through the plant's first-order valve lag. The yardsticks are the plant's passive damper
(0.95 A) and the true-state reference HybridController (beta = 1, no delay, no lag).

Comfort ``Jacc = rms(y3'') + rms(th'')`` (docs/model.md#comfort) on class C at 50 km/h over
100 m, 5 seeds (docs/model.md#reference-figures); the gain over passive is ``1 - Jacc/Jacc_passive``.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp

import numpy as np
import pytest

from ecu.config import EcuConfig
from ecu.controller import HybridControllerQ, SensorSampleQ
from plant.params import NOMINAL
from plant.reference_control import HybridController, PassiveController
from plant.road import RoadSegment, temporal_road_inputs
from plant.scenario import PlantSettings
from plant.sensors import axle_config, body_config, measure, raw_counts
from plant.simulate import HalfCarPlant

pytestmark = pytest.mark.slow  # 25 closed-loop runs of 100 m in Python

SPEED_MPS = 50.0 / 3.6
ROAD_M = 100.0
LEVEL_C = 2
SEEDS = range(5)
PLANT_DT_S = 1e-3
#: the paper's nominal accelerometer noise (docs/model.md#sensors)
SENSOR_SIGMA_MPS2 = 0.05
#: the SIL plant's valve lag (plant.scenario.PlantSettings default, 12 ms)
VALVE_TAU_S = PlantSettings().valve_tau_s
TRANSPORT_DELAY_CYCLES = 1
#: The ECU's comfort gain over passive must be within this many gain points (absolute, 1 =
#: 100 %) below the true-state reference's gain. The ECU pays for estimated instead of true
#: velocities (leaky-integrator phase lead at the body mode), 2 ms sampling, a cycle of
#: transport delay, the valve lag and the slew limit. Measured: reference 0.223, ECU 0.209.
COMFORT_GAIN_BAND = 0.04
#: ... and it may not beat the ideal reference by more than this (a better score would mean
#: the harness, not the ECU, changed).
COMFORT_GAIN_ABOVE_REF_MAX = 0.01
#: lower bound of the reference's own gain: Table 4 / docs/model.md#reference-figures (1.07+1.22 ->
#: 0.81+0.94, a 24 % gain): a harness check.
REFERENCE_GAIN_MIN = 0.18


def _jacc(a3: list[float], ath: list[float]) -> float:
    return math.sqrt(float(np.mean(np.square(a3)))) + math.sqrt(float(np.mean(np.square(ath))))


def _road(seed: int) -> tuple[np.ndarray, np.ndarray]:
    _, q1, q2 = temporal_road_inputs(RoadSegment(length_m=ROAD_M + 5.0, level=LEVEL_C), SPEED_MPS,
                                     PLANT_DT_S, ROAD_M / SPEED_MPS, seed, NOMINAL.l1_m + NOMINAL.l2_m)
    return q1, q2


def _run_true_state_law(law, q1: np.ndarray, q2: np.ndarray) -> float:
    p = HalfCarPlant(NOMINAL, PLANT_DT_S)
    p.reset(float(q1[0]), float(q2[0]))
    a3, ath = [], []
    for k in range(len(q1) - 1):
        i1, i2 = law(p.state)
        s = p.step(i1, i2, float(q1[k]), float(q1[k + 1]), float(q2[k]), float(q2[k + 1]))
        a3.append(s.acc_y3_mps2)
        ath.append(s.acc_th_radps2)
    return _jacc(a3, ath)


def run_ecu_closed_loop(cfg: EcuConfig, q1: np.ndarray, q2: np.ndarray, seed: int, level: int = LEVEL_C,
                        sigma_mps2: float = SENSOR_SIGMA_MPS2, valve_tau_s: float = VALVE_TAU_S,
                        bias_mps2: float = 0.0) -> float:
    """Jacc of the plant driven by :class:`HybridControllerQ` on quantised sensor integers."""
    p = HalfCarPlant(NOMINAL, PLANT_DT_S)
    s = p.reset(float(q1[0]), float(q2[0]))
    ctrl = HybridControllerQ(cfg)
    rng = np.random.default_rng(10_000 + seed)
    ax, bd = axle_config(sigma_mps2, bias_mps2), body_config(sigma_mps2, bias_mps2)
    steps_per_cycle = round(cfg.cycle_s / PLANT_DT_S)
    pending = [(cfg.failsafe_current_ma, cfg.failsafe_current_ma)] * TRANSPORT_DELAY_CYCLES
    cmd = pending[0]
    i_a = [cmd[0] / 1000.0, cmd[1] / 1000.0]
    lag = -math.expm1(-PLANT_DT_S / valve_tau_s) if valve_tau_s > 0 else 1.0
    a3, ath = [], []
    for k in range(len(q1) - 1):
        if k % steps_per_cycle == 0:
            m = measure(np.array([s.acc_y1_mps2, s.acc_y2_mps2]), ax, rng)
            mb = measure(np.array([s.acc_body_front_mps2, s.acc_body_rear_mps2]), bd, rng)
            ra, rb = raw_counts(m, ax), raw_counts(mb, bd)  # Q9.6 axle, Q5.10 body integers
            raw = SensorSampleQ(int(ra[0]), int(ra[1]), int(rb[0]), int(rb[1]))
            o = ctrl.step(k * 1_000_000, raw, level)
            pending.append((o.i_front_ma, o.i_rear_ma))
            cmd = pending.pop(0)
        i_a[0] += lag * (cmd[0] / 1000.0 - i_a[0])
        i_a[1] += lag * (cmd[1] / 1000.0 - i_a[1])
        s = p.step(i_a[0], i_a[1], float(q1[k]), float(q1[k + 1]), float(q2[k]), float(q2[k + 1]))
        a3.append(s.acc_y3_mps2)
        ath.append(s.acc_th_radps2)
    return _jacc(a3, ath)


#: an accelerometer offset (mounting tilt, sensor bias) on every channel [m/s^2]
SENSOR_BIAS_MPS2 = 0.2


FIGURES = ("passive", "ref", "ecu", "ecu_bias", "ecu_bias_no_block")


def _seed_figures(seed: int) -> tuple[float, ...]:
    """Jacc of each of FIGURES on the road of one seed."""
    cfg = EcuConfig()
    no_block = dataclasses.replace(cfg, velocity_dc_block_hz=0.0)
    q1, q2 = _road(seed)
    return (_run_true_state_law(PassiveController(0.95).scalar_law(NOMINAL), q1, q2),
            _run_true_state_law(HybridController(1.0).scalar_law(NOMINAL), q1, q2),
            run_ecu_closed_loop(cfg, q1, q2, seed),
            run_ecu_closed_loop(cfg, q1, q2, seed, bias_mps2=SENSOR_BIAS_MPS2),
            run_ecu_closed_loop(no_block, q1, q2, seed, bias_mps2=SENSOR_BIAS_MPS2))


@pytest.fixture(scope="module")
def comfort_figures() -> dict[str, np.ndarray]:
    # the seeds are independent: two processes (each seed's figures are the same either way)
    try:
        ctx = mp.get_context("fork")
    except ValueError:  # pragma: no cover - no fork on this platform
        ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        per_seed = pool.map(_seed_figures, list(SEEDS))
    return {name: np.array([fig[k] for fig in per_seed]) for k, name in enumerate(FIGURES)}


def test_reference_reproduces_table4_gain(comfort_figures) -> None:
    f = comfort_figures
    gain_ref = 1.0 - f["ref"].mean() / f["passive"].mean()
    assert gain_ref >= REFERENCE_GAIN_MIN, gain_ref


def test_ecu_keeps_the_comfort_gain_within_band(comfort_figures) -> None:
    f = comfort_figures
    gain_ref = 1.0 - f["ref"].mean() / f["passive"].mean()
    gain_ecu = 1.0 - f["ecu"].mean() / f["passive"].mean()
    print(f"\nJacc passive {f['passive'].mean():.3f}  reference {f['ref'].mean():.3f}  ECU {f['ecu'].mean():.3f}"
          f"  gain ref {gain_ref:.3f}  ECU {gain_ecu:.3f}")
    assert gain_ref - COMFORT_GAIN_BAND <= gain_ecu <= gain_ref + COMFORT_GAIN_ABOVE_REF_MAX
    # on every seed the ECU beats passive clearly
    assert np.all(f["ecu"] < 0.9 * f["passive"])


def test_dc_blocker_keeps_the_gain_with_a_sensor_offset(comfort_figures) -> None:
    """With 0.2 m/s^2 offsets the default ECU stays in the band; without its DC blockers the
    leaky integrators turn the offset into velocity errors and the gain falls out of it
    (measured 0.202 vs 0.161)."""
    f = comfort_figures
    gain_ref = 1.0 - f["ref"].mean() / f["passive"].mean()
    gain_bias = 1.0 - f["ecu_bias"].mean() / f["passive"].mean()
    gain_no_block = 1.0 - f["ecu_bias_no_block"].mean() / f["passive"].mean()
    assert gain_bias >= gain_ref - COMFORT_GAIN_BAND
    assert gain_no_block < gain_ref - COMFORT_GAIN_BAND
