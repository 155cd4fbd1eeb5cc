"""The axle accelerations are Q9.6 everywhere: DBC factor, plant, ECU estimator, classifier.

AccAxleFront/AccAxleRear carry int16 with LSB 2^-6 m/s^2 (+-512 m/s^2; the former Q7.8,
+-128 m/s^2, clipped most samples of ISO class F). Every layer that scales the raw integer
must agree with the DBC, and the plant app must put class F wheel accelerations beyond
128 m/s^2 on the bus.
"""

from __future__ import annotations

import numpy as np

import dbc
from dbc.codec import PhysicalCodec, RawCodec
from ecu.classifier.config import default_config
from ecu.config import EcuConfig
from ecu.velocity_q31 import ACC_AXLE, ACC_BODY
from plant.sensors import AXLE_SATURATION_MPS2, AXLE_SIGNAL, BODY_SIGNAL, CAN_SIGNALS, default_sensor_configs


def _scale(msg: str, sig: str) -> float:
    return dbc.load_database().get_message_by_name(msg).get_signal_by_name(sig).scale


def test_every_layer_scales_the_raw_integers_like_the_dbc() -> None:
    for sig in ("AccAxleFront", "AccAxleRear"):
        assert _scale(dbc.MSG_ACCEL_AXLE, sig) == 2.0**-6
    for sig in ("AccBodyFront", "AccBodyRear", "AccBodyCoM"):
        assert _scale(dbc.MSG_ACCEL_BODY, sig) == 2.0**-10
    # plant and ECU read one spec per signal from the DBC (dbc.signals), no copy of their own
    assert AXLE_SIGNAL.lsb == ACC_AXLE.lsb == 2.0**-6 and ACC_AXLE.q_format == "q9_6"
    assert BODY_SIGNAL.lsb == ACC_BODY.lsb == 2.0**-10 and ACC_BODY.q_format == "q5_10"
    configs = default_sensor_configs()
    for name, (msg, sig) in CAN_SIGNALS.items():  # each channel on the LSB of its own signal
        assert configs[name].lsb_mps2 == _scale(msg, sig)
    assert default_config("axle").acc_lsb_mps2 == ACC_AXLE.lsb
    assert default_config("body").acc_lsb_mps2 == ACC_BODY.lsb
    # the speed signal is not an axle signal: it stays uq8_8
    assert _scale(dbc.MSG_VEHICLE_SPEED, "VehicleSpeed") == 2.0**-8
    # the ECU's plausibility range is the signal's DBC range, which reaches the sensor's rails
    # (a saturated rough-road sample is legal) and leaves out raw -32768 only
    assert ACC_AXLE.raw_max * ACC_AXLE.lsb == AXLE_SATURATION_MPS2 == -ACC_AXLE.raw_min * ACC_AXLE.lsb


def test_plant_app_puts_class_f_wheel_accelerations_beyond_128_on_the_bus() -> None:
    from plant.app import PlantApp
    from plant.scenario import scenario_from_mapping, vehicle_params_for

    sc = scenario_from_mapping({"name": "F 50", "seed": 5, "mode": "lockstep", "duration_s": 4.0,
                                "road": [{"level": "F", "length_m": 200.0, "v_kmh": 50.0}],
                                "sensors": {"sigma_mps2": 0.05, "bias_mps2": 0.0}})
    plant = PlantApp(sc, vehicle_params_for(sc), fixed_current_a=0.95)
    raw, phys = RawCodec()[dbc.MSG_ACCEL_AXLE], PhysicalCodec()
    counts, values = [], []
    for k in range(plant.n_cycles):
        for f in plant.step(k * plant.cycle_ns, []):
            if f.can_id == raw.frame_id:
                counts.append(raw.decode_raw(f.data).AccAxleFront)
                values.append(phys.decode(f.can_id, f.data).values["AccAxleFront"])
    counts, values = np.array(counts), np.array(values)
    np.testing.assert_array_equal(values, counts * 2.0**-6)  # raw = physical / LSB, exactly
    a = np.abs(values[len(values) // 4:])  # after the start
    beyond_old, at_rail = np.mean(a > 128.0), np.mean(a >= AXLE_SATURATION_MPS2)
    # passive 0.95 A, class F at 50 km/h: ~50 % of the samples beyond the old +-128 m/s^2
    # (clipped by the former Q7.8 signal), ~10 % at the new +-512 m/s^2 rails
    assert beyond_old > 0.2 and at_rail < 0.25 * beyond_old, (beyond_old, at_rail)
