"""tools.verdicts.integrity: a run's losses and deadline misses read from its bus log.

Each test writes a small log as a run would (plant frames per cycle, the ECU's command
after each axle frame) with one fault, and checks that the log-based figures find it while
the nodes' own counters, which may say otherwise, are only reported beside them.
"""

from __future__ import annotations

import can
import pytest

import dbc
from dbc.codec import RawCodec
from dbc.e2e import protected
from tools.sil.report import (EXIT_CHECK_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_PROCESS_FAILED,
                              integrity_lines, run_result)
from tools.verdicts.integrity import MAX_ECHO_AGE_CYCLES, check_run

CYCLE_S = 0.002
CODEC = RawCodec()


def _frame(name: str, values: dict, k: int) -> tuple[int, bytes]:
    c = CODEC[name]
    return c.frame_id, protected(c.frame_id, c.encode(**values), k % 15)


def axle(k: int) -> tuple[int, bytes]:
    return _frame(dbc.MSG_ACCEL_AXLE, {"CycleCounter": k & 0xFFFF, "AccAxleFront": 0, "AccAxleRear": 0}, k)


def body(k: int) -> tuple[int, bytes]:
    return _frame(dbc.MSG_ACCEL_BODY, {"AccBodyFront": 0, "AccBodyRear": 0, "AccBodyCoM": 0}, k)


def command(echo: int, k: int) -> tuple[int, bytes]:
    return _frame(dbc.MSG_DAMPER_CMD, {"CmdStatus": 0, "CycleEcho": echo & 0xFFFF, "I_Front_mA": 800,
                                       "I_Rear_mA": 800}, k)


def lockstep_run(n: int, *, skip_cmd=(), late_cmd=(), start: int = 0):
    """(t_s, id, data) of ``n`` lockstep cycles: body, axle, then the command (or a fault)."""
    out = []
    late = []
    for k in range(start, start + n):
        t = k * CYCLE_S
        out.append((t, *body(k)))
        out.append((t, *axle(k)))
        for t_k, (fid, data) in late:
            out.append((t_k, fid, data))
        late = []
        if k in skip_cmd:
            continue
        if k in late_cmd:  # the plant timed out: the answer comes after the next cycle's frames
            late.append((t, command(k, k)))
            continue
        out.append((t, *command(k, k)))
    return out


def write_log(path, frames) -> str:
    with can.Logger(str(path)) as w:
        for t, fid, data in frames:
            w(can.Message(timestamp=t, arbitration_id=fid, data=data, is_extended_id=False, channel="cdc0"))
    return str(path)


def stats(frames) -> tuple[dict, dict]:
    """plant.json and ecu.json as the nodes would write them for exactly these frames."""
    names = {fid: n for n, fid in dbc.FRAME_IDS.items()}
    plant, ecu = {}, {}
    for _t, fid, _d in frames:
        name = names[fid]
        side = ecu if name.startswith("ECU_") else plant
        side[name] = side.get(name, 0) + 1
    return ({"frames_sent_bus": plant, "send_errors": 0, "app": {"deadline_misses": 0}},
            {"frames_sent_bus": ecu, "send_errors": 0, "steps": 0})


def test_a_clean_run_has_integrity(tmp_path):
    frames = lockstep_run(300)
    plant, ecu = stats(frames)
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=plant, ecu=ecu, logger=None)
    assert r["ok"] and r["failures"] == []
    assert r["commands"]["plant_cycles"] == 300 and r["commands"]["answered_in_time"] == 300
    assert r["frames"]["missing_total"] == 0 and r["frames"]["extra_total"] == 0
    # the nodes' own counts are reported beside, not used: a missing logger.json is unknown
    assert r["nodes"]["logger_received"] is None and r["nodes"]["stats_files_missing"] == ["logger"]


def test_frames_sent_but_not_logged_are_lost_whatever_the_logger_says(tmp_path):
    frames = lockstep_run(200)
    plant, ecu = stats(frames)
    logged = frames[:-90]  # the logger died: its tail never reached the file
    r = check_run(write_log(tmp_path / "bus.log", logged), mode="lockstep", plant=plant, ecu=ecu,
                  logger={"frames_total": len(frames), "written": len(frames)})
    lost = r["frames"]["missing_by_message"]
    assert sum(lost.values()) == 90 == r["frames"]["missing_total"]
    assert lost[dbc.MSG_DAMPER_CMD] == 30 and lost[dbc.MSG_ACCEL_AXLE] == 30
    assert not r["ok"] and any("90 frames lost" in f for f in r["failures"])
    assert r["nodes"]["logger_written"] == len(frames)  # beside, never instead


