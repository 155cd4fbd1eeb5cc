"""``cdc-sil run --frame-faults`` end to end: 100 plant cycles of corrupt PLANT_AccelAxle CRCs.

The test bench's finding: the lockstep ECU never stepped again after the outage (501 steps of
1500, 900 cycle jumps) and the run still exited 0 ("500 plant cycles, 500 answered"). In the
one-process mode (the same LockstepDriver and logger as the processes' run, no wall-clock
waits) the ECU answers every cycle after the outage, the verdict counts every valid axle
frame as a plant cycle and reports the outage's invalid frames.
"""

from __future__ import annotations

import json

import pytest

from tools.sil.inprocess import run_in_process

pytestmark = pytest.mark.slow  # a 3 s simulated run: ~15 s at a load of 8

OUTAGE = (500, 600)


def test_the_ecu_answers_every_cycle_after_a_100_cycle_axle_outage(tmp_path) -> None:
    faults = tmp_path / "faults.json"
    faults.write_text(json.dumps([{"kind": "corrupt_crc", "message": "PLANT_AccelAxle",
                                   "start_cycle": OUTAGE[0], "end_cycle": OUTAGE[1]}]))
    out = tmp_path / "run"
    # the in-process run (as ``cdc-sil run --in-process``) in this test's process: no start-up
    r = run_in_process(None, out=out, duration_s=3.0, frame_faults=str(faults), passive=False, plots=False)
    summary = r.summary
    integ = summary["integrity"]
    cm, nodes = integ["commands"], integ["nodes"]
    n_cycles, lost = 1500, OUTAGE[1] - OUTAGE[0]
    assert cm["axle_frames_invalid"] == lost
    assert cm["axle_frames_refused"] == 0
    assert cm["plant_cycles"] == n_cycles - lost
    assert cm["missing"] == 0 and cm["late"] == 0
    assert nodes["ecu_steps"] == n_cycles - lost
    assert nodes["plant_deadline_misses"] == lost
    assert r.exit_code == 0, r.report
