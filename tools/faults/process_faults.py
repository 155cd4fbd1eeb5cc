"""Process faults of a SIL run, measured: the ECU killed and restarted, the plant killed, the hub stopped.

Each scenario runs real processes on a loopback hub with an ephemeral port, injects one
process fault, and returns what the survivors did, with times:

- :func:`ecu_kill_restart`: ``cdc-sil run`` (:func:`tools.commands.run.run`, unchanged) whose
  ECU gets SIGKILL mid-run; a new ECU joins the run's hub a little later. Survivor: the plant
  (detects the lost ECU, holds the last current, goes to its default current
  ``command_timeout_s`` after the last command, takes the new ECU's commands again).
- :func:`plant_kill`: hub, logger, ECU and a plant started here; the plant gets SIGKILL, a
  second plant starts later. Survivor: the ECU (detects the lost plant after its peer
  timeout, commands the failsafe on its own, leaves it by itself behind the new plant).
- :func:`hub_stop`: ``cdc-sil run`` on a hub started here, which is stopped mid-run and
  started again on the same port. Survivors: plant, ECU and logger (bus lost and back; the
  plant also loses the ECU and goes to its default current meanwhile; the logger logs on).

Wall-clock detection times compare the nodes' own event times with the moment of the kill:
a node's ``wall_s`` counts from its run loop's start, just after it prints "ready"; the time
that line was seen here is used, so a detection time is never underestimated. Bus events
carry ``time.monotonic()``, the same clock in every process. Simulated times come from the
log (CycleEcho of the commands) and the plant's events.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

from tools.sil.report import EXIT_CHECK_FAILED, EXIT_PROCESS_FAILED
from tools.sil.launcher import runs_module

CYCLE_S = 0.002
#: _KEEP_THREAD: a child started from a helper thread gets the supervisor's parent-death
#: signal when that *thread* ends (PR_SET_PDEATHSIG follows the forking thread on Linux), so
#: the threads that start processes mid-run live until the run is over.


# ----------------------------------------------------------------------------- helpers
def procs_mentioning(text: str) -> list[tuple[int, str]]:
    """(pid, command line) of every live process whose command line contains ``text`` (Linux /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z" and text in cmd:
            out.append((int(d.name), cmd))
    return out


def wait_text(path: Path, text: str, timeout_s: float = 60.0) -> float | None:
    """Poll a growing text file for ``text``; the monotonic time it was seen, or None."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if text in Path(path).read_text(errors="replace"):
                return time.monotonic()
        except OSError:
            pass
        time.sleep(0.005)
    return None


def free_port() -> int:
    """An ephemeral port on 127.0.0.1 that was free a moment ago (for a hub that restarts)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _json(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def _log_sequence(log: Path) -> list[tuple]:
    """The log in order, reduced to ('axle', CycleCounter) and ('cmd', CmdStatus, CycleEcho, i_f, i_r)."""
    import dbc
    from dbc.codec import RawCodec
    from dbc.e2e import DATA_IDS, check_crc
    from tools.logs.reader import read_log_frames

    codec = RawCodec()
    axle, cmd = codec[dbc.MSG_ACCEL_AXLE], codec[dbc.MSG_DAMPER_CMD]
    seq = []
    for f in read_log_frames(log):
        d = f.data
        if f.is_extended_id or f.is_error_frame:
            continue
        if f.can_id == axle.frame_id and len(d) == axle.length and check_crc(DATA_IDS[axle.name], d):
            seq.append(("axle", axle.decode_raw(d)[2]))
        elif f.can_id == cmd.frame_id and len(d) == cmd.length:
            v = cmd.decode_raw(d)
            seq.append(("cmd", v[2], v[3], v[4], v[5]))
    return seq


#: the plant's wall-clock wait per lockstep command in these runs [s]: short, so that the
#: ECU counts as lost (after plant.node.LOST_AFTER_MISSES misses) well within an outage
LOCKSTEP_TIMEOUT_S = 0.3
#: scheduling allowance on top of a wall-clock detection deadline on a loaded machine [s]
WALL_MARGIN_S = 0.3


def plant_detection_deadline_s() -> float:
    """Wall time [s] within which the lockstep plant must report a lost ECU."""
    from plant.node import LOST_AFTER_MISSES

    return LOST_AFTER_MISSES * LOCKSTEP_TIMEOUT_S + WALL_MARGIN_S


def _run_quietly(out: Path, hub: list[str], duration_s: float) -> tuple[int, str]:
    """``cdc-sil run`` of these scenarios in this process (short plant timeout, no extras)."""
    from tools.commands.run import run_captured

    # --force: each run's folder is under the fuzz folder, which the output rule already checked
    return run_captured(["--out", str(out), "--force", "--duration-s", repr(duration_s), "--no-passive", "--no-plots",
                         "--quiet", "--lockstep-timeout-s", repr(LOCKSTEP_TIMEOUT_S), *hub])


# ----------------------------------------------------------------------------- scenarios
def ecu_kill_restart(out: Path, *, duration_s: float = 9.0, kill_after_s: float = 0.8, down_s: float = 2.0,
                     progress=None) -> dict:
    """SIGKILL the ECU of a ``cdc-sil run`` mid-run, start a new one on its hub (see module doc)."""
    from plant.scenario import load_default_scenario
    from tools.sil.launcher import SilLauncher, hub_bus, read_hub_port

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = load_default_scenario().plant
    t: dict[str, float] = {}
    err: list[str] = []
    sil = SilLauncher(out / "logs-fault", progress=progress)

    def watcher() -> None:
        try:
            t["plant_ready"] = wait_text(out / "logs" / "plant.stderr", "plant: ready")
            time.sleep(kill_after_s)
            ecu = [pid for pid, cmd in procs_mentioning(str(out / "ecu.json")) if runs_module(cmd, "ecu")]
            os.kill(ecu[0], signal.SIGKILL)
            t["kill"] = time.monotonic()
            time.sleep(down_s)
            sil.start_ecu("ecu2", mode="lockstep", bus=hub_bus(read_hub_port(out / "hub.port")),
                          stats_file=out / "ecu2.json", peer_timeout_s=3.0, wait_s=60)
            t["ecu2_ready"] = time.monotonic()
        except Exception as exc:  # noqa: BLE001 - reported in the result
            err.append(f"{type(exc).__name__}: {exc}")
        finally:
            run_over.wait()  # see _KEEP_THREAD

    (out / "hub.port").unlink(missing_ok=True)
    run_over = threading.Event()
    th = threading.Thread(target=watcher, daemon=True)
    with sil:
        th.start()
        try:
            rc, report = _run_quietly(out, [], duration_s)
        finally:
            run_over.set()
            th.join(10)
    s = _json(out / "summary.json")
    plant = _json(out / "plant.json")
    app_events = plant.get("app", {}).get("events", [])  # the plant's own record
    events = {e["event"]: e["t_s"] for e in app_events}
    peer = plant.get("peer_events", [])
    res: dict = {"fault": "ECU SIGKILL, restarted", "survivor": "plant", "run_exit_code": rc, "errors": err,
                 "complete": s.get("complete"), "peer_events": [e["event"] for e in peer],
                 "plant_events": [e["event"] for e in app_events], "ecu_returncode": s.get("processes", {}).get("ecu", {})
                 .get("returncode"), "command_timeout_s": settings.command_timeout_s,
                 "default_current_a": settings.default_current_a, "out": str(out)}
    lost = next((e for e in peer if e["event"] == "ecu_lost"), None)
    back = next((e for e in peer if e["event"] == "ecu_back"), None)
    if lost and "kill" in t and t.get("plant_ready"):
        res["detected_after_wall_s"] = round(lost["wall_s"] - (t["kill"] - t["plant_ready"]), 3)
    if back and "ecu2_ready" in t and t.get("plant_ready"):
        res["resumed_after_peer_ready_wall_s"] = round(back["wall_s"] - (t["ecu2_ready"] - t["plant_ready"]), 3)
    if "command_timeout" in events and (out / "bus.log").exists():
        seq = _log_sequence(out / "bus.log")
        echoes = [e[2] for e in seq if e[0] == "cmd" and e[2] * CYCLE_S < events["command_timeout"]]
        if echoes:
            t_last = max(echoes) * CYCLE_S
            res["last_command_t_s"] = round(t_last, 4)
            res["default_current_after_s"] = round(events["command_timeout"] - t_last, 4)
        res["commands_in_range"] = all(300 <= e[3] <= 1600 and 300 <= e[4] <= 1600 for e in seq if e[0] == "cmd")
    res["leftover_processes"] = [p for p, _ in procs_mentioning(str(out))]
    res["detection_deadline_wall_s"] = plant_detection_deadline_s()
    # the run's own ECU died: the run must say so (exit 3), whatever the restarted one did
    res["ok"] = bool(rc == EXIT_PROCESS_FAILED and not err and res["peer_events"] == ["ecu_lost", "ecu_back"]
                     and res.get("detected_after_wall_s", 1e9) <= res["detection_deadline_wall_s"]
                     and res.get("default_current_after_s", 1e9) <= settings.command_timeout_s + CYCLE_S + 1e-9
                     and res.get("commands_in_range") and not res["leftover_processes"])
    return res


def plant_kill(out: Path, *, peer_timeout_s: float = 0.5, kill_after_s: float = 0.7, down_s: float = 1.0,
               progress=None) -> dict:
    """SIGKILL the plant; the ECU runs on alone, then follows a new plant (see module doc)."""
    import dbc
    from ecu.config import EcuConfig
    from tools.faults.fuzz_report import deadlines_s
    from tools.sil.launcher import SilLauncher, hub_bus

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("bus.log", "ecu.json", "logger.json", "plant1.json", "plant2.json", "hub.port"):
        (out / stale).unlink(missing_ok=True)
    cfg, dl = EcuConfig(), deadlines_s(EcuConfig())
    err: list[str] = []
    with SilLauncher(out / "logs", progress=progress) as sil:
        try:
            hub = sil.start_hub(port_file=out / "hub.port")
            bus = hub_bus(sil.wait_hub(hub, 30))
            logger = sil.start_logger(log_file=out / "bus.log", lockstep=True, stats_file=out / "logger.json",
                                      bus=bus)
            ecu = sil.start_ecu(mode="lockstep", stats_file=out / "ecu.json", peer_timeout_s=peer_timeout_s,
                                bus=bus)
            sil.wait_ready(logger, 60)
            t_ecu = wait_text(out / "logs" / "ecu.stderr", "ecu: ready", 60)
            p1 = sil.start_plant("plant1", duration_s=30.0, stats_file=out / "plant1.json", bus=bus, wait_s=60)
            time.sleep(kill_after_s)
            p1.signal_group(signal.SIGKILL)
            p1.popen.wait(5)
            t_kill = time.monotonic()
            time.sleep(peer_timeout_s + down_s)
            p2 = sil.start_plant("plant2", duration_s=1.5, stats_file=out / "plant2.json", bus=bus)
            sil.wait_exit(p2, 60)
            time.sleep(0.3)
            sil.stop(ecu, timeout_s=10)
            sil.stop(logger, timeout_s=15)
        except Exception as exc:  # noqa: BLE001 - reported in the result
            err.append(f"{type(exc).__name__}: {exc}")
            t_ecu = t_kill = None
    ecu_stats = _json(out / "ecu.json")
    ev = ecu_stats.get("peer_events", [])
    back = next((k for k, e in enumerate(ev) if e["event"] == "plant_back"), None)
    if back is not None:
        # the second plant ends by design; on a loaded machine the ECU's peer timeout may run
        # out before the ECU is stopped: that loss is true, but it is not the fault under test
        after_back = [e["event"] for e in ev[back + 1:]]
        ev = ev[:back + 1]
    else:
        after_back = []
    res: dict = {"fault": "plant SIGKILL, new plant", "survivor": "ECU", "errors": err,
                 "peer_events": [e["event"] for e in ev], "peer_timeout_s": peer_timeout_s,
                 "internal_faults": ecu_stats.get("app_faults", {}).get("internal"), "out": str(out),
                 "deadlines_s": dl, "peer_events_after_second_plant": after_back}
    if ev and t_ecu and t_kill:
        res["detected_after_wall_s"] = round(ev[0]["wall_s"] - (t_kill - t_ecu), 3)
    if (out / "bus.log").exists():
        seq = _log_sequence(out / "bus.log")
        axles = [i for i, e in enumerate(seq) if e[0] == "axle"]
        restart = next((i for a, i in zip(axles, axles[1:]) if seq[i][1] < seq[a][1]), None)
        if restart is not None:
            last1 = max(i for i in axles if i < restart)
            alone = [e for e in seq[last1 + 1:restart] if e[0] == "cmd"]
            first_fs = next((k for k, e in enumerate(alone) if e[1] & dbc.CMD_STATUS_FAILSAFE), None)
            res["commands_alone"] = len(alone)
            res["failsafe_after_s"] = None if first_fs is None else round(first_fs * CYCLE_S, 4)
            res["failsafe_current_reached"] = bool(alone) and alone[-1][3] == alone[-1][4] == cfg.failsafe_current_ma
            cmds2 = [e for e in seq[restart:] if e[0] == "cmd"]
            clear = next((k for k, e in enumerate(cmds2) if not e[1] & dbc.CMD_STATUS_FAILSAFE), None)
            res["recovered_after_s"] = None if clear is None else round(clear * CYCLE_S, 4)
        res["commands_in_range"] = all(300 <= e[3] <= 1600 and 300 <= e[4] <= 1600 for e in seq if e[0] == "cmd")
    res["leftover_processes"] = [p for p, _ in procs_mentioning(str(out))]
    res["ok"] = bool(not err and res["peer_events"] == ["plant_lost", "plant_back"]
                     and res.get("detected_after_wall_s", 1e9) <= peer_timeout_s + WALL_MARGIN_S
                     and res.get("failsafe_after_s") is not None and res["failsafe_after_s"] <= dl["failsafe_s"]
                     and res.get("recovered_after_s") is not None and res["recovered_after_s"] <= dl["recovery_s"]
                     and res.get("commands_in_range") and res["internal_faults"] == 0
                     and not res["leftover_processes"])
    return res


def hub_stop(out: Path, *, duration_s: float = 8.0, stop_after_s: float = 0.8, down_s: float = 1.5,
             progress=None) -> dict:
    """Stop the hub of a ``cdc-sil run`` mid-run and start it again on its port (see module doc)."""
    from plant.scenario import load_default_scenario
    from tools.sil.launcher import SilLauncher, hub_bus

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = load_default_scenario().plant
    port = free_port()
    t: dict[str, float] = {}
    err: list[str] = []
    sil = SilLauncher(out / "logs-hub", progress=progress)

    def watcher(first) -> None:
        try:
            wait_text(out / "logs" / "plant.stderr", "plant: ready")
            time.sleep(stop_after_s)
            # from the stop request: the hub closes its clients' connections as it stops, before
            # the launcher has reaped it, so a time taken after stop() could come after the loss
            t["stop"] = time.monotonic()
            sil.stop(first, timeout_s=5)
            time.sleep(down_s)
            sil.start_hub("hub2", port=port)  # stopped with the launcher
            t["restart"] = time.monotonic()
        except Exception as exc:  # noqa: BLE001 - reported in the result
            err.append(f"{type(exc).__name__}: {exc}")
        finally:
            run_over.wait()  # see _KEEP_THREAD

    with sil:
        h1 = sil.start_hub("hub1", port=port)
        sil.wait_hub(h1, 20.0)
        run_over = threading.Event()
        th = threading.Thread(target=watcher, args=(h1,), daemon=True)
        th.start()
        try:
            rc, report = _run_quietly(out, hub_bus(port), duration_s)
        finally:
            run_over.set()
            th.join(10)
    s = _json(out / "summary.json")
    plant = _json(out / "plant.json")
    logger = _json(out / "logger.json")
    bus_ev = plant.get("bus_events", [])
    res: dict = {"fault": "hub stopped, restarted", "survivor": "plant, ECU", "run_exit_code": rc, "errors": err,
                 "complete": s.get("complete"), "bus_events": [e["event"] for e in bus_ev],
                 "peer_events": [e["event"] for e in s.get("faults", {}).get("peer_events", {}).get("plant", [])],
                 "plant_events": [e["event"] for e in plant.get("app", {}).get("events", [])], "out": str(out),
                 "command_timeout_s": settings.command_timeout_s}
    lost = next((e for e in bus_ev if e["event"] == "bus_lost"), None)
    back = next((e for e in bus_ev if e["event"] == "bus_back"), None)
    if lost and "stop" in t:
        res["detected_after_wall_s"] = round(lost["t_wall"] - t["stop"], 3)
    if back and "restart" in t:
        res["reconnected_after_hub_up_wall_s"] = round(back["t_wall"] - t["restart"], 3)
    sent = sum(plant.get("frames_sent_bus", {}).values()) + sum(_json(out / "ecu.json").get("frames_sent_bus", {})
                                                                 .values())
    res["frames_sent"] = sent
    res["frames_logged"] = logger.get("frames_total")
    res["logger_bus_events"] = [e["event"] for e in logger.get("bus_events", [])]
    res["leftover_processes"] = [p for p, _ in procs_mentioning(str(out))]
    # frames a sender wrote into the dying connection before it saw the loss are gone with
    # the hub; a handful, not a lost stream
    # frames were dropped and cycles missed while the hub was down: the run must say so (exit 1)
    res["ok"] = bool(rc == EXIT_CHECK_FAILED and not err and res["complete"]
                     and res["bus_events"] == ["bus_lost", "bus_back"]
                     and res["peer_events"] == ["ecu_lost", "ecu_back"]
                     and res["plant_events"] == ["command_timeout", "commands_resumed"]
                     and res["logger_bus_events"] == ["bus_lost", "bus_back"]
                     and (res["frames_logged"] or 0) >= sent - 10
                     and not res["leftover_processes"])
    return res


SCENARIOS = {"ecu_kill": ecu_kill_restart, "plant_kill": plant_kill, "hub_stop": hub_stop}


def markdown(results: list[dict]) -> str:
    """The process-fault figures as a Markdown table."""

    def ms(v) -> str:
        return "-" if v is None else f"{v * 1e3:.0f}"

    lines = ["| process fault | survivor | loss detected after [ms wall] | safe state after | "
             "peer back -> resumed | result |", "|---|---|---:|---|---|---|"]
    for r in results:
        if r["survivor"] == "plant":
            safe = f"default current {ms(r.get('default_current_after_s'))} ms (sim) after the last command"
            back = f"{ms(r.get('resumed_after_peer_ready_wall_s'))} ms wall after the new ECU was ready"
        elif r["survivor"] == "ECU":
            safe = f"failsafe bit {ms(r.get('failsafe_after_s'))} ms (ECU time) after the loss"
            back = f"failsafe cleared {ms(r.get('recovered_after_s'))} ms (sim) behind the new plant"
        else:
            safe = "plant default current: " + ("yes" if "command_timeout" in r.get("plant_events", []) else "no")
            back = (f"reconnected {ms(r.get('reconnected_after_hub_up_wall_s'))} ms wall after the hub was up; "
                    f"logged {r.get('frames_logged')} of {r.get('frames_sent')} frames sent")
        lines.append(f"| {r['fault']} | {r['survivor']} | {ms(r.get('detected_after_wall_s'))} | {safe} | {back} | "
                     f"{'ok' if r['ok'] else 'FAIL'} |")
    return "\n".join(lines) + "\n"