def test_a_missing_stats_file_makes_the_loss_unknown_not_zero(tmp_path):
    frames = lockstep_run(50)
    plant, _ecu = stats(frames)
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=plant, ecu=None, logger=None)
    fr = r["frames"]
    assert fr["missing_total"] is None and fr["by_message"][dbc.MSG_DAMPER_CMD]["sent"] is None
    # every message the ECU sends (by the DBC), its diagnostic responses too
    assert set(fr["unknown"]) == {m.name for m in dbc.load_database().messages if m.senders == ["ECU"]}
    assert {dbc.MSG_DAMPER_CMD, dbc.MSG_ECU_STATUS, dbc.MSG_FAULT_COUNTERS} <= set(fr["unknown"])
    assert fr["by_message"][dbc.MSG_ACCEL_AXLE]["missing"] == 0  # what is known is still reported
    assert any("sent by the ecu: unknown" in f for f in r["failures"])
    text = "\n".join(integrity_lines({"integrity": r}))
    assert "lost unknown (ecu.json, logger.json missing" in text and "ECU steps unknown" in text


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_cycle_without_its_command_is_a_deadline_miss(tmp_path, mode):
    frames = lockstep_run(100, skip_cmd={40, 41, 77})
    plant, ecu = stats(frames)
    r = check_run(write_log(tmp_path / "bus.log", frames), mode=mode, plant=plant, ecu=ecu)
    cm = r["commands"]
    assert (cm["plant_cycles"], cm["missing"], cm["late"], cm["deadline_misses"]) == (100, 3, 0, 3)
    assert cm["first_missing_t_s"] == pytest.approx(40 * CYCLE_S)
    # the plant's counter said 0: the log says 3, and the log is what counts
    assert not r["ok"] and any("3 of 100 plant cycles" in f for f in r["failures"])


def test_lockstep_a_command_after_the_next_cycle_is_late(tmp_path):
    frames = lockstep_run(60, late_cmd={10, 30})
    plant, ecu = stats(frames)
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=plant, ecu=ecu)
    cm = r["commands"]
    assert (cm["missing"], cm["late"], cm["answered_in_time"]) == (0, 2, 58)
    assert any("answered late" in f for f in r["failures"])
    assert r["frames"]["missing_total"] == 0  # nothing lost: only late


def test_realtime_a_command_later_than_one_cycle_is_late(tmp_path):
    frames = []
    for k in range(50):
        t = 1000.0 + k * CYCLE_S
        frames += [(t, *axle(k)), (t + (3.1 if k == 20 else 0.4) * 1e-3, *command(k, k))]
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="realtime", plant=None, ecu=None)
    assert (r["commands"]["late"], r["commands"]["answered_in_time"]) == (1, 49)


def test_the_counter_wraps_and_stale_echoes_answer_nothing(tmp_path):
    frames = lockstep_run(40, start=65536 - 20)  # CycleCounter 65516 .. 65535, 0 .. 19
    frames.insert(10, (0.0, *command(12345, 3)))  # an echo of no cycle of this run
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=None, ecu=None)
    cm = r["commands"]
    assert (cm["plant_cycles"], cm["answered_in_time"], cm["missing"]) == (40, 40, 0)
    assert cm["unmatched_commands"] == 1 and MAX_ECHO_AGE_CYCLES < (65516 + 4 - 12345)


def test_an_ecu_that_never_answered_made_no_steps(tmp_path):
    frames = [f for f in lockstep_run(80) if f[1] != dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]]
    plant, ecu = stats(frames)
    ecu["steps"] = 0
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=plant, ecu=ecu)
    assert r["failures"] == ["the ECU made no steps: no ECU_DamperCmd in the log for 80 plant cycles"]


def test_an_unreadable_log_fails_with_its_reason(tmp_path):
    bad = tmp_path / "bus.log"
    bad.write_text("(0.000000) cdc0 110#00\nthis is no frame\n")
    r = check_run(bad, mode="lockstep", plant=None, ecu=None)
    assert not r["ok"] and not r["log"]["readable"] and "cannot be read" in r["failures"][0]
    r = check_run(tmp_path / "none.log", mode="lockstep", plant=None, ecu=None)
    assert not r["ok"] and "cannot be read" in r["failures"][0]


