"""The SIL hub between real processes: lossless exchange, python-can's logger, candump tools.

Hubs bind 127.0.0.1 ephemeral ports only; every process started here is stopped here
(signal, then kill after a timeout).
"""

from __future__ import annotations

import json
import os
import random
import re
import select
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from tools.hub import Hub
from tools.hub.peers import launch
from waits import WAIT_TIMEOUT_S, process_state, tcp_peer_ports, tcp_queues, wait_until

ROOT = Path(__file__).resolve().parents[2]
TOTAL_FRAMES = 100_000
#: bound on one small `cdc-sil bench bus` (20 s on an idle machine; over 120 s seen at load 12)
BENCH_TIMEOUT_S = 600
LOG_LINE_RE = re.compile(r"^\((\d+)\.(\d{6})\) cdc0 ([0-9A-F]{3})#([0-9A-F]*) R$")


def _stop(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@pytest.fixture
def hub_process(tmp_path: Path) -> Iterator[tuple[str, int, subprocess.Popen, Path]]:
    """``python -m tools.hub --port 0``; the port is read from its first stdout line."""
    stats_file = tmp_path / "hub-stats.json"
    port_file = tmp_path / "hub.port"
    proc = subprocess.Popen([sys.executable, "-m", "tools.hub", "--port", "0", "--port-file",
                             str(port_file), "--stats-file", str(stats_file)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        # start-up is mostly imports (python-can pulls in asammdf and pandas where installed):
        # seconds of CPU that a machine at load 8-12 stretches well past 15 s
        ready, _, _ = select.select([proc.stdout], [], [], WAIT_TIMEOUT_S)
        assert ready, f"hub printed nothing within {WAIT_TIMEOUT_S:g} s"
        line = proc.stdout.readline()
        m = re.fullmatch(r"listening on (127\.0\.0\.1):(\d+)\n", line)
        assert m, line
        port = int(m.group(2))
        assert port_file.read_text() == f"{port}\n"
        yield m.group(1), port, proc, stats_file
    finally:
        _stop(proc, signal.SIGTERM)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def test_three_processes_exchange_100k_frames_lossless_in_order(hub_process) -> None:
    host, port, proc, stats_file = hub_process
    counts = [TOTAL_FRAMES // 3 + (1 if i < TOTAL_FRAMES % 3 else 0) for i in range(3)]
    assert sum(counts) == TOTAL_FRAMES
    peers = [["exchange", "--index", str(i), "--count", str(n), "--expect", str(TOTAL_FRAMES - n)]
             for i, n in enumerate(counts)]
    results = launch(host, port, peers, timeout_s=120)  # a deadline for a stall, far above a loaded run
    for i, r in enumerate(results):
        assert r["returncode"] == 0 and r["ok"], r
        assert r["errors"] == []
        others = {f"{0x200 + j:03X}": counts[j] for j in range(3) if j != i}
        assert r["per_sender"] == others  # every sender's last seq + 1: complete, in order
    _stop(proc, signal.SIGTERM)
    assert proc.returncode == 0
    stats = json.loads(stats_file.read_text())
    # data frames + one READY per peer + GO
    assert stats["frames_in"] == TOTAL_FRAMES + 3 + 1
    assert sum(stats["drops"].values()) == 0
    assert "stopped: clients" in proc.stderr.read()
    assert not (stats_file.parent / "hub.port").exists()


def test_hub_process_refuses_non_loopback_bind() -> None:
    out = subprocess.run([sys.executable, "-m", "tools.hub", "--host", "0.0.0.0", "--port", "0"],
                         capture_output=True, text=True, timeout=30, cwd=ROOT)
    assert out.returncode == 2
    assert out.stdout == ""
    err = out.stderr.strip()
    assert len(err.splitlines()) == 1 and "non-loopback" in err and "--allow-non-loopback" in err


def _has_read_everything(hub: Hub, logger: subprocess.Popen, logger_port: int):
    """A condition for :func:`wait_until`: the hub has nothing left for the logger, in its
    queue or in the kernel's, and the logger sleeps in its receive (python-can parses what a
    read brought before it waits again), twice in a row with no byte sent in between. The
    hub's own queue counts: ``frames_out`` counts a frame when it is queued, and a loaded
    machine once let two samples 20 ms apart find the sockets empty while the hub's thread had
    not written the last frames yet (the log lacked 11 of 700)."""
    last: list[object] = [None]

    def idle() -> bool:
        hub_side, logger_side = tcp_queues(hub.port, logger_port), tcp_queues(logger_port, hub.port)
        now = (hub.stats().bytes_out, hub_side, logger_side, process_state(logger.pid), hub.pending_out_bytes())
        quiet = hub_side == (0, 0) and logger_side is not None and logger_side[1] == 0 and now[3] == "S" \
            and now[4] == 0
        ok, last[0] = quiet and now == last[0], now if quiet else None
        return ok

    return idle


def _dbc_frames(n: int, seed: int) -> tuple[Path, list[can.Message], object]:
    """``n`` frames of the project's matrix with seeded random payloads."""
    import dbc

    db = dbc.load_database()
    rng = random.Random(seed)
    msgs = sorted(db.messages, key=lambda m: m.frame_id)
    frames = []
    for i in range(n):
        m = msgs[i % len(msgs)]
        frames.append(can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                                  data=bytes(rng.randrange(256) for _ in range(m.length))))
    return Path(dbc.default_dbc_path()), frames, db


@pytest.fixture(scope="module")
def hub_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[can.Message], object]:
    """``python -m can.logger`` writes a .log of 700 matrix frames sent through an in-process hub."""
    dbc_path, frames, db = _dbc_frames(700, seed=3)
    log_path = tmp_path_factory.mktemp("hublog") / "bus.log"
    with Hub("127.0.0.1", 0) as hub:
        logger = subprocess.Popen(
            [sys.executable, "-m", "can.logger", "-i", "socketcand", "-c", "cdc0", "--bus-kwargs",
             "host=127.0.0.1", f"port={hub.port}", "-f", str(log_path)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=log_path.parent)
        try:
            assert hub.wait_for_clients(1, timeout_s=20), "can.logger did not join the hub"
            (logger_port,) = tcp_peer_ports(hub.port)
            with can.Bus(interface="socketcand", host=hub.host, port=hub.port, channel="cdc0") as tx:
                for f in frames:
                    tx.send(f)
            wait_until(lambda: hub.stats().frames_out >= len(frames), f"the hub to forward {len(frames)} frames")
            # can.logger writes its file on SIGINT, and what it has not read by then is lost
            wait_until(_has_read_everything(hub, logger, logger_port),
                       "can.logger to read everything the hub sent it", poll_s=0.02)
        finally:
            _stop(logger, signal.SIGINT)
        assert hub.stats().frames_out == len(frames)
    return log_path, dbc_path, frames, db


def test_can_logger_writes_every_frame_through_the_hub(hub_log) -> None:
    log_path, _, frames, _ = hub_log
    lines = log_path.read_text().splitlines()
    assert len(lines) == len(frames)
    stamps = []
    for line, f in zip(lines, frames):
        m = LOG_LINE_RE.match(line)
        assert m, line
        assert int(m.group(3), 16) == f.arbitration_id and bytes.fromhex(m.group(4)) == f.data
        stamps.append(int(m.group(1)) * 1_000_000 + int(m.group(2)))
    assert stamps == sorted(stamps)  # hub-side timestamps never go back


def test_cantools_decode_reads_every_line(hub_log) -> None:
    log_path, dbc_path, frames, db = hub_log
    cantools = shutil.which("cantools", path=os.path.dirname(sys.executable)) or "cantools"
    with log_path.open() as stdin:
        out = subprocess.run([cantools, "decode", str(dbc_path)], stdin=stdin,
                             capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "Unknown frame id" not in out.stdout
    assert len([ln for ln in out.stdout.splitlines() if ln.endswith(" ::")]) == len(frames)
    names = re.findall(r"^(\w+)\($", out.stdout, flags=re.M)
    assert names == [db.get_message_by_frame_id(f.arbitration_id).name for f in frames]


@pytest.mark.skipif(shutil.which("log2long") is None, reason="can-utils log2long not installed")
def test_can_utils_log2long_reads_every_line(hub_log) -> None:
    log_path, _, frames, _ = hub_log
    with log_path.open() as stdin:
        out = subprocess.run(["log2long"], stdin=stdin, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0
    long_lines = out.stdout.splitlines()
    assert len(long_lines) == len(frames)
    for line, f in zip(long_lines, frames):
        fields = line.split()
        assert fields[1] == "cdc0" and int(fields[2], 16) == f.arbitration_id
        assert fields[3] == f"[{len(f.data)}]"
        assert bytes.fromhex("".join(fields[4:4 + len(f.data)])) == f.data


def test_bench_bus_runs_and_reports_lossless_rows(tmp_path: Path) -> None:
    out_json = tmp_path / "bench.json"
    out = subprocess.run([sys.executable, "-m", "tools", "bench", "bus", "--frames", "2000",
                          "--round-trips", "100", "--repeat", "1", "--json", str(out_json)],
                         capture_output=True, text=True, timeout=BENCH_TIMEOUT_S, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "RTT median ms" in out.stdout and "targets:" in out.stdout
    rows = json.loads(out_json.read_text())["rows"]
    assert [r["transport"].split()[0] for r in rows] == ["python-can", "SIL", "SIL", "SIL", "SIL"]
    assert [r["client"].split()[0] for r in rows[1:]] == ["cdcsil", "python-can", "python-can", "raw"]
    for r in rows:
        assert r["lossless"] and r["received"] == 2000 and r["frames_per_s"] > 0
        assert r["median_ms"] > 0 and r["p99_ms"] >= r["median_ms"]
    assert "drops: none" in out.stdout
