"""Which library scenarios the bench runs in one process, and why the others need the processes."""

from __future__ import annotations

from tools.testbench.library import default_set, examples, realtime_set
from tools.testbench.runner import process_reason
from tools.testbench.spec import load_test


def test_plant_faults_run_in_one_process_and_the_rest_say_why_they_need_processes():
    reasons = {p.stem: process_reason(load_test(p)) for p in default_set() + realtime_set() + examples()}
    one_process = {name for name, why in reasons.items() if why is None}
    assert {"class_c_50kmh", "mixed_roads", "fault_stick_accaxlefront", "fault_delay_body",
            "failing_comfort"} <= one_process
    assert reasons["fault_drop_axle"] == "mode 'realtime'"
    assert reasons["fault_pause_ecu"] == "mode 'realtime'"
    assert reasons["dtc_crc_confirmed"] == "the DTC tester (a client of the hub)"
    for name in ("fault_burst", "fault_crc_storm", "fault_random_id", "fault_skip_counter_body"):
        assert reasons[name] == "injector faults", name
    for name in one_process:  # nothing but the plant's own transmitter faults
        spec = load_test(next(p for p in default_set() + realtime_set() + examples() if p.stem == name))
        assert spec.scenario.mode == "lockstep" and {f.carrier for f in spec.faults} <= {"plant"}


def test_with_jobs_the_realtime_scenarios_run_alone_after_the_others(monkeypatch) -> None:
    from tools.testbench import library, suite

    files = [str(f) for f in library.default_set() + library.realtime_set()]
    cases = [suite.Case(i, f, f"/nonexistent/{i}") for i, f in enumerate(files)]
    ran_alone: list[int] = []
    monkeypatch.setattr(suite, "_pool", lambda cs, jobs: iter([(c, "pooled") for c in cs]))
    monkeypatch.setattr(suite, "run_case", lambda c: ran_alone.append(c.index) or "alone")
    out = list(suite._local(cases, 2))
    realtime = [c.index for c in cases if suite.measures_time(c)]
    assert realtime and ran_alone == realtime
    assert [c.index for c, r in out if r == "alone"] == realtime and out[-len(realtime):] == [
        (c, "alone") for c in cases if c.index in realtime]
    assert len(out) == len(cases)
