"""Test scenario files (tools/testbench/spec.py, expectations.py, faults.py): split, keys, bounds."""

from __future__ import annotations

import copy

import pytest

from plant.errors import ParameterError
from plant.scenario.loader import load_scenario
from tools.testbench.library import default_set, examples, library_listing, resolve_paths
from tools.testbench.spec import load_test, spec_from_mapping

BASE = {"name": "t", "seed": 3, "duration_s": 4.0, "road": [{"level": "C", "length_m": 100.0}],
        "speed": {"v_kmh": 36.0}}


def spec(**extra):
    return spec_from_mapping({**copy.deepcopy(BASE), **extra})


def test_the_plant_part_goes_to_the_plant_loader_and_is_written_for_the_plant(tmp_path):
    vehicle = tmp_path / "v.toml"
    src = tmp_path / "sub"
    src.mkdir()
    (src / "t.toml").write_text('name = "t"\nduration_s = 3.0\nvehicle_params = "../v.toml"\n'
                                '[[road]]\nlevel = "D"\nlength_m = 80.0\n[speed]\nv_kmh = 36.0\n'
                                '[expect]\nno_failsafe = true\n'
                                '[[fault]]\nkind = "drop"\nmessage = "PLANT_VehicleSpeed"\nat_m = 10.0\nduration_s = 0.5\n')
    t = load_test(src / "t.toml")
    assert t.expect.no_failsafe and t.faults[0].start_s == pytest.approx(1.0)  # 10 m at 10 m/s
    written = load_scenario(t.write_plant_scenario(tmp_path))
    assert written == t.scenario and written.vehicle_params_path == str(vehicle.resolve())


@pytest.mark.parametrize("extra, text", [
    ({"expect": {"correct_share": 1}}, r"unknown key\(s\) expect\.correct_share"),
    ({"expect": {"signal": [{"message": "ECU_Status", "signal": "RoadLevel", "betwen": [1, 2]}]}},
     r"expect\.signal\[0\]\.betwen"),
    ({"fault": [{"kind": "drop", "message": "PLANT_AccelBody", "at_s": 1, "duration_s": 1, "colour": 2}]},
     r"fault\[0\]\.colour"),
    ({"vehicle": 1}, r"unknown key\(s\) vehicle"),  # the plant's loader, as for cdc-sil run
    ({"expect": {"correct_level_share_min": 1.5}}, r"correct_level_share_min must be in \[0, 1\]"),
    ({"expect": {"deadline_misses_max": -1}}, "deadline_misses_max"),
    ({"expect": {"fault_counters_min": {"CrcErrors": 256}}}, r"CrcErrors must be in \[0, 255\]"),
    ({"expect": {"fault_counters_max": {"Crc": 1}}}, r"fault_counters_max\.Crc"),
    ({"expect": {"confirmed_dtcs": ["C40089"]}}, "not one of the ECU's DTCs"),
    ({"expect": {"failsafe_within_ms": 100}}, "needs at least one"),
    ({"expect": {"signal": [{"message": "ECU_Status", "signal": "Level", "equals": 1}]}}, "no signal 'Level'"),
    ({"expect": {"signal": [{"message": "ECU_Status", "signal": "RoadLevel", "equals": 1, "between": [0, 1]}]}},
     "exactly one of"),
    ({"expect": {"signal": [{"message": "ECU_Status", "signal": "RoadLevel", "equals": 1, "from_s": 1,
                             "to_m": 3}]}}, "not both"),
    ({"fault": [{"kind": "drop", "message": "PLANT_AccelAxle", "at_s": 1, "duration_s": 1}]}, "realtime"),
    ({"fault": [{"kind": "pause", "at_s": 1, "duration_s": 0.5}]}, "realtime"),
    ({"fault": [{"kind": "kill", "at_s": 1}]}, "realtime"),
    ({"mode": "realtime", "fault": [{"kind": "kill", "at_s": 1, "duration_s": 1}]}, "stays dead"),
    ({"mode": "realtime", "fault": [{"kind": "pause", "node": "plant", "at_s": 1, "duration_s": 1}]},
     "only the ECU"),
    ({"fault": [{"kind": "drop", "message": "PLANT_AccelBody", "at_s": 3.5, "duration_s": 1}]}, "after the scenario"),
    ({"fault": [{"kind": "drop", "message": "PLANT_AccelBody", "at_m": 1e4, "duration_s": 1}]}, "ends at 1001.000 s"),
    ({"fault": [{"kind": "bias", "message": "PLANT_AccelBody", "signal": "AccBodyFront", "at_s": 1,
                 "duration_s": 1}]}, "bias is missing"),
    ({"fault": [{"kind": "random_id", "message": "PLANT_AccelBody", "at_s": 1, "duration_s": 1}]},
     "message does not apply"),
    ({"fault": [{"kind": "drop", "message": "PLANT_AccelBody", "at_s": 1, "at_m": 2, "duration_s": 1}]},
     "exactly one"),
    ({"expect_fail": "yes"}, "expect_fail"),
])
def test_bad_keys_and_values_are_refused_with_their_path(extra, text):
    with pytest.raises(ParameterError, match=text):
        spec(**extra)


def test_a_kill_lasts_to_the_end():
    (kill,) = spec(mode="realtime", fault=[{"kind": "kill", "at_s": 1.5}]).faults
    assert (kill.carrier, kill.node, kill.start_s, kill.end_s) == ("node", "ecu", 1.5, 4.0)


def test_faults_resolve_to_their_carriers():
    t = spec(fault=[{"kind": "stick", "message": "PLANT_AccelAxle", "signal": "AccAxleFront", "at_s": 1,
                     "duration_s": 0.5},
                    {"kind": "repeat_counter", "message": "PLANT_VehicleSpeed", "at_s": 2, "duration_s": 0.5},
                    {"kind": "burst", "at_s": 3, "duration_s": 0.2}])
    stick, rep, burst = t.faults
    assert stick.carrier == "plant" and stick.frame.start_cycle == 500 and stick.frame.seed == 3
    assert rep.injector_episode()["kind"] == "repeated_counter" and rep.injector_episode()["message"] == "PLANT_VehicleSpeed"
    ep = burst.injector_episode()
    assert ep["kind"] == "burst" and ep["burst_wall_s"] == pytest.approx(0.2) and ep["burst_rate_fps"] > 3000


def test_the_library_loads_and_names_resolve():
    assert default_set() and examples()
    for f in default_set() + examples():
        load_test(f)
    assert resolve_paths(["examples/failing_comfort"]) == [p for p in examples() if p.stem == "failing_comfort"]
    assert "class_c_50kmh" in library_listing()
    with pytest.raises(ParameterError, match="library scenario"):
        resolve_paths(["no_such_scenario"])
