"""A lockstep ECU after a long axle outage (corrupt CRC for 100+ cycles while the plant goes on).

Found by the test bench: with the clock refusing any step over 64 cycles, a lockstep ECU
whose axle frames failed for 100 cycles (body and speed frames still coming, so no silence)
refused every later axle frame as a jump, and the integrity verdict, using the same rule,
called the run clean. Here: the ECU steps again after the outage and answers every cycle
after it, and the verdict from the log reports the outage and refuses no plant cycle.
"""

from __future__ import annotations

import can
import pytest

import dbc
from closed_loop import lockstep_closed_loop
from dbc.codec import RawCodec
from plant.app.frame_faults import FrameFault
from plant.scenario import DEFAULT_LOG_EPOCH_S
from tools.logs.table import read_bus_log
from tools.logs.writers import open_log_writer
from tools.verdicts.integrity import commands_check

CYCLE_S = 0.002
OUTAGE = (300, 420)  # plant cycles [start, end) of corrupt PLANT_AccelAxle CRCs


pytestmark = pytest.mark.slow  # a 1.4 s closed loop: ~20 s at a load of 8


@pytest.fixture(scope="module")
def outage():
    fault = FrameFault(kind="corrupt_crc", message=dbc.MSG_ACCEL_AXLE, start_cycle=OUTAGE[0], end_cycle=OUTAGE[1])
    return lockstep_closed_loop({"seed": 2, "road": [{"level": "C", "length_m": 200.0}], "speed": {"v_kmh": 60.0},
                                 "duration_s": 1.4}, frame_faults=[fault])


def test_the_ecu_steps_again_after_the_outage_and_answers_every_cycle(outage) -> None:
    frames, app, driver = outage
    cmd_id = dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]
    cmd = RawCodec()[dbc.MSG_DAMPER_CMD]
    echoes = {k: cmd.decode_raw(bytes(f.data)).CycleEcho for k, f in frames if f.can_id == cmd_id}
    n_cycles = max(k for k, _f in frames) + 1
    after = list(range(OUTAGE[1], n_cycles))
    assert after and all(echoes.get(k) == k for k in after)  # each answered in its own cycle
    assert app.faults["cycle_jump"] == 0
    assert driver.clock.jumps == 0
    assert driver.steps >= n_cycles - (OUTAGE[1] - OUTAGE[0])


def test_the_log_verdict_reports_the_outage_and_refuses_no_plant_cycle(outage, tmp_path) -> None:
    frames, _app, _driver = outage
    path = tmp_path / "bus.log"
    w = open_log_writer(path, start_s=DEFAULT_LOG_EPOCH_S)
    for k, f in frames:
        w(can.Message(timestamp=DEFAULT_LOG_EPOCH_S + k * CYCLE_S, arbitration_id=f.can_id, data=f.data,
                      is_extended_id=False))
    w.stop()
    c = commands_check(read_bus_log(path), mode="lockstep")
    n_cycles = max(k for k, _f in frames) + 1
    assert c["axle_frames_invalid"] == OUTAGE[1] - OUTAGE[0]
    assert c["axle_frames_refused"] == 0 and c["first_refused"] is None
    assert c["plant_cycles"] == n_cycles - (OUTAGE[1] - OUTAGE[0])
    assert c["missing"] == 0
