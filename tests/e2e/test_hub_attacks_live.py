"""Hub attacks against a running SIL system (real processes): a flood, and a hub full of
silent and idle connections. Verdicts come from the bus log (``tools.logs.table``).

Every attacker is a thread of the test with a bound on its time and frames; every process
is a child of the test (or of the ``cdc-sil run`` it started) and is stopped by it; hubs
bind 127.0.0.1 ephemeral ports.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fault_procs import ROOT, cdc_sil, env, kill_mentioning, wait_none_left, wait_text
from tools.logs.table import read_bus_log

RUN_TIMEOUT_S = 180
FLOOD_ID = 0x7F0
NODE_MESSAGES = ("PLANT_AccelAxle", "PLANT_AccelBody", "PLANT_VehicleSpeed", "PLANT_Truth",
                 "ECU_DamperCmd", "ECU_Status", "ECU_FaultCounters")


def _raw(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    s.recv(64)  # < hi >
    s.sendall(b"< open cdc0 >")
    s.recv(64)
    s.sendall(b"< rawmode >")
    s.recv(64)
    return s


class Flood(threading.Thread):
    """Valid frames of a foreign ID, as fast as the hub takes them, for at most ``max_s``."""

    def __init__(self, port: int, max_s: float = 60.0) -> None:
        super().__init__(daemon=True)
        self.port, self.max_s = port, max_s
        self.halt = threading.Event()
        self.sent = 0
        self.started = threading.Event()

    def run(self) -> None:
        blob = b"".join(b"< send %03X 8 11 22 33 44 55 66 77 %x >" % (FLOOD_ID, i & 0xFF) for i in range(1000))
        end = time.monotonic() + self.max_s
        s = _raw(self.port)
        s.settimeout(0.5)
        self.started.set()
        try:
            while not self.halt.is_set() and time.monotonic() < end:
                try:
                    s.sendall(blob)
                    self.sent += 1000
                except TimeoutError:
                    continue  # throttled: the hub is not reading us
        except OSError:
            pass  # dropped as a flooder
        finally:
            s.close()


@pytest.fixture
def out(tmp_path):
    yield tmp_path
    kill_mentioning(str(tmp_path))


def _run(d: Path, extra: list[str] = ()) -> subprocess.Popen:
    return cdc_sil(["run", "--out", str(d), "--duration-s", "4", "--no-passive", "--no-plots", "--quiet",
                    *extra])


def _finish(p: subprocess.Popen) -> tuple[str, str]:
    try:
        return p.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)


def _node_frames(d: Path):
    """The plant's and the ECU's messages from the bus log, with what each node says it sent."""
    log = read_bus_log(d / "bus.log")
    sent = {**json.loads((d / "plant.json").read_text())["frames_sent_bus"],
            **json.loads((d / "ecu.json").read_text())["frames_sent_bus"]}
    return log, sent


@pytest.mark.slow
def test_a_run_under_a_flood_completes_with_the_figures_of_a_run_without(out: Path) -> None:
    # the run without the flood: in this process (tools.sil.inprocess writes the processes'
    # run's bus.log byte for byte: tests/e2e/test_inprocess.py); the flooded run is processes
    from tools.sil.inprocess import run_in_process

    ref = out / "ref"
    res = run_in_process(None, out=ref, duration_s=4.0, passive=False, plots=False)
    assert res.exit_code == 0, res.report[-2000:]

    d = out / "flood"
    p = _run(d)
    flood = None
    try:
        assert wait_text(d / "hub.port", "", 60) is not None, "the run's hub never started"
        port = int((d / "hub.port").read_text().split()[-1].rsplit(":", 1)[-1])
        flood = Flood(port)
        flood.start()
        assert flood.started.wait(30)
        assert wait_text(d / "logs" / "plant.stderr", "plant: finished", RUN_TIMEOUT_S)
    finally:
        if flood is not None:
            flood.halt.set()
            flood.join(30)
    _, se = _finish(p)
    assert p.returncode == 0, se[-2000:]

    log, sent = _node_frames(d)
    ref_log, _ = _node_frames(ref)
    # the flood was on the bus (and logged: the log is the bus), and held back by the hub
    assert log.unknown_ids.get(FLOOD_ID, 0) > 1000 and flood.sent > log.unknown_ids[FLOOD_ID]
    hub = json.loads((d / "hub.json").read_text())
    assert hub["throttles"] > 0 or hub["drops"]["flood"] == 1, hub
    assert hub["drops"]["slow_reader"] == 0 and hub["clients_reserved"] == 3
    # every frame the nodes sent is in the log, valid; every plant cycle answered once
    for name in NODE_MESSAGES:
        assert len(log[name]) == sent[name] and log[name].valid.all(), name
    cycles, echoes = log["PLANT_AccelAxle"].raw("CycleCounter"), log["ECU_DamperCmd"].raw("CycleEcho")
    assert np.array_equal(np.sort(cycles), np.sort(echoes))
    # ... and the run is the run without the flood: the same sensor frames and the same commands
    for name in ("PLANT_AccelAxle", "PLANT_AccelBody", "PLANT_VehicleSpeed", "ECU_DamperCmd"):
        for sig in log[name].signal_names:
            assert np.array_equal(log[name].raw(sig), ref_log[name].raw(sig)), (name, sig)
    s = json.loads((d / "summary.json").read_text())
    assert s["complete"] and s["deadline_misses"] == 0
    assert wait_none_left(str(out)) == []


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


@pytest.mark.slow
def test_a_run_joins_a_hub_full_of_silent_and_idle_connections_with_the_token(out: Path) -> None:
    """A hub process with a token file, every general slot held by an idle raw-mode client and
    the handshake queue by silent ones: a client without the token is refused, a run whose
    nodes carry the token (as cdc-sil run's own hub gives them) completes."""
    token_file = out / "hub.token"
    port_file = out / "hub.port"
    hub = subprocess.Popen([sys.executable, "-P", "-m", "tools.hub", "--port", "0", "--port-file", str(port_file),
                            "--token-file", str(token_file), "--stats-file", str(out / "hub.json")],
                           cwd=str(ROOT), env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    held: list[socket.socket] = []
    try:
        assert wait_text(port_file, "", 30) is not None
        port = int(port_file.read_text())
        assert os.stat(token_file).st_mode & 0o777 == 0o600
        held += [_raw(port) for _ in range(64)]                                # every raw-mode slot
        held += [socket.create_connection(("127.0.0.1", port)) for _ in range(62)]  # and the queue
        from dbc.link.bus import SocketcandRawBus
        import can

        with pytest.raises(can.CanInitializationError, match="hub full"):
            SocketcandRawBus("cdc0", "127.0.0.1", port)
        d = out / "run"
        p = _run(d, ["--hub", f"127.0.0.1:{port}", "--bus-kwargs", f"token_file={token_file}"])
        _, se = _finish(p)
        assert p.returncode == 0, se[-2000:]
        log, sent = _node_frames(d)
        for name in NODE_MESSAGES:
            assert len(log[name]) == sent[name], name
        s = json.loads((d / "summary.json").read_text())
        assert s["complete"] and s["deadline_misses"] == 0
    finally:
        for s in held:
            s.close()
        _stop(hub)
        hub.stderr.close()
    stats = json.loads((out / "hub.json").read_text())
    assert stats["clients_reserved"] == 3 and stats["drops"]["hub_full"] >= 1
    assert stats["drops"]["pending_evicted"] + stats["drops"]["handshake_timeout"] >= 62 - 16
    assert wait_none_left(str(out)) == []
