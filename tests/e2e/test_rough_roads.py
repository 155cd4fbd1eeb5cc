"""A clean C-F-G run: rough roads are no fault (plausibility ranges are the DBC's), judged from the bus log.

F at 40 km/h and G at 30 km/h drive the wheel accelerometers to their rails; those samples are
legal, so the ECU must report no out-of-range frame, no failsafe and no intrusion, and classify
G once its segment is a window long (370 m > the body classifier's 360 m).
"""

from __future__ import annotations

import numpy as np
import pytest

import dbc
from tools.logs.table import read_bus_log

pytestmark = pytest.mark.slow

SCENARIO = """
name = "C-F-G rough roads"
seed = 2
mode = "lockstep"
[[road]]
level = "C"
length_m = 370.0
v_kmh = 50.0
[[road]]
level = "F"
length_m = 370.0
v_kmh = 40.0
[[road]]
level = "G"
length_m = 370.0
v_kmh = 30.0
"""


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """The run in this process (tools.sil.inprocess): these checks are about the ECU's verdicts
    on rough roads, not about processes, and its bus.log is the processes' run's byte for byte
    (tests/e2e/test_inprocess.py); no interpreter start-ups, no hub."""
    from tools.sil.inprocess import run_in_process

    d = tmp_path_factory.mktemp("cfg")
    (d / "cfg.toml").write_text(SCENARIO)
    res = run_in_process(d / "cfg.toml", out=d / "out", passive=False, plots=False)
    assert res.exit_code == 0, res.report[-3000:]
    return read_bus_log(d / "out" / "bus.log")


def test_the_wheels_reach_their_rails_and_nothing_is_out_of_range(log) -> None:
    axle = log[dbc.MSG_ACCEL_AXLE]
    assert axle.valid.all() and np.abs(axle.raw("AccAxleFront")).max() >= 32000  # near or at the rail
    fc = log[dbc.MSG_FAULT_COUNTERS]
    last = {n: int(fc.raw(n)[fc.valid][-1]) for n in ("OutOfRange", "CrcErrors", "CounterErrors", "Timeouts")}
    assert last == {"OutOfRange": 0, "CrcErrors": 0, "CounterErrors": 0, "Timeouts": 0}, last
    sec = log[dbc.MSG_SECURITY_COUNTERS]
    assert all(int(sec.raw(n)[sec.valid][-1]) == 0 for n in sec.signal_names if not n.startswith("E2E"))


def test_no_failsafe_on_rough_roads(log) -> None:
    cmd = log[dbc.MSG_DAMPER_CMD]
    assert not (cmd.raw("CmdStatus")[cmd.valid] & dbc.CMD_STATUS_FAILSAFE).any()
    st = log[dbc.MSG_ECU_STATUS]
    bits = st.raw("FaultBits")[st.valid]
    assert not (bits & (dbc.FAULT_FAILSAFE | dbc.FAULT_INTRUSION)).any()
    # after the start-up (the E2E receivers need three frames, the speed its first 20 ms)
    late = bits[st.t_rel_s[st.valid] > 0.15]
    assert not (late & (dbc.FAULT_AXLE_INVALID | dbc.FAULT_BODY_INVALID | dbc.FAULT_SPEED_INVALID)).any()


def test_g_is_classified_once_its_segment_is_a_window_long(log) -> None:
    truth, st = log[dbc.MSG_TRUTH], log[dbc.MSG_ECU_STATUS]
    t_g = truth.t_rel_s[truth.valid][truth.raw("TrueLevel")[truth.valid] == 6].min()
    levels = st.raw("RoadLevel")[st.valid & (st.t_rel_s > t_g)]
    assert (levels == 6).any() and levels[-1] == 6
