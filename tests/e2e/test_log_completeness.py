"""Logs lose nothing: the logger's counts equal the senders' in a burst at the bus limit (a
whole run's: tests/e2e/test_sil_run.py), and SIGTERM or SIGINT (to the logger or to
``cdc-sil run``) leave a complete, readable log.

"Readable": every line parses with ``can.LogReader`` and with can-utils ``log2long`` (when
installed: one output line per input line, exit code 0). "Complete" after a stop signal:
the log holds every frame sent before the signal, in order, without a gap (the senders
number their frames), and the logger's own count of written frames equals the file's lines.
"""

from __future__ import annotations

import json
import shutil
import signal
import struct
import subprocess
import threading
import time
from pathlib import Path

import can
import pytest

from fault_procs import cdc_sil, free_port, kill_mentioning, py_module, stop, wait_none_left, wait_port, wait_text
from tools.faults.inject import bus_limit_frames_per_s
from waits import file_size, wait_until

SEQ_ID = 0x123
RUN_TIMEOUT_S = 120
#: the logger ends after a quiet --drain-s once the senders stop; this deadline adds what a
#: loaded machine needs to drain, close and write the stats [s]
LOGGER_STOP_DEADLINE_S = 20


@pytest.fixture
def out(tmp_path):
    yield tmp_path
    kill_mentioning(str(tmp_path))


def read_all(log: Path) -> list[can.Message]:
    """Every message of the log; a line that does not parse fails the test."""
    msgs = list(can.LogReader(str(log)))
    lines = [ln for ln in log.read_text().splitlines() if ln.strip()]
    assert len(msgs) == len(lines), f"{len(lines) - len(msgs)} lines of {log} did not parse"
    if shutil.which("log2long"):
        r = subprocess.run(["log2long"], stdin=log.open("rb"), capture_output=True, timeout=60)
        assert r.returncode == 0 and len(r.stdout.splitlines()) == len(lines), r.stderr[-500:]
    return msgs


class Sender(threading.Thread):
    """Numbered 8-byte frames on the hub at ``rate_fps`` (paced in 10 ms slots) until stopped."""

    def __init__(self, port: int, rate_fps: float, limit: int | None = None, can_id: int = SEQ_ID) -> None:
        super().__init__(daemon=True)
        self.bus = can.Bus(interface="socketcand", channel="cdc0", host="127.0.0.1", port=port,
                           tcp_tune=True, ignore_config=True)
        self.rate, self.limit, self.can_id = rate_fps, limit, can_id
        self.sent = 0
        self.halt = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            t0 = time.monotonic()
            while not self.halt.is_set() and (self.limit is None or self.sent < self.limit):
                due = int(self.rate * (time.monotonic() - t0)) - self.sent
                if self.limit is not None:
                    due = min(due, self.limit - self.sent)
                for _ in range(max(due, 0)):
                    self.bus.send(can.Message(arbitration_id=self.can_id, is_extended_id=False,
                                              data=struct.pack("<IHH", self.sent, 0xCAFE, self.can_id)))
                    self.sent += 1
                time.sleep(0.01)  # pacing: the next 10 ms slot
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc
        finally:
            self.bus.shutdown()


def _seqs(msgs, can_id: int = SEQ_ID) -> list[int]:
    return [struct.unpack_from("<I", bytes(m.data))[0] for m in msgs if m.arbitration_id == can_id]


def _hub_and_logger(out: Path, name: str = "bus.log"):
    port = free_port()
    hub = py_module(["tools.hub", "--port", str(port)], out / "hub.stderr")
    assert wait_port(port)
    logger = py_module(["tools.sil.logger", "--out", str(out / name), "--stats-file", str(out / "logger.json"),
                        "--hub", f"127.0.0.1:{port}"], out / "logger.stderr")
    assert wait_text(out / "logger.stderr", "logger: ready", 30)
    return port, hub, logger


