"""Process faults: the ECU SIGKILLed and restarted, the plant SIGKILLed, the hub stopped.

Real processes on ephemeral ports. Each survivor must detect the loss within its deadline,
do the safe thing (plant: hold the last current, then its default current after
``command_timeout_s``; ECU: failsafe), report it, and follow the peer again when it comes
back; ``cdc-sil run`` must report what happened and leave no process behind (a /proc scan
for the test's output directory, which every child carries on its command line).

Deadlines checked:

- plant, ECU lost: the valve target holds the last command and goes to the default current
  ``command_timeout_s`` (simulated) after the last command, within one cycle;
- ECU, plant lost: ``plant_lost`` within ``--peer-timeout-s`` (+0.3 s of scheduling) of wall
  time, then the failsafe bit within ``failsafe_hold_ns`` + 3 cycles of its own steps;
- ECU, plant back: the failsafe bit clears within the recovery deadline of
  :func:`tools.fuzz_report.deadlines_s` (E2E window + ``recover_cycles`` + 5 cycles).
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import dbc
from dbc.codec import RawCodec
from dbc.e2e import DATA_IDS, check_crc
from fault_procs import (cdc_sil, free_port, kill_mentioning, pid_of, py_module, stop, wait_none_left,
                         wait_port, wait_text)

RUN_TIMEOUT_S = 120
CYCLE_S = 0.002
CODEC = RawCodec()


@pytest.fixture
def out(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    yield d
    kill_mentioning(str(d))  # whatever a failed test left running


def _run(out: Path, *extra: str, duration_s: float = 9.0) -> subprocess.Popen:
    return cdc_sil(["run", "--out", str(out), "--duration-s", repr(duration_s), "--no-passive", "--no-plots",
                    *extra])


def _finish(p: subprocess.Popen) -> tuple[int, str, str]:
    try:
        so, se = p.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        p.kill()
        so, se = p.communicate()
        pytest.fail(f"cdc-sil run did not end within {RUN_TIMEOUT_S} s: {se[-2000:]}")
    return p.returncode, so, se


def _ecu_commands(log: Path) -> list[tuple[str, int, int, int, int]]:
    """The log in order, reduced to ('axle', counter, ...) and ('cmd', status, echo, i_f, i_r)."""
    import can

    axle, cmd = CODEC[dbc.MSG_ACCEL_AXLE], CODEC[dbc.MSG_DAMPER_CMD]
    seq = []
    for m in can.LogReader(str(log)):
        d = bytes(m.data)
        if m.arbitration_id == axle.frame_id and len(d) == axle.length and check_crc(DATA_IDS[axle.name], d):
            seq.append(("axle", axle.decode_raw(d)[2], 0, 0, 0))
        elif m.arbitration_id == cmd.frame_id and len(d) == cmd.length:
            v = cmd.decode_raw(d)
            seq.append(("cmd", v[2], v[3], v[4], v[5]))
    return seq


# ------------------------------------------------------------------------------- ECU killed
def test_ecu_sigkill_mid_run_then_restart(out: Path) -> None:
    """The plant holds, goes to its default current, reports the ECU lost; a restarted ECU
    takes over again; the run completes, reports it all and leaves nothing behind."""
    from plant.scenario import load_default_scenario

    settings = load_default_scenario().plant
    p = _run(out)
    assert wait_text(out / "logs" / "plant.stderr", "plant: ready"), "the plant never started"
    time.sleep(0.8)
    ecu_pid = pid_of(out, "ecu.json", "ecu")
    import os

    os.kill(ecu_pid, signal.SIGKILL)
    time.sleep(2.0)  # the plant waits 3 x 0.5 s for commands, then runs on its own timeout
    port = (out / "hub.port").read_text().split()[-1].rsplit(":", 1)[-1]
    ecu2 = py_module(["ecu", "--mode", "lockstep", "--hub", f"127.0.0.1:{port}", "--stats-file",
                      str(out / "ecu2.json"), "--peer-timeout-s", "3.0"], out / "ecu2.stderr")
    try:
        rc, so, se = _finish(p)
    finally:
        rc2 = stop(ecu2)
    assert rc == 0, se[-2000:]
    assert rc2 == 128 + signal.SIGTERM  # a clean stop, stats written
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] and s["processes"]["ecu"]["returncode"] == -signal.SIGKILL
    peer = [e["event"] for e in s["faults"]["peer_events"]["plant"]]
    assert peer == ["ecu_lost", "ecu_back"], s["faults"]["peer_events"]
    events = {e["event"]: e["t_s"] for e in s["events"]}
    assert set(events) == {"command_timeout", "commands_resumed"}, s["events"]
    # the last command of the killed ECU, from the log: the plant applies it from the next cycle
    seq = _ecu_commands(out / "bus.log")
    t_timeout = events["command_timeout"]
    echoes = [e[2] for e in seq if e[0] == "cmd" and e[2] * CYCLE_S < t_timeout]
    t_last = max(echoes) * CYCLE_S
    assert 0 < t_timeout - t_last <= settings.command_timeout_s + CYCLE_S + 1e-9, (t_last, t_timeout)
    # hold, then default current until commands resume (trace of the valve targets)
    with np.load(out / "trace.npz") as z:
        t, tf, tr = z["t_s"], z["target_front_a"], z["target_rear_a"]
    hold = (t > t_last + 1.5 * CYCLE_S) & (t < t_timeout - 0.5 * CYCLE_S)
    assert hold.sum() >= 40 and np.ptp(tf[hold]) == 0 and np.ptp(tr[hold]) == 0
    default = (t > t_timeout + 0.5 * CYCLE_S) & (t < events["commands_resumed"] - 0.5 * CYCLE_S)
    assert default.sum() > 100 and np.allclose(tf[default], settings.default_current_a)
    after = t > events["commands_resumed"] + 0.2
    assert np.ptp(tf[after]) > 0.05  # the restarted ECU controls again
    # every command of both ECUs in range
    cur = [(e[3], e[4]) for e in seq if e[0] == "cmd"]
    assert all(300 <= f <= 1600 and 300 <= r <= 1600 for f, r in cur)
    assert wait_none_left(str(out)) == []


# ------------------------------------------------------------------------------ plant killed
def test_plant_sigkill_ecu_fails_safe_and_follows_a_new_plant(out: Path) -> None:
    """Hub, logger, ECU and two plants started by the test: the ECU detects the lost plant,
    commands the failsafe on its own, and leaves it by itself behind a restarted plant."""
    from ecu.config import EcuConfig
    from tools.fuzz_report import deadlines_s

    cfg, dl = EcuConfig(), deadlines_s(EcuConfig())
    peer_timeout_s = 0.5
    port = free_port()
    procs = {}
    try:
        procs["hub"] = py_module(["tools.hub", "--port", str(port)], out / "hub.stderr")
        bus = ["--hub", f"127.0.0.1:{port}"]
        procs["logger"] = py_module(["tools.sil_logger", "--out", str(out / "bus.log"), "--lockstep",
                                     "--stats-file", str(out / "logger.json"), *bus], out / "logger.stderr")
        procs["ecu"] = py_module(["ecu", "--mode", "lockstep", "--stats-file", str(out / "ecu.json"),
                                  "--peer-timeout-s", repr(peer_timeout_s), *bus], out / "ecu.stderr")
        t_ecu = wait_text(out / "ecu.stderr", "ecu: ready")
        assert t_ecu and wait_text(out / "logger.stderr", "logger: ready")
        procs["plant1"] = py_module(["plant", "--duration-s", "20", "--stats-file", str(out / "plant1.json"), *bus],
                                    out / "plant1.stderr")
        assert wait_text(out / "plant1.stderr", "plant: ready")
        time.sleep(0.7)
        procs["plant1"].send_signal(signal.SIGKILL)
        procs["plant1"].wait(5)
        t_kill = time.monotonic()
        time.sleep(peer_timeout_s + 1.0)  # lost, then about 500 failsafe cycles alone
        procs["plant2"] = py_module(["plant", "--duration-s", "1.5", "--stats-file", str(out / "plant2.json"), *bus],
                                    out / "plant2.stderr")
        procs["plant2"].wait(60)
        assert procs["plant2"].returncode == 0
        time.sleep(0.3)
        rc_ecu = stop(procs.pop("ecu"))
        rc_log = stop(procs.pop("logger"))
    finally:
        for p in procs.values():
            stop(p)
    assert rc_ecu == 128 + signal.SIGTERM and rc_log == 0
    ecu = json.loads((out / "ecu.json").read_text())
    ev = ecu["peer_events"]
    assert [e["event"] for e in ev] == ["plant_lost", "plant_back"], ev
    # wall time from the kill to the detection (the ECU's clock starts just before "ready")
    detect_s = ev[0]["wall_s"] - (t_kill - t_ecu)
    assert detect_s <= peer_timeout_s + 0.3, detect_s
    assert ecu["app_faults"]["internal"] == 0 and ecu["self_steps"] > 100
    seq = _ecu_commands(out / "bus.log")
    # plant 1's last axle frame, plant 2's first (its counter starts again at 0)
    axles = [i for i, e in enumerate(seq) if e[0] == "axle"]
    restart = next(i for a, i in zip(axles, axles[1:]) if seq[i][1] < seq[a][1])
    last1 = max(i for i in axles if i < restart)
    alone = [e for e in seq[last1 + 1:restart] if e[0] == "cmd"]
    assert len(alone) > 100
    # the lone commands: failsafe within the hold plus a few cycles of the ECU's own steps
    first_fs = next(k for k, e in enumerate(alone) if e[1] & dbc.CMD_STATUS_FAILSAFE)
    assert first_fs * CYCLE_S <= dl["failsafe_s"], first_fs
    assert all(e[1] & dbc.CMD_STATUS_FAILSAFE for e in alone[first_fs + 1:])
    assert alone[-1][3] == alone[-1][4] == cfg.failsafe_current_ma  # ramped to the failsafe current
    # behind plant 2 the failsafe clears by itself within the recovery deadline
    cmds2 = [e for e in seq[restart:] if e[0] == "cmd"]
    clear = next(k for k, e in enumerate(cmds2) if not e[1] & dbc.CMD_STATUS_FAILSAFE)
    assert clear * CYCLE_S <= dl["recovery_s"], clear
    assert all(300 <= e[3] <= 1600 and 300 <= e[4] <= 1600 for e in seq if e[0] == "cmd")
    assert wait_none_left(str(out)) == []


def test_plant_sigkill_in_a_run_is_reported_and_nothing_left(out: Path) -> None:
    """``cdc-sil run`` whose plant dies: a non-zero exit with one line naming the plant and its
    exit status, and every child stopped."""
    p = _run(out, duration_s=20.0)
    assert wait_text(out / "logs" / "plant.stderr", "plant: ready")
    time.sleep(0.5)
    import os

    os.kill(pid_of(out, "plant.json", "plant"), signal.SIGKILL)
    rc, so, se = _finish(p)
    assert rc != 0
    lines = [ln for ln in se.splitlines() if ln.startswith("cdc-sil run:")]
    assert lines and "plant" in lines[-1] and "-9" in lines[-1], se[-1500:]
    assert "Traceback" not in se
    assert wait_none_left(str(out)) == []
    # the log written so far is complete and readable
    import can

    assert sum(1 for _ in can.LogReader(str(out / "bus.log"))) > 100


# ---------------------------------------------------------------------------------- hub stop
def test_hub_stop_and_restart_nodes_recover(out: Path) -> None:
    """A hub (started by the test) stopped for 1.5 s mid-run and started again on its port:
    plant and ECU detect the loss, the plant goes to its default current, both reconnect and
    the run completes."""
    port = free_port()
    hub = py_module(["tools.hub", "--port", str(port)], out.parent / "hub1.stderr")
    p = None
    try:
        assert wait_port(port), "the hub did not listen"
        p = _run(out, "--hub", f"127.0.0.1:{port}", duration_s=8.0)
        assert wait_text(out / "logs" / "plant.stderr", "plant: ready")
        time.sleep(0.8)
        assert stop(hub) == 0
        time.sleep(1.5)
        hub = py_module(["tools.hub", "--port", str(port)], out.parent / "hub2.stderr")
        rc, so, se = _finish(p)
    finally:
        stop(hub)
        if p is not None and p.poll() is None:
            stop(p)
    assert rc == 0, se[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"]
    plant = json.loads((out / "plant.json").read_text())
    assert [e["event"] for e in plant["bus_events"]] == ["bus_lost", "bus_back"], plant["bus_events"]
    peer = s["faults"]["peer_events"]
    assert [e["event"] for e in peer["plant"]] == ["ecu_lost", "ecu_back"], peer
    events = [e["event"] for e in s["events"]]
    assert events == ["command_timeout", "commands_resumed"], s["events"]
    assert wait_none_left(str(out)) == []


@pytest.mark.xfail(strict=True, reason="R11: the logger does not reconnect after a hub stop "
                                       "(python-can's socketcand client reads a closed socket as silence)")
def test_hub_stop_logger_reconnects(out: Path) -> None:
    """After a hub restart the logger logs again: frames after the outage are in bus.log."""
    port = free_port()
    hub = py_module(["tools.hub", "--port", str(port)], out.parent / "hub1.stderr")
    p = None
    try:
        assert wait_port(port), "the hub did not listen"
        p = _run(out, "--hub", f"127.0.0.1:{port}", duration_s=5.0)
        assert wait_text(out / "logs" / "plant.stderr", "plant: ready")
        time.sleep(0.5)
        stop(hub)
        time.sleep(1.2)
        hub = py_module(["tools.hub", "--port", str(port)], out.parent / "hub2.stderr")
        _finish(p)
    finally:
        stop(hub)
        if p is not None and p.poll() is None:
            stop(p)
    plant = json.loads((out / "plant.json").read_text())
    logged = json.loads((out / "logger.json").read_text())["frames"].get("PLANT_AccelAxle", 0)
    # everything the plant sent while a hub was up reached the log
    assert logged >= plant["frames_sent_bus"]["PLANT_AccelAxle"] - 5
