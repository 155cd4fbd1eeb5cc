"""Process faults: the ECU SIGKILLed and restarted, the plant SIGKILLed, the hub stopped.

Real processes on ephemeral ports, run by the scenarios of :mod:`tools.faults.process_faults` (what
``cdc-sil fuzz --process-faults`` reports). Each survivor must detect the loss within its
deadline, do the safe thing (plant: hold the last current, then its default current after
``command_timeout_s``; ECU: failsafe), report it, and follow the peer again when it comes
back; ``cdc-sil run`` must report what happened and leave no process behind (a /proc scan
for the test's output directory, which every child carries on its command line).

Beyond the scenario's own verdict, the tests check the files independently:

- ECU killed: in the plant's trace the valve target holds the last command, then equals the
  default current until commands resume, then follows the new ECU's commands cycle by cycle;
- plant killed: the ECU's lone commands ramp to the failsafe current;
- hub stopped: plant, ECU and logger reconnect, and the log goes on after the outage;
- a run whose plant dies exits non-zero with one line and stops every child.

Wall-clock detection times are held to the rule, not to a speed: the node's own event
says it applied its rule (three misses, the peer timeout), the time measured here is no
shorter than the rule allows, and it is within a deadline that holds at a load average of
8 on 2 cores but that a node stuck or waiting many times too long would miss.
"""

from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fault_procs import cdc_sil, kill_mentioning, pid_of, wait_none_left, wait_text
from tools.faults import process_faults as pf
from tools.sil.report import EXIT_PROCESS_FAILED
from waits import file_size, wait_until

pytestmark = pytest.mark.slow  # real process sets with seconds of wall-clock outages

RUN_TIMEOUT_S = 120
CYCLE_S = 0.002
#: what a loaded machine (load average 8 on 2 cores) adds to a wall-clock detection [s]
LOADED_MACHINE_S = 2.0
#: measurement slack of a lower bound: the watcher's poll and the event's rounding [s]
CLOCK_SLACK_S = 0.05


@pytest.fixture
def out(tmp_path):
    d = tmp_path / "run"
    yield d
    kill_mentioning(str(tmp_path))  # whatever a failed test left running


def test_ecu_sigkill_mid_run_then_restart(out: Path) -> None:
    """The plant holds, goes to its default current, reports the ECU lost; a restarted ECU
    takes over again; the run completes, reports it all and leaves nothing behind."""
    from plant.node import LOST_AFTER_MISSES

    r = pf.ecu_kill_restart(out)
    # the scenario's verdict without its idle-machine wall deadline (checked below, widened)
    # the run's own ECU died: exit 3, whatever the restarted one did
    assert r["run_exit_code"] == EXIT_PROCESS_FAILED and r["errors"] == [], r
    assert r["peer_events"] == ["ecu_lost", "ecu_back"], r
    assert r["commands_in_range"] and r["leftover_processes"] == [], r
    assert r["default_current_after_s"] <= r["command_timeout_s"] + CYCLE_S + 1e-9
    # the plant applied its rule: lost after LOST_AFTER_MISSES commands missed in a row, each
    # a lockstep timeout; the first may have been under way at the kill
    lost = [e for e in json.loads((out / "plant.json").read_text())["peer_events"] if e["event"] == "ecu_lost"]
    assert lost[0]["detail"].startswith(f"{LOST_AFTER_MISSES} cycles without a command"), lost
    t_rule = (LOST_AFTER_MISSES - 1) * pf.LOCKSTEP_TIMEOUT_S
    assert t_rule - CLOCK_SLACK_S <= r["detected_after_wall_s"] <= r["detection_deadline_wall_s"] + LOADED_MACHINE_S, r
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] and s["processes"]["ecu"]["returncode"] == -signal.SIGKILL
    assert [e["event"] for e in s["faults"]["peer_events"]["plant"]] == ["ecu_lost", "ecu_back"]
    events = {e["event"]: e["t_s"] for e in json.loads((out / "plant.json").read_text())["app"]["events"]}
    assert set(events) == {"command_timeout", "commands_resumed"}, events
    t_last, t_timeout = r["last_command_t_s"], events["command_timeout"]
    with np.load(out / "trace.npz") as z:
        t, tf, tr = z["t_s"], z["target_front_a"], z["target_rear_a"]
    hold = (t > t_last + 1.5 * CYCLE_S) & (t < t_timeout - 0.5 * CYCLE_S)
    assert hold.sum() >= 40 and np.ptp(tf[hold]) == 0 and np.ptp(tr[hold]) == 0
    default = (t > t_timeout + 0.5 * CYCLE_S) & (t < events["commands_resumed"] - 0.5 * CYCLE_S)
    assert default.sum() > 100 and np.allclose(tf[default], r["default_current_a"])
    # the new ECU's commands drive the valves: the target of cycle k+1 is the command echoing k
    seq = pf._log_sequence(out / "bus.log")
    cmd = {e[2]: (e[3], e[4]) for e in seq if e[0] == "cmd" and e[2] * CYCLE_S > events["commands_resumed"]}
    ks = [k for k in range(len(t)) if t[k] > events["commands_resumed"] + 0.05 and k - 1 in cmd]
    match = sum(abs(tf[k] - cmd[k - 1][0] * 1e-3) < 1e-6 and abs(tr[k] - cmd[k - 1][1] * 1e-3) < 1e-6 for k in ks)
    assert len(ks) > 100 and match >= 0.99 * len(ks), (match, len(ks))
    assert wait_none_left(str(out)) == []


