"""Which library scenarios the bench runs in one process, and why the others need the processes."""

from __future__ import annotations

from tools.testbench.library import default_set, examples
from tools.testbench.runner import process_reason
from tools.testbench.spec import load_test


def test_plant_faults_run_in_one_process_and_the_rest_say_why_they_need_processes():
    reasons = {p.stem: process_reason(load_test(p)) for p in default_set() + examples()}
    one_process = {name for name, why in reasons.items() if why is None}
    assert {"class_c_50kmh", "mixed_roads", "fault_stick_accaxlefront", "fault_delay_body",
            "failing_comfort"} <= one_process
    assert reasons["fault_drop_axle_realtime"] == "mode 'realtime'"
    assert reasons["fault_pause_ecu_realtime"] == "mode 'realtime'"
    assert reasons["dtc_crc_confirmed"] == "the DTC tester (a client of the hub)"
    for name in ("fault_burst", "fault_crc_storm", "fault_random_id", "fault_skip_counter_body"):
        assert reasons[name] == "injector faults", name
    for name in one_process:  # nothing but the plant's own transmitter faults
        spec = load_test(next(p for p in default_set() + examples() if p.stem == name))
        assert spec.scenario.mode == "lockstep" and {f.carrier for f in spec.faults} <= {"plant"}
