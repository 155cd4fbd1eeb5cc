"""Hub abuse against a running SIL system (processes), and the hub's refusal from the CLI.

tests/integration/test_hub_abuse.py holds the hub itself to garbage, half frames, floods,
deaf and silent clients, full hub and non-loopback refusal in-process. What it cannot show:
that the real plant, ECU and logger processes of a ``cdc-sil run`` are not stalled or
starved while such clients hang on the same hub. Here a garbage sender, a client that sends
ragged half frames of a foreign ID, and a client that joins raw mode and never reads sit on
the run's hub for the whole run; the run must complete without a deadline miss and log every
frame the plant and the ECU sent plus every frame the half-frame client completed.
(On loopback the kernel's socket buffers absorb a 5 s run's traffic for the deaf client, so
the hub's ``slow_reader`` drop is not reached here; the in-process test forces it with small
buffers. What this test shows is that a deaf client costs the others nothing.)
"""

from __future__ import annotations

import json
import random
import socket
import threading
import time
from pathlib import Path

import pytest

from fault_procs import cdc_sil, kill_mentioning, wait_none_left, wait_text

RUN_TIMEOUT_S = 120


def _raw(port: int, rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket()
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect(("127.0.0.1", port))
    s.settimeout(5)
    s.recv(64)  # < hi >
    s.sendall(b"< open cdc0 >")
    s.recv(64)
    s.sendall(b"< rawmode >")
    s.recv(64)
    return s


class Abuser(threading.Thread):
    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.halt = threading.Event()
        self.half_frames = 0
        self.garbage_bytes = 0

    def run(self) -> None:
        rng = random.Random(3)
        deaf = _raw(self.port, rcvbuf=4096)  # joins, never reads: the hub must drop it, not wait
        half = _raw(self.port)
        garbage = None
        try:
            while not self.halt.is_set():
                if garbage is None:
                    try:
                        garbage = _raw(self.port)
                    except OSError:
                        garbage = None
                if garbage is not None:
                    try:
                        blob = bytes(rng.randrange(256) for _ in range(200))
                        garbage.sendall(blob)
                        self.garbage_bytes += len(blob)
                    except OSError:  # dropped for garbage: come back with a new connection
                        garbage.close()
                        garbage = None
                wire = b"< send 7A1 2 %x %x >" % (self.half_frames & 0xFF, 0x5A)
                cut = rng.randrange(1, len(wire))
                half.sendall(wire[:cut])
                time.sleep(0.002)  # pacing: the halves usually reach the hub as two reads
                half.sendall(wire[cut:])
                self.half_frames += 1
                time.sleep(0.01)  # pacing of the abuse, not a wait for anything
        finally:
            for s in (deaf, half, garbage):
                if s is not None:
                    s.close()


@pytest.fixture
def out(tmp_path):
    yield tmp_path
    kill_mentioning(str(tmp_path))


@pytest.mark.slow
def test_run_survives_garbage_half_frames_and_a_deaf_client(out: Path) -> None:
    d = out / "run"
    p = cdc_sil(["run", "--out", str(d), "--duration-s", "5", "--no-passive", "--no-plots", "--quiet"])
    ab = None
    try:
        assert wait_text(d / "logs" / "logger.stderr", "logger: ready"), "the run never started"
        port = int((d / "hub.port").read_text().split()[-1].rsplit(":", 1)[-1])
        ab = Abuser(port)
        ab.start()
        assert wait_text(d / "logs" / "plant.stderr", "plant: finished", 90)
        ab.halt.set()
        ab.join(10)
        so, se = p.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if ab is not None:
            ab.halt.set()
        if p.poll() is None:
            p.kill()
            p.wait(10)
    assert p.returncode == 0, se[-2000:]
    s = json.loads((d / "summary.json").read_text())
    assert s["complete"] and s["deadline_misses"] == 0
    for name, c in s["frames"].items():
        if name.startswith("0x"):
            continue
        assert c["logged"] == c.get("sent_by_plant", 0) + c.get("sent_by_ecu", 0), (name, c)
    logged_half = json.loads((d / "logger.json").read_text())["frames"].get("0x7A1", 0)
    assert ab.half_frames > 50 and logged_half >= ab.half_frames - 1  # the last may straddle the stop
    hub = json.loads((d / "hub.json").read_text())
    assert hub["drops"]["garbage"] >= 1 and ab.garbage_bytes > 0
    assert wait_none_left(str(out)) == []


def test_cli_refuses_a_non_loopback_hub(capsys) -> None:
    from tools.cli import main

    rc = main(["bus", "--host", "0.0.0.0", "--port", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "non-loopback" in err[0] and "--allow-non-loopback" in err[0]
