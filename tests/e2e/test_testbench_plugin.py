"""The pytest plugin (entry point pytest11 ``cdc_sil``) on a user-style test folder, with pytester."""

from __future__ import annotations

import pytest

pytest_plugins = ["pytester"]
pytestmark = pytest.mark.slow

USER_TEST = '''
import numpy as np
import pytest

SCENARIO = {
    "name": "user: class C with a frozen body counter",
    "seed": 2026, "duration_s": 3.0,
    "road": [{"level": "C", "length_m": 50.0}], "speed": {"v_kmh": 50.0},
    "fault": [{"kind": "freeze_counter", "message": "PLANT_AccelBody", "at_s": 1.0, "duration_s": 0.5}],
    "expect": {"fault_counters_min": {"CounterErrors": 10}, "no_failsafe": True},
}


def test_a_scenario_from_a_dict(sil_run, sil_library):
    r = sil_run(SCENARIO)
    assert r.summary["complete"] and r.summary["testbench"]["fault_episodes"][0]["kind"] == "freeze_counter"
    checks = {v["check"]: v for v in r.verdicts}
    assert checks["fault_counters_min.CounterErrors"]["passed"]
    assert not checks["no_failsafe"]["passed"] and [v["check"] for v in r.failed] == ["no_failsafe"]
    level = r.signal("ECU_Status", "RoadLevel")
    assert isinstance(level.t_s, np.ndarray) and level.t_s.shape == level.values.shape == level.x_m.shape
    assert np.all(np.diff(level.t_s) > 0) and level.x_m[-1] == pytest.approx(50 / 3.6 * 3.0, rel=0.05)
    axle = r.signals["PLANT_AccelAxle.CycleCounter"]
    assert axle.values[-1] == 1499 and axle.t_s[-1] == pytest.approx(2.998)
    assert any(p.stem == "dtc_crc_confirmed" for p in sil_library)
'''


def test_the_fixtures_run_a_scenario_and_return_its_signals(pytester):
    pytester.makepyfile(test_user=USER_TEST)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-q")
    result.assert_outcomes(passed=1)
