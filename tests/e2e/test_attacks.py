"""``cdc-sil fuzz --attacks``: each attack a real lockstep run with a hostile client on a loopback hub.

The attacker is a raw socketcand client sending CRC-valid frames built with ``dbc.e2e`` and
the next alive counters; every run is bounded (2.5 s simulated, a frame budget) and stops its
processes. The figures are computed from each run's bus log.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

#: the frame attacks (tools/faults/attacks/frames.py; the hub's have their own test)
FRAME_ATTACKS = ("spoof_commands", "spoof_out_of_range", "spoof_commands_secoc", "replay_commands_secoc",
                 "replay_axle", "counter_jump", "speed_zero")


@pytest.fixture(scope="module")
def attacks(tmp_path_factory):
    out = tmp_path_factory.mktemp("attacks")
    res = subprocess.run([sys.executable, "-m", "tools.cli", "fuzz", "--attacks", "--out", str(out),
                          "--attack-duration-s", "2.5", "--quiet", *(a for n in FRAME_ATTACKS for a in ("--attack", n))],
                         capture_output=True, text=True, timeout=900)
    results = {r["name"]: r for r in json.loads((out / "attacks.json").read_text())}
    return res, results, out


def _foreign_frames(run_dir, message: str, foreign) -> tuple[int, int]:
    """``(before, total)``: frames of ``message`` in the run's bus.log that ``foreign(data, seen)``
    says another sender sent, before the last ECU_DamperCmd and in all.

    The plant reads every frame the hub delivered to it before the command of its last cycle
    (the hub gives every receiver the same order, the logger's order), so it must have counted
    at least ``before`` of them; the ones after may reach it after it stopped reading, and how
    many do depends on the machine's load, not on the defence.
    """
    import dbc

    db = dbc.load_database()
    fid, cmd = db.get_message_by_name(message).frame_id, db.get_message_by_name("ECU_DamperCmd").frame_id
    frames = []
    for line in (run_dir / "bus.log").read_text().splitlines():
        can_id, data = line.split()[2].split("#")
        frames.append((int(can_id, 16), bytes.fromhex(data)))
    last_cmd = max(i for i, (c, _) in enumerate(frames) if c == cmd)
    seen: set[bytes] = set()
    before = total = 0
    for i, (c, data) in enumerate(frames):
        if c != fid:
            continue
        if foreign(data, seen):
            total += 1
            before += i < last_cmd
        seen.add(data)
    return before, total


def test_every_defence_holds_and_the_table_is_printed(attacks) -> None:
    res, results, out = attacks
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "| attack | frames sent | applied |" in res.stdout and (out / "attacks.md").read_text() == res.stdout
    assert set(results) >= {"spoof_commands", "spoof_out_of_range", "spoof_commands_secoc", "replay_commands_secoc",
                            "replay_axle", "counter_jump", "speed_zero"}
    for r in results.values():
        assert r["passed"] and not r["errors"], r
        # simulated time between bus-log frames of a lockstep run (not wall time): the flag is on
        # the next 100 ms counter frame whatever the machine's load
        assert r["detect_ms"] is not None and r["detect_ms"] <= 110.0, r


def test_a_spoofer_wins_cycles_without_secoc_and_is_flagged(attacks) -> None:
    r = attacks[1]["spoof_commands"]
    assert r["spoofs_sent"] > 500 and r["spoofs_applied"] > 0  # the reason for SecOC
    assert r["plant_counts"]["second_sender_commands"] > 0


def test_out_of_range_spoofs_are_refused_not_clipped(attacks) -> None:
    r = attacks[1]["spoof_out_of_range"]
    # from the plant's trace: no valve target outside [300, 1600] mA after the attack began
    assert r["spoofs_sent"] > 500 and r["spoofs_applied"] == 0
    assert r["plant_counts"]["out_of_range_commands"] > 0 and r["rejected_on_bus"] > 0


def test_with_secoc_no_spoof_and_no_replay_is_applied(attacks) -> None:
    spoof, replay = attacks[1]["spoof_commands_secoc"], attacks[1]["replay_commands_secoc"]
    assert spoof["spoofs_sent"] > 500 and spoof["spoofs_applied"] == 0 and spoof["honest_commands_lost"] == 0
    assert spoof["plant_commands_applied"] == spoof["cycles"]  # the ECU's, every cycle
    assert replay["replays_sent"] > 500 and replay["replays_applied"] == 0 and replay["refused_as_replay"] > 500


def test_replays_and_jumps_run_no_extra_cycle_and_move_no_clock(attacks) -> None:
    rep, jump = attacks[1]["replay_axle"], attacks[1]["counter_jump"]
    assert rep["replays_sent"] > 500 and rep["extra_commands"] == 0 and rep["stale_counted"] > 500
    assert jump["jumps_sent"] == 1 and jump["clock_moved"] == 0 and jump["jumps_counted"] == 1
    assert jump["log_cycle_step_ms"] == [2.0, 2.0] and jump["failsafe_cycles"] == 0
    assert abs(jump["ecu_sim_time_s"] - jump["plant_sim_time_s"]) <= 0.004


def test_a_second_plant_sending_speed_0_is_flagged(attacks) -> None:
    r = attacks[1]["speed_zero"]
    assert r["frames_sent"] > 50 and r["second_sender_counted"] > 50 and r["status_flagged_share"] == 1.0
    # the plant's own ID from another sender: every one the plant read before its last cycle
    # ended is counted (the attacker's say 0 km/h; the plant drives at 45-100 km/h)
    speed = attacks[2] / "attacks" / "speed_zero"
    import dbc

    msg = dbc.load_database().get_message_by_name("PLANT_VehicleSpeed")
    before, total = _foreign_frames(speed, "PLANT_VehicleSpeed",
                                    lambda data, seen: msg.decode(data)["VehicleSpeed"] == 0)
    assert total == r["frames_sent"]
    assert before <= r["plant_own_id_counted"] <= r["frames_sent"]


def test_replayed_plant_frames_are_masquerades_to_the_plant(attacks) -> None:
    r = attacks[1]["replay_axle"]
    run_dir = attacks[2] / "attacks" / "replay_axle"
    # a replay is a byte-for-byte copy of an earlier frame (a plant frame never repeats: its
    # CycleCounter, or the body's alive counter with fresh noise, moves every cycle)
    axle = _foreign_frames(run_dir, "PLANT_AccelAxle", lambda data, seen: data in seen)
    body = _foreign_frames(run_dir, "PLANT_AccelBody", lambda data, seen: data in seen)
    assert axle[1] + body[1] == r["replays_sent"] > 500  # every replay is in the log
    assert axle[0] + body[0] <= r["plant_own_id_counted"] <= r["replays_sent"]
