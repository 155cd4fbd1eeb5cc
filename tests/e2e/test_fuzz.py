"""``cdc-sil fuzz --quick`` end to end: real processes on an ephemeral hub, every check held.

One run (about 20 s wall on two cores) is shared by the tests of this module. The figures
asserted are the fuzz verdicts (docs/design.md#verdicts): frames injected by kind, ECU crashes
0, out-of-range commands 0, each kind flagged on ECU_FaultCounters within its deadline, the
CRC storm taking the ECU to failsafe within its deadline and back by itself within the
stated recovery time, frames logged equal to frames sent, and no process left behind.
"""

from __future__ import annotations

import json
import subprocess
from collections import Counter

import pytest

from fault_procs import cdc_sil, kill_mentioning, wait_none_left
from tools.faults.inject import ECU_INPUTS, KINDS

pytestmark = pytest.mark.slow  # one fuzz run with injector and process faults

RUN_TIMEOUT_S = 150
#: distinct wrong-length frames: 3 ECU inputs x the 8 DLCs 0..8 that are not their own
WRONG_LENGTH_PAIRS = 3 * 8


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    out = tmp_path_factory.mktemp("fuzz") / "out"
    p = cdc_sil(["fuzz", "--quick", "--quiet", "--out", str(out)])
    try:
        stdout, stderr = p.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        p.kill()
        stdout, stderr = p.communicate()
        kill_mentioning(str(out))
        pytest.fail(f"cdc-sil fuzz did not finish in {RUN_TIMEOUT_S} s: {stderr[-2000:]}")
    left = wait_none_left(str(out))
    kill_mentioning(str(out))
    rep = json.loads((out / "fuzz.json").read_text()) if (out / "fuzz.json").exists() else None
    return {"rc": p.returncode, "stdout": stdout, "stderr": stderr, "report": rep, "left": left, "out": out}


def test_fuzz_passes_and_prints_the_table(fuzz) -> None:
    assert fuzz["report"] is not None, fuzz["stderr"][-2000:]
    failed = [k for k, v in fuzz["report"]["checks"].items() if not v]
    assert fuzz["rc"] == 0 and not failed, (failed, fuzz["stdout"][-3000:])
    assert "| crc_storm |" in fuzz["stdout"] and (fuzz["out"] / "fuzz.md").exists()


def test_no_process_left_behind(fuzz) -> None:
    assert fuzz["left"] == []


def test_every_kind_injected_and_flagged(fuzz) -> None:
    rep = fuzz["report"]
    assert set(rep["injected"]) == set(KINDS) and all(rep["injected"][k] > 0 for k in KINDS)
    by_kind = {e["kind"]: e for e in rep["episodes"]}
    for k in KINDS:
        e = by_kind[k]
        assert e["flagged"] and e["counter_delta"] > 0, e
        # the ECU counts it (log replay) and the next status frame shows it within the deadline
        assert e["counted_s"] is not None and e["flag_latency_s"] <= rep["deadlines_s"]["flag_s"], e
    # one count per frame where nothing else can interfere (counters far from saturation)
    for k in ("random_id", "wrong_length", "bad_crc", "error_frame"):
        assert by_kind[k]["counter_delta"] == by_kind[k]["frames"], by_kind[k]
    # the wrong lengths, from the bus log: every frame of an ECU input with a DLC other than
    # its own is an injected one, one frame per injection and each a new (input, DLC) pair
    # until the rotation over the three inputs' 8 wrong DLCs comes round. A loaded injector
    # skips late injections (by design), so how many went out is the machine's, not a test's.
    wrong = _wrong_lengths_in_log(fuzz["out"] / "bus.log")
    n = by_kind["wrong_length"]["frames"]
    assert sum(wrong.values()) == n, (wrong, n)
    assert len(wrong) == min(n, WRONG_LENGTH_PAIRS), wrong


def _wrong_lengths_in_log(log) -> Counter:
    """(CAN ID, DLC) -> frames in ``log`` of an ECU input message with a DLC not its own."""
    import dbc
    from tools.logs.reader import read_log_frames

    db = dbc.load_database()
    own = {db.get_message_by_name(n).frame_id: db.get_message_by_name(n).length for n in ECU_INPUTS}
    return Counter((f.can_id, len(f.data)) for f in read_log_frames(log)
                   if not f.is_extended_id and not f.is_error_frame and f.can_id in own
                   and len(f.data) != own[f.can_id])


def test_no_crash_no_out_of_range_command(fuzz) -> None:
    rep = fuzz["report"]
    assert rep["crashes"] == 0 and rep["ecu"]["internal_faults"] == 0
    c = rep["commands"]
    assert c["out_of_range"] == 0 and c["bad_crc"] == 0 and c["count"] > 1000
    assert c["i_min_ma"] <= c["min_ma"] <= c["max_ma"] <= c["i_max_ma"]


def test_one_command_per_plant_cycle_from_the_bus_log(fuzz) -> None:
    """Every CycleEcho at most once and every plant cycle answered, counted from the decoded log."""
    per = fuzz["report"]["commands_per_cycle"]
    assert per["max_per_cycle"] == 1 and per["n_answered_more_than_once"] == 0, per
    assert per["axle_cycles_without_command"] == 0 and per["cycles_answered"] > 1000, per
    assert fuzz["report"]["checks"]["one_command_per_cycle"]


def test_storm_failsafe_and_recovery_within_deadlines(fuzz) -> None:
    rep = fuzz["report"]
    storm = next(e for e in rep["episodes"] if e["kind"] == "crc_storm")
    dl = rep["deadlines_s"]
    # the clock starts at the storm's first injection, or at the last usable sample the log
    # shows in it when a loaded machine starved the injector (tests/unit/test_fuzz_storm_verdict.py)
    assert storm["storm_delivered"] and storm["failsafe_entered_s"] >= 0, storm
    assert 0 <= storm["failsafe_latency_s"] <= dl["failsafe_s"], storm
    assert 0 <= storm["recovery_s"] <= dl["recovery_s"], storm
    # single, sparse faults never take the ECU to failsafe
    for e in rep["episodes"]:
        if e["kind"] in ("random_id", "wrong_length", "error_frame", "burst"):
            assert e["failsafe_cycles"] == 0, e


def test_frames_logged_equal_sent(fuzz) -> None:
    fr = fuzz["report"]["frames"]
    assert fr["mismatch_by_id"] == {} and fr["logged_total"] == fr["sent_total"] > 10_000


def test_burst_near_the_bus_limit(fuzz) -> None:
    burst = next(e for e in json.loads((fuzz["out"] / "injector.json").read_text())["episodes"]
                 if e["kind"] == "burst")
    # a burst, not one frame per plant cycle (500 frames/s); the share of the bus limit the
    # injector reaches is the machine's (a loaded one gets well under 80 %), not a test's
    floor_fps = 0.25 * burst["burst_rate_fps"]
    assert floor_fps > 500 and burst["achieved_fps"] >= floor_fps, burst
