"""The test bench's verdicts on small synthetic bus logs (tools/verdicts/*_checks.py, judge.py)."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import can
import pytest

import dbc
from dbc.codec import RawCodec
from dbc.e2e import DATA_IDS, protected
from tools.logs.table import read_bus_log
from tools.testbench.judge import judge
from tools.testbench.spec import spec_from_mapping
from tools.verdicts.dtc_checks import dtc_report, iso_tp_messages

CODEC = RawCodec()
EPOCH = 1_767_225_600.0
SPEED_MPS = 10.0
BASE = {"name": "t", "duration_s": 10.0, "road": [{"level": "C", "length_m": 200.0}], "speed": {"v_mps": SPEED_MPS}}


def e2e_frame(name: str, counter: int, **values) -> bytes:
    c = CODEC[name]
    return protected(DATA_IDS[name], c.encode(**values), counter % 15)


def write(path: Path, frames) -> Path:
    """A candump log of ``(t_s, can_id, data)``, stamped from the lockstep epoch."""
    with can.Logger(str(path)) as w:
        for t, cid, data in sorted(frames, key=lambda f: f[0]):
            w(can.Message(timestamp=EPOCH + t, arbitration_id=cid, data=data, is_extended_id=False, channel="cdc0"))
    return path


def drive(*, duration_s: float = 10.0, failsafe=lambda t: False, level=lambda t: 2, counters=lambda t: {},
          extra=()):
    """Axle frames every 10 ms (CycleCounter 5 cycles apart), truth, status and fault counters every 100 ms."""
    ids = dbc.FRAME_IDS
    out = list(extra)
    for k in range(int(round(duration_s / 0.01))):
        t = 0.01 * k
        out.append((t, ids[dbc.MSG_ACCEL_AXLE], e2e_frame(dbc.MSG_ACCEL_AXLE, k, CycleCounter=(5 * k) & 0xFFFF,
                                                          AccAxleFront=0, AccAxleRear=0)))
        if k % 10 == 0:
            n = k // 10
            out.append((t, ids[dbc.MSG_TRUTH], e2e_frame(dbc.MSG_TRUTH, n, TrueLevel=2, TrueLogGd=-3000,
                                                         Distance=int(round(SPEED_MPS * t * 16)))))
            out.append((t + 0.001, ids[dbc.MSG_ECU_STATUS], e2e_frame(
                dbc.MSG_ECU_STATUS, n, RoadLevel=level(t), SensorUsed=0, ClassifierError=0, LogGdEstimate=-3000,
                Beta=128, FaultBits=dbc.FAULT_FAILSAFE if failsafe(t) else 0)))
            c = {"CrcErrors": 0, "CounterErrors": 0, "LengthErrors": 0, "Timeouts": 0, "UnknownIds": 0,
                 "OutOfRange": 0, **counters(t)}
            out.append((t + 0.002, ids["ECU_FaultCounters"], e2e_frame("ECU_FaultCounters", n, **c)))
    return out


def verdicts(tmp_path, frames, summary=None, trace=None, **extra):
    spec = spec_from_mapping({**copy.deepcopy(BASE), **extra})
    log = read_bus_log(write(tmp_path / "bus.log", frames))
    return {v.check: v for v in judge(spec, log, summary=summary or {"complete": True}, trace=trace)}


FAULT = [{"kind": "crc_storm", "at_s": 2.0, "duration_s": 1.0}]


def test_failsafe_onset_and_recovery_are_measured_from_the_fault_and_point_at_it(tmp_path):
    v = verdicts(tmp_path, drive(failsafe=lambda t: 2.25 <= t < 3.55), fault=FAULT,
                 expect={"failsafe_within_ms": 200, "recovery_within_ms": 650})
    assert v["failsafe_within_ms"].measured == pytest.approx(301.0)  # first status with it: 2.3 s
    assert not v["failsafe_within_ms"].passed and v["failsafe_within_ms"].t_s == pytest.approx(2.0, abs=3e-3)
    assert v["failsafe_within_ms"].x_m == pytest.approx(20.0, abs=0.2)
    assert v["recovery_within_ms"].measured == pytest.approx(601.0)
    assert "expected <= 200 ms (at 2.000 s, 20.0 m)" in v["failsafe_within_ms"].message
    v = verdicts(tmp_path, drive(failsafe=lambda t: t >= 2.25), fault=FAULT, expect={"recovery_within_ms": 5000})
    assert math.isinf(v["recovery_within_ms"].measured) and not v["recovery_within_ms"].passed


def test_no_failsafe_fails_at_its_first_onset(tmp_path):
    v = verdicts(tmp_path, drive(failsafe=lambda t: 4.0 <= t < 4.5), expect={"no_failsafe": True})["no_failsafe"]
    assert not v.passed and v.t_s == pytest.approx(4.0, abs=3e-3) and v.x_m == pytest.approx(40.0, abs=0.2)
    assert verdicts(tmp_path, drive(), expect={"no_failsafe": True})["no_failsafe"].passed


def test_signal_conditions_over_time_and_distance_spans(tmp_path):
    level = lambda t: 15 if t < 3.0 else (2 if t < 7.0 else 3)  # noqa: E731
    v = verdicts(tmp_path, drive(level=level), expect={"signal": [
        {"name": "C from 3 s", "message": "ECU_Status", "signal": "RoadLevel", "from_s": 3.0, "to_s": 6.9, "equals": 2},
        {"name": "C to the end", "message": "ECU_Status", "signal": "RoadLevel", "from_m": 30.0, "equals": 2},
        {"name": "known", "message": "ECU_Status", "signal": "RoadLevel", "between": [0, 7]},
        {"name": "settles", "message": "ECU_Status", "signal": "RoadLevel", "changes_within_s": 3.5},
        {"name": "too soon", "message": "ECU_Status", "signal": "RoadLevel", "from_m": 10, "changes_within_m": 10.0},
    ]})
    assert v["C from 3 s"].passed
    bad = v["C to the end"]
    assert not bad.passed and bad.measured == 3 and bad.t_s == pytest.approx(7.0, abs=3e-3) and bad.x_m == pytest.approx(70, abs=0.2)
    assert not v["known"].passed and v["known"].t_s == pytest.approx(0.0, abs=3e-3)
    assert v["settles"].passed and v["settles"].measured == pytest.approx(3.0, abs=3e-3)
    assert not v["too soon"].passed and v["too soon"].measured == pytest.approx(20.0, abs=0.2)


def test_fault_counters_min_and_max_read_the_ecus_frames(tmp_path):
    counters = lambda t: {"CrcErrors": min(255, round(10 * max(0.0, t - 2.0)))}  # noqa: E731
    v = verdicts(tmp_path, drive(counters=counters), expect={"fault_counters_min": {"CrcErrors": 50},
                                                             "fault_counters_max": {"CrcErrors": 20, "Timeouts": 0}})
    assert v["fault_counters_min.CrcErrors"].measured == 79 and v["fault_counters_min.CrcErrors"].passed
    over = v["fault_counters_max.CrcErrors"]
    assert not over.passed and over.t_s == pytest.approx(4.1, abs=3e-3)
    assert v["fault_counters_max.Timeouts"].passed


def test_run_checks_deflection_comfort_and_an_incomplete_run(tmp_path):
    trace = {"t_s": [0.0, 1.0, 2.0], "x_m": [0.0, 10.0, 20.0], "d1_m": [0.01, -0.04, 0.0], "d2_m": [0.0, 0.02, 0.03]}
    v = verdicts(tmp_path, drive(), summary={"complete": False, "comfort": {"jacc_gain_pct": 12.5}}, trace=trace,
                 expect={"deflection_max_m": 0.035, "comfort_gain_min_pct": 10.0})
    assert not v["run_complete"].passed
    assert not v["deflection_max_m"].passed and v["deflection_max_m"].measured == pytest.approx(0.04)
    assert v["deflection_max_m"].t_s == 1.0 and v["deflection_max_m"].x_m == 10.0
    assert v["comfort_gain_min_pct"].passed and v["comfort_gain_min_pct"].measured == 12.5
    v = verdicts(tmp_path, drive(), expect={"comfort_gain_min_pct": 10.0})
    assert not v["comfort_gain_min_pct"].passed  # no passive reference: not measured is not a pass


def _diag(t: float, data: bytes):
    return (t, dbc.DIAG_IDS["ECU_DiagResp"], (data + b"\xcc" * 8)[:8])


def test_confirmed_dtcs_come_from_the_iso_tp_response_in_the_log(tmp_path):
    # 59 02 FF, then C40083 status 0x2E (confirmed), 500100 status 0x24 (pending, not confirmed): 11 bytes
    body = bytes.fromhex("5902FF" "C400832E" "50010024")
    frames = [_diag(8.5, bytes([0x10, len(body)]) + body[:6]), _diag(8.51, bytes([0x21]) + body[6:13])]
    msgs = iso_tp_messages(read_bus_log(write(tmp_path / "d.log", drive(extra=frames))))
    assert msgs == [(pytest.approx(EPOCH + 8.51), body)]
    v = verdicts(tmp_path, drive(extra=frames), expect={"confirmed_dtcs": ["C40083", "500100", "C40082"]})
    assert v["confirmed_dtcs.C40083"].passed
    assert not v["confirmed_dtcs.500100"].passed and v["confirmed_dtcs.500100"].measured == "status 0x24"
    assert v["confirmed_dtcs.C40082"].measured == "absent" and v["confirmed_dtcs.500100"].t_s == pytest.approx(8.51, abs=3e-3)
    # a consecutive frame out of sequence loses the message; no report, no pass
    broken = [frames[0], _diag(8.51, bytes([0x22]) + body[6:13])]
    assert dtc_report(read_bus_log(write(tmp_path / "b.log", drive(extra=broken)))) is None
    v = verdicts(tmp_path, drive(extra=broken), expect={"confirmed_dtcs": ["C40083"]})
    assert not v["confirmed_dtcs.C40083"].passed and v["confirmed_dtcs.C40083"].measured == "no DTC report on the bus"
