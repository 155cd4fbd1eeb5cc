"""``cdc-sil run`` with the ECU off the hub: on an emulated slcan adapter, on another bus, bridged.

Real processes. The ECU on the emulated slcan adapter (python-can's own slcan interface on a
pseudo-terminal whose CAN side is the run's hub) runs in lockstep and writes the same bus
log, byte for byte, as on the hub; unplugged and replugged mid-run it reconnects by itself,
and the run reports the cycles lost meanwhile. An ECU on a bus nobody else is on makes no
steps and the run exits 1 saying so; bridged to the run's hub it works. Loopback only;
every process is stopped.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from fault_procs import ROOT, env, kill_mentioning, wait_none_left, wait_text
from tools.adapters.slcan_pty import SlcanPty
from tools.sil.report import EXIT_CHECK_FAILED, EXIT_OK
from waits import file_size, wait_until

pytestmark = pytest.mark.slow

RUN_TIMEOUT_S = 240
DURATION_S = "4"


@pytest.fixture
def tmp(tmp_path):
    yield tmp_path
    kill_mentioning(str(tmp_path))


def run_cli(out: Path, *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-P", "-m", "tools", "run", "--out", str(out), "--seed", "3",
                           "--no-passive", "--no-plots", "--quiet", *argv], cwd=str(ROOT), env=env(),
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S)


def test_the_ecu_on_an_emulated_slcan_adapter_writes_the_hubs_log(tmp: Path) -> None:
    """Lockstep over python-can's slcan interface: the same frames in the same order as on the hub.

    The hub's log is written by the in-process run of the same scenario and seed, in this
    process: its bus.log is the processes' run's on the hub byte for byte
    (tests/e2e/test_inprocess.py), without a second set of processes to start."""
    from tools.sil.inprocess import run_in_process

    on_hub = run_in_process(None, seed=3, out=tmp / "hub", duration_s=float(DURATION_S), passive=False, plots=False)
    on_slcan = run_cli(tmp / "slcan", "--duration-s", DURATION_S, "--ecu-slcan-emulator")
    assert on_hub.exit_code == EXIT_OK, on_hub.report[-2000:]
    assert on_slcan.returncode == EXIT_OK, on_slcan.stderr[-2000:]
    assert (tmp / "slcan" / "bus.log").read_bytes() == (tmp / "hub" / "bus.log").read_bytes()
    dev = json.loads((tmp / "slcan" / "slcan.json").read_text())
    assert dev["commands"][:3] == ["C", "S6", "O"] and dev["bitrate_bps"] == 500_000  # the DBC's, unasked
    ecu = json.loads((tmp / "slcan" / "ecu.json").read_text())
    assert dev["counters"]["frames_from_host"] == sum(ecu["frames_sent_bus"].values()) > 0
    assert dev["counters"]["frames_to_host"] == sum(ecu["frames_received_bus"].values()) > 0
    assert wait_none_left(str(tmp)) == []


def _second_hub():
    from tools.hub.server import Hub

    return Hub("127.0.0.1", 0)


def test_an_ecu_on_a_bus_of_its_own_makes_no_steps_and_the_run_says_so(tmp: Path) -> None:
    with _second_hub() as other:
        res = run_cli(tmp / "alone", "--duration-s", "2", "--lockstep-timeout-s", "0.2",
                      "--ecu-bus", f"--hub 127.0.0.1:{other.port}")
    assert res.returncode == EXIT_CHECK_FAILED, res.stderr[-2000:]
    assert "cdc-sil run: the ECU made no steps: no ECU_DamperCmd in the log" in res.stderr
    s = json.loads((tmp / "alone" / "summary.json").read_text())
    assert s["complete"] and s["integrity"]["commands"]["commands"] == 0
    assert s["integrity"]["nodes"]["ecu_steps"] == 0  # beside the log's figure
    assert wait_none_left(str(tmp)) == []


def test_a_bridge_joins_the_ecus_bus_to_the_runs_hub(tmp: Path) -> None:
    with _second_hub() as other:
        res = run_cli(tmp / "bridged", "--duration-s", DURATION_S, "--ecu-bus", f"--hub 127.0.0.1:{other.port}",
                      "--bridge-bus", f"--hub 127.0.0.1:{other.port}")
    assert res.returncode == EXIT_OK, res.stderr[-2000:]
    s = json.loads((tmp / "bridged" / "summary.json").read_text())
    bridge = json.loads((tmp / "bridged" / "bridge.json").read_text())
    cm = s["integrity"]["commands"]
    assert cm["plant_cycles"] == cm["answered_in_time"] > 0
    assert bridge["forwarded"]["b_to_a"] == sum(json.loads((tmp / "bridged" / "ecu.json").read_text())
                                                ["frames_sent_bus"].values())
    assert wait_none_left(str(tmp)) == []


def test_the_slcan_adapter_unplugged_and_replugged_mid_run(tmp: Path) -> None:
    """The ECU's link sees the adapter go, reopens it when it is back (python-can's slcan on the
    same device path), and the run goes on; the cycles lost meanwhile make it exit 1."""
    from dbc.link.bus import SocketcandRawBus
    from tools.hub.server import Hub

    out = tmp / "replug"
    with Hub("127.0.0.1", 0) as hub:
        dev = SlcanPty(lambda: SocketcandRawBus("cdc0", "127.0.0.1", hub.port), link_path=tmp / "ttyEMU0").start()
        p = subprocess.Popen([sys.executable, "-P", "-m", "tools", "run", "--out", str(out), "--seed", "3",
                              "--no-passive", "--no-plots", "--quiet", "--duration-s", "12",
                              "--lockstep-timeout-s", "0.3", "--hub", f"127.0.0.1:{hub.port}",
                              "--ecu-bus", f"-i slcan -c {tmp / 'ttyEMU0'} --bus-kwargs sleep_after_open=0"],
                             cwd=str(ROOT), env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
        try:
            assert wait_text(out / "logs" / "plant.stderr", "plant: ready", 120), "the plant never started"
            wait_until(lambda: file_size(out / "bus.log") >= 16 << 10, "the run's log to reach 16 KiB")
            dev.unplug()
            assert wait_text(out / "logs" / "ecu.stderr", "ecu: bus_lost", 60), "the ECU never saw the unplug"
            dev.replug()
            assert wait_text(out / "logs" / "ecu.stderr", "ecu: bus_back", 60), "the ECU never came back"
            so, se = p.communicate(timeout=RUN_TIMEOUT_S)
        finally:
            if p.poll() is None:
                p.kill()
                p.communicate()
            dev.stop()
    assert p.returncode == EXIT_CHECK_FAILED, se[-2000:]  # cycles were lost while it was out
    ecu = json.loads((out / "ecu.json").read_text())
    plant = json.loads((out / "plant.json").read_text())
    assert [e["event"] for e in ecu["bus_events"]] == ["bus_lost", "bus_back"]
    assert [e["event"] for e in plant["peer_events"]] == ["ecu_lost", "ecu_back"]
    assert dev.plugs == 2 and dev.device.commands.count("S6") == 2
    s = json.loads((out / "summary.json").read_text())
    cm = s["integrity"]["commands"]
    assert s["complete"] and cm["missing"] > 0 and cm["answered_in_time"] > cm["missing"]
    assert wait_none_left(str(tmp)) == []