def _summary(**kw) -> dict:
    s = {"complete": True, "interrupted": False, "sim_time_s": 10.0,
         "processes": {"hub": {"returncode": 0}, "logger": {"returncode": 0}, "ecu": {"returncode": 143},
                       "plant": {"returncode": 0}},
         "faults": {"process_events": []}, "integrity": {"failures": []}}
    s.update(kw)
    return s


def test_the_exit_code_rule():
    assert run_result(_summary()) == {"exit_code": EXIT_OK, "state": "OK", "reasons": []}
    lost = _summary(integrity={"failures": ["5 frames lost: ..."]})
    assert run_result(lost)["exit_code"] == EXIT_CHECK_FAILED
    died = _summary(faults={"process_events": [{"process": "logger", "returncode": -9, "last_output": "x"}]},
                    integrity={"failures": ["5 frames lost: ..."]})
    r = run_result(died)
    assert r["exit_code"] == EXIT_PROCESS_FAILED and r["state"] == "FAILED"
    assert r["reasons"] == ["the logger exited with code -9 during the run (x)", "5 frames lost: ..."]
    unclean = _summary(processes={"ecu": {"returncode": -9}})  # killed at the stop: no clean stop
    assert run_result(unclean)["reasons"] == ["the ecu did not stop cleanly (exit code -9)"]
    short = _summary(complete=False, sim_time_s=4.2)
    assert run_result(short)["exit_code"] == EXIT_PROCESS_FAILED
    assert "did not reach the scenario's end (4.200 s" in run_result(short)["reasons"][0]
    assert run_result(_summary(complete=False, interrupted=True))["exit_code"] == EXIT_INTERRUPTED


def secured_command(echo: int) -> tuple[int, bytes]:
    """ECU_DamperCmdSecured for cycle ``echo`` (the MAC is not checked from the log: any value)."""
    c = CODEC[dbc.MSG_DAMPER_CMD_SECURED]
    return c.frame_id, c.encode(CmdStatus=0, I_Front_mA=800, I_Rear_mA=800, FreshnessValue=echo & 0xFF,
                                SecOC_MAC=0x123456)


def test_secoc_commands_answer_their_cycles_by_the_freshness_value(tmp_path):
    cmd_id = dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]
    frames = [(t, fid, d) if fid != cmd_id else (t, *secured_command(CODEC[dbc.MSG_DAMPER_CMD].decode_raw(d).CycleEcho))
              for t, fid, d in lockstep_run(300)]
    del frames[3 * 120 + 2]  # cycle 120 without its command
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=None, ecu=None)
    cm = r["commands"]
    assert (cm["plant_cycles"], cm["commands"], cm["answered_in_time"], cm["missing"]) == (300, 299, 299, 1)
    assert cm["first_missing_t_s"] == pytest.approx(120 * CYCLE_S)


def test_a_replayed_axle_frame_is_no_plant_cycle_and_a_restart_is_one(tmp_path):
    frames = lockstep_run(100)
    # another sender replays cycle 10's axle frame after cycle 50 (the ECU does not answer it)
    frames.insert(3 * 51, (50 * CYCLE_S, *axle(10)))
    # the plant restarts after cycle 99: counter 0 again, and the ECU takes it as a new base
    frames += [(t + 0.5, fid, d) for t, fid, d in lockstep_run(20)]
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=None, ecu=None)
    cm = r["commands"]
    assert (cm["plant_cycles"], cm["answered_in_time"], cm["missing"], cm["late"]) == (120, 120, 0, 0)


def test_valid_axle_frames_no_cycle_took_fail_a_run_without_another_sender(tmp_path) -> None:
    # 100 plant cycles missing from the log, then 20 axle frames the ECU, refusing them as
    # jumps, never answered (the lockstep bug of a long outage): no plant cycle takes them
    frames = lockstep_run(10)
    frames += [(k * CYCLE_S, *axle(k)) for k in range(110, 130)]
    plant, ecu = stats(frames)
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=plant, ecu=ecu)
    cm = r["commands"]
    assert cm["axle_frames_refused"] == 20
    assert cm["first_refused"] == {"t_s": round(110 * CYCLE_S, 6), "counter": 110}
    assert cm["plant_cycles"] == 10
    assert not r["ok"]
    assert any("20 valid PLANT_AccelAxle frames that no plant cycle took" in f for f in r["failures"])
    assert run_result({"complete": True, "integrity": r})["exit_code"] == EXIT_CHECK_FAILED