def test_burst_at_the_bus_limit_all_logged(out: Path) -> None:
    """Two senders: one paced at the bus limit, one flooding as fast as it can; all logged."""
    port, hub, logger = _hub_and_logger(out)
    try:
        a = Sender(port, bus_limit_frames_per_s(), limit=6000, can_id=0x123)
        b = Sender(port, 1e9, limit=6000, can_id=0x124)
        a.start(), b.start()
        a.join(60), b.join(60)
        assert not a.is_alive() and not b.is_alive(), f"senders stuck after {a.sent} and {b.sent} of 6000 frames"
        assert a.error is None and b.error is None and a.sent == b.sent == 6000
        rc = stop(logger, signal.SIGTERM)
    finally:
        stop(logger), stop(hub)
    assert rc == 0
    msgs = read_all(out / "bus.log")
    assert _seqs(msgs, 0x123) == list(range(6000)) and _seqs(msgs, 0x124) == list(range(6000))
    stats = json.loads((out / "logger.json").read_text())
    assert stats["frames_total"] == stats["written"] == len(msgs) == 12000
    assert wait_none_left(str(out)) == []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_logger_stop_signal_leaves_a_complete_log(out: Path, sig: int) -> None:
    """A stop signal while frames stream in: everything sent before it is in the file, in order."""
    port, hub, logger = _hub_and_logger(out)
    s = Sender(port, bus_limit_frames_per_s())
    try:
        s.start()
        wait_until(lambda: s.sent > 3000 or s.error, "the sender to stream 3000 frames")
        sent_before = s.sent
        logger.send_signal(sig)
        # the sender goes on while the logger drains (500 more frames), then the bus goes quiet
        wait_until(lambda: s.sent >= sent_before + 500 or s.error, "500 more frames after the signal")
        s.halt.set()
        s.join(10)
        try:
            rc = logger.wait(LOGGER_STOP_DEADLINE_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the logger did not exit within {LOGGER_STOP_DEADLINE_S} s of {signal.Signals(sig).name}")
    finally:
        s.halt.set()
        stop(logger), stop(hub)
    assert rc == 0 and s.error is None
    msgs = read_all(out / "bus.log")
    seqs = _seqs(msgs)
    assert seqs == list(range(len(seqs))), "a gap or reordering in the log"
    assert len(seqs) >= sent_before > 2000, (len(seqs), sent_before)
    stats = json.loads((out / "logger.json").read_text())
    assert stats["written"] == len(msgs) and stats["stopped_by"] == signal.Signals(sig).name
    assert wait_none_left(str(out)) == []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_logger_stops_under_traffic_that_never_ends(out: Path, sig: int) -> None:
    """A sender that never stops: the logger stops reading a bounded time after the signal
    (its drain cap fires under traffic, not only in a quiet moment), writes every frame it
    received and exits 0; the log is the sender's sequence without a gap up to where it ends."""
    port, hub, logger = _hub_and_logger(out)
    s = Sender(port, bus_limit_frames_per_s())
    try:
        s.start()
        wait_until(lambda: s.sent > 3000 or s.error, "the sender to stream 3000 frames")
        sent_before = s.sent
        logger.send_signal(sig)
        try:
            rc = logger.wait(LOGGER_STOP_DEADLINE_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the logger did not stop within {LOGGER_STOP_DEADLINE_S} s of {signal.Signals(sig).name} "
                        "under steady traffic")
        assert s.is_alive() and s.error is None  # the traffic went on to the end
    finally:
        s.halt.set()
        s.join(10)
        stop(logger), stop(hub)
    assert rc == 0
    msgs = read_all(out / "bus.log")
    seqs = _seqs(msgs)
    assert seqs == list(range(len(seqs))), "a gap or reordering in the log"
    assert len(seqs) >= sent_before
    stats = json.loads((out / "logger.json").read_text())
    assert stats["drain_ended_by"] == "cap", stats
    assert stats["frames_total"] == stats["written"] == len(msgs), "a frame received was not written"
    assert wait_none_left(str(out)) == []


def test_logger_counts_stay_bounded_over_many_ids(out: Path) -> None:
    """6000 distinct 29-bit IDs: counted one by one up to the bound, the rest together; every
    frame is still written and counted."""
    from tools.sil.logger import MAX_COUNTED_IDS

    n = MAX_COUNTED_IDS + 1904
    port, hub, logger = _hub_and_logger(out)
    bus = can.Bus(interface="socketcand", channel="cdc0", host="127.0.0.1", port=port, ignore_config=True)
    try:
        for k in range(n):
            bus.send(can.Message(arbitration_id=0x1000000 + k, is_extended_id=True, data=b"\x01"))
            if k % 20 == 19:
                time.sleep(0.01)  # pacing below the bus limit: an honest sender, not a flood
        # the logger writes what it gathered whenever the bus pauses (every 0.5 s at most)
        wait_until(lambda: file_size(out / "bus.log") and sum(1 for _ in open(out / "bus.log")) >= n,
                   f"{n} frames in the log")
        rc = stop(logger, signal.SIGTERM)
    finally:
        bus.shutdown()
        stop(logger), stop(hub)
    assert rc == 0
    stats = json.loads((out / "logger.json").read_text())
    assert len(stats["frames"]) == MAX_COUNTED_IDS and stats["frames_other_ids"] == n - MAX_COUNTED_IDS
    assert stats["frames_total"] == stats["written"] == n == len(read_all(out / "bus.log"))


def _run_frames_match(out: Path) -> dict:
    """summary.json's per-message counts: logged equals sent by the plant and the ECU."""
    s = json.loads((out / "summary.json").read_text())
    bad = {}
    for name, c in s["frames"].items():
        sent = c.get("sent_by_plant", 0) + c.get("sent_by_ecu", 0)
        if c.get("logged") != sent:
            bad[name] = c
    assert not bad, bad
    return s


# A whole run under normal load logs every frame sent: tests/e2e/test_sil_run.py (and with
# abusive clients on the hub, tests/e2e/test_hub_abuse_live.py) hold it per message.


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_run_stop_signal_leaves_a_complete_log(out: Path, sig: int) -> None:
    """``cdc-sil run`` stopped by a signal mid-run (SIGINT: a Ctrl-C): exit 130, summary says
    interrupted, the log parses to the last line and holds every frame the plant and the ECU
    sent and the logger wrote, and no process of the run is left."""
    d = out / "run"
    p = cdc_sil(["run", "--out", str(d), "--duration-s", "30", "--no-passive", "--no-plots"])
    try:
        assert wait_text(d / "logs" / "plant.stderr", "plant: ready"), "the plant never started"
        # mid-run: the logger has written well over 1000 frames (its file fills in 8 KiB blocks)
        wait_until(lambda: file_size(d / "bus.log") >= 64 << 10, "the run's log to reach 64 KiB")
        p.send_signal(sig)
        so, se = p.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if p.poll() is None:
            stop(p, signal.SIGKILL)
    assert p.returncode == 130, se[-2000:]
    s = _run_frames_match(d)
    assert s["interrupted"] is True and not s["complete"]
    msgs = read_all(d / "bus.log")
    assert len(msgs) == sum(c["logged"] for c in s["frames"].values()) > 1000
    logger = json.loads((d / "logger.json").read_text())
    assert logger["written"] == logger["frames_total"] == len(msgs)
    assert wait_none_left(str(out)) == []