def test_plant_sigkill_ecu_fails_safe_and_follows_a_new_plant(out: Path) -> None:
    """Hub, logger, ECU and two plants: the ECU detects the lost plant within its peer timeout,
    commands the failsafe on its own within the hold, and leaves it by itself behind a new plant."""
    from ecu.config import EcuConfig

    r = pf.plant_kill(out)
    # the scenario's verdict without its idle-machine wall deadline (checked below, widened)
    assert r["errors"] == [] and r["peer_events"] == ["plant_lost", "plant_back"], r
    # the second plant's planned end may be seen as a loss before the ECU is stopped
    assert r["peer_events_after_second_plant"] in ([], ["plant_lost"]), r
    assert r["commands_in_range"] and r["internal_faults"] == 0 and r["leftover_processes"] == [], r
    dl = r["deadlines_s"]
    # after the kill (the kill time is taken once the plant has been reaped, so a little
    # after it), and within the peer timeout plus what a loaded machine adds
    assert 0 < r["detected_after_wall_s"] <= r["peer_timeout_s"] + pf.WALL_MARGIN_S + LOADED_MACHINE_S, r
    assert r["failsafe_after_s"] is not None and r["recovered_after_s"] is not None, r
    assert r["failsafe_after_s"] <= dl["failsafe_s"] and r["recovered_after_s"] <= dl["recovery_s"]
    assert r["commands_alone"] > 100 and r["failsafe_current_reached"]
    ecu = json.loads((out / "ecu.json").read_text())
    assert ecu["self_steps"] > 100 and ecu["app_faults"]["internal"] == 0
    cfg = EcuConfig()
    seq = pf._log_sequence(out / "bus.log")
    cmds = [e for e in seq if e[0] == "cmd"]
    assert all(cfg.current_min_ma <= e[3] <= cfg.current_max_ma and cfg.current_min_ma <= e[4] <= cfg.current_max_ma
               for e in cmds)
    assert wait_none_left(str(out)) == []


def test_plant_sigkill_in_a_run_is_reported_and_nothing_left(out: Path) -> None:
    """``cdc-sil run`` whose plant dies: a non-zero exit with one line naming the plant and its
    exit status, every child stopped, the log so far readable."""
    import os

    import can

    p = cdc_sil(["run", "--out", str(out), "--duration-s", "20", "--no-passive", "--no-plots"])
    try:
        assert wait_text(out / "logs" / "plant.stderr", "plant: ready"), "the plant never started"
        # mid-run: the logger has written a few hundred frames (its file fills in 8 KiB blocks)
        wait_until(lambda: file_size(out / "bus.log") >= 16 << 10, "the run's log to reach 16 KiB")
        os.kill(pid_of(out, "plant.json", "plant"), signal.SIGKILL)
        so, se = p.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        p.kill()
        so, se = p.communicate()
        pytest.fail(f"cdc-sil run did not end within {RUN_TIMEOUT_S} s")
    assert p.returncode != 0
    lines = [ln for ln in se.splitlines() if ln.startswith("cdc-sil run:")]
    assert lines and "plant" in lines[-1] and "-9" in lines[-1], se[-1500:]
    assert "Traceback" not in se
    assert wait_none_left(str(out)) == []
    assert sum(1 for _ in can.LogReader(str(out / "bus.log"))) > 100


def test_hub_stop_and_restart_everyone_reconnects(out: Path) -> None:
    """The run's hub stopped for 1.5 s and started again on its port: plant, ECU and logger
    see the loss and reconnect, the plant goes to its default current meanwhile, the run
    completes and the log goes on after the outage."""
    r = pf.hub_stop(out)
    assert r["ok"], r
    plant = json.loads((out / "plant.json").read_text())
    ecu = json.loads((out / "ecu.json").read_text())
    logger = json.loads((out / "logger.json").read_text())
    assert [e["event"] for e in plant["bus_events"]] == ["bus_lost", "bus_back"]
    assert [e["event"] for e in logger["bus_events"]] == ["bus_lost", "bus_back"]
    assert [e["event"] for e in plant["app"]["events"]] == ["command_timeout", "commands_resumed"]
    sent = sum(plant["frames_sent_bus"].values()) + sum(ecu["frames_sent_bus"].values())
    # only frames written into the dying connection before a sender saw the loss are missing
    assert sent - 10 <= logger["frames_total"] <= sent, (logger["frames_total"], sent)
    # lost before back; the plant was back within its reopen period (1 s) of the new hub,
    # plus the new hub's start-up and what a loaded machine adds
    assert logger["bus_events"][0]["t_wall"] < logger["bus_events"][1]["t_wall"]
    assert 0 < r["reconnected_after_hub_up_wall_s"] <= 1.0 + LOADED_MACHINE_S + 3.0, r
    # the loss is seen after the hub was asked to stop, never before
    assert 0 <= r["detected_after_wall_s"] <= 1.0 + LOADED_MACHINE_S, r
    assert wait_none_left(str(out)) == []