def test_the_body_frames_of_an_axle_outage_let_the_verdict_take_the_cycles_after_it(tmp_path) -> None:
    frames = lockstep_run(10)
    frames += [(k * CYCLE_S, *body(k)) for k in range(10, 110)]  # axle and command missing
    frames += lockstep_run(20, start=110)
    plant, ecu = stats(frames)
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=plant, ecu=ecu)
    assert r["commands"]["axle_frames_refused"] == 0
    assert r["commands"]["plant_cycles"] == 30 and r["commands"]["missing"] == 0
    assert r["ok"], r["failures"]


def test_refused_axle_frames_of_another_sender_are_reported_not_failed(tmp_path) -> None:
    frames = lockstep_run(10)
    frames.insert(5, (4 * CYCLE_S, *axle(4 + 900)))  # a forged +900 (an attack's frame)
    plant, ecu = stats(lockstep_run(10))  # the plant did not send it
    r = check_run(write_log(tmp_path / "bus.log", frames), mode="lockstep", plant=plant, ecu=ecu)
    assert r["commands"]["axle_frames_refused"] == 1
    assert r["frames"]["by_message"][dbc.MSG_ACCEL_AXLE]["extra"] == 1
    assert not any("no plant cycle took" in f for f in r["failures"])
    assert "1 valid axle frames no plant cycle took" in "\n".join(integrity_lines({"integrity": r}))


def _rows_between(m, lo: int, hi: int):
    """The frames of MessageRows ``m`` whose log row is in [lo, hi) (one block of a stream)."""
    import dataclasses

    sel = (m.row >= lo) & (m.row < hi)
    return dataclasses.replace(m, row=m.row[sel], t_s=m.t_s[sel], t_rel_s=m.t_rel_s[sel], dlc_ok=m.dlc_ok[sel],
                               crc_ok=m.crc_ok[sel], _raw={k: v[sel] for k, v in m._raw.items()})


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_streamed_check_in_small_blocks_gives_the_whole_logs_figures(tmp_path, mode):
    """Fed block after block (as scan_bus_log feeds it), the check finds what it finds in the
    whole log: a restarted plant (a rebase), a replayed axle frame, a repeated counter, a
    missing and a late command, cut across blocks of 7 frames."""
    import random

    from tools.logs.table import read_bus_log, scan_bus_log
    from tools.verdicts.integrity import CommandsCheck, commands_check, read_run_log

    frames = lockstep_run(120, skip_cmd={30}, late_cmd={40})
    frames += [(frames[-1][0] + CYCLE_S * (i + 1), *f) for i, f in enumerate(
        [axle(7), command(7, 1), axle(7), body(3), axle(8), command(8, 2)])]  # a new time base at counter 7
    frames += lockstep_run(60, start=9)
    rnd = random.Random(5)
    for _ in range(20):  # replays of older frames, in time order
        i = rnd.randrange(len(frames))
        frames.insert(rnd.randrange(i, len(frames)), (0.0, frames[i][1], frames[i][2]))
    t = 0.0
    frames = [(t := max(t, f[0]), f[1], f[2]) for f in frames]
    path = write_log(tmp_path / "bus.log", frames)
    log = read_bus_log(path)
    whole = commands_check(log, mode=mode)
    assert whole["axle_frames_refused"] > 0 and whole["missing"] >= 1
    check = CommandsCheck(mode=mode)
    most = 0
    for lo in range(0, log.n_frames, 7):
        check.feed({n: _rows_between(log[n], lo, lo + 7) for n in check.names})
        most = max(most, len(check._first_t))
    assert most <= MAX_ECHO_AGE_CYCLES + 1  # it holds the cycles a command may answer, not the run's
    assert check.result() == whole
    assert check._clock.restarts >= 1  # the ECU's new time base was taken
    streamed_log, streamed = read_run_log(path, mode=mode)
    assert streamed == whole
    assert streamed_log.count(dbc.MSG_ACCEL_AXLE) == len(log[dbc.MSG_ACCEL_AXLE])
    with pytest.raises(KeyError, match="counted, not kept"):
        streamed_log[dbc.MSG_ACCEL_AXLE]
    assert scan_bus_log(path, keep=()).count(dbc.MSG_DAMPER_CMD) == len(log[dbc.MSG_DAMPER_CMD])
