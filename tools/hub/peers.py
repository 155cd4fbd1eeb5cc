"""Client processes that exercise a hub: ``python -m tools.hub.peers ROLE [bus options] ...``.

Used by the end-to-end tests and ``cdc-sil bench bus``; each run prints one JSON line with
its counts on stdout and exits 0 when it saw everything it expected, 1 otherwise.

Every role first announces itself with a READY frame (ID 0x7E0, data = its index) and then
waits for GO (0x7E1) from the coordinator, so no frame is sent before every peer is on the
bus. Roles:

- ``exchange``: send ``--count`` frames (ID 0x200 + index, data = uint32 sequence number,
  little-endian) while receiving the other peers' frames, checking each sender's sequence is
  complete and in order; stop when ``--expect`` frames from others have arrived.
- ``source`` / ``sink``: throughput; the sink reports frames/s from GO to its last frame.
- ``echo`` / ``ping``: round trips; ping sends 0x300 and waits for the echo's 0x301.

``--client raw`` replaces python-can's socketcand client by :class:`RawClient` (batches its
sends), to show how much of a figure is the hub's.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import sys
import time
from typing import Any

READY_ID = 0x7E0
GO_ID = 0x7E1
STOP_ID = 0x7E2
EXCHANGE_BASE_ID = 0x200
PING_ID, PONG_ID = 0x300, 0x301
STREAM_ID = 0x400


class _PyCan:
    def __init__(self, args: argparse.Namespace) -> None:
        import can

        from dbc.link.options import open_bus

        self._can = can
        self.bus = open_bus(args, **({"tcp_tune": args.tcp_tune} if args.tcp_tune is not None else {}))

    def send(self, can_id: int, data: bytes) -> None:
        self.bus.send(self._can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def recv(self, timeout_s: float) -> tuple[int, bytes] | None:
        m = self.bus.recv(timeout_s)
        return None if m is None else (m.arbitration_id, bytes(m.data))

    def close(self) -> None:
        self.bus.shutdown()


class _Raw:
    def __init__(self, args: argparse.Namespace) -> None:
        from tools.hub.rawclient import RawClient

        host, port = args.hub
        self.client = RawClient(host, port).handshake(getattr(args, "channel", "cdc0"))

    def send(self, can_id: int, data: bytes) -> None:
        self.client.send_frame(can_id, data)

    def recv(self, timeout_s: float) -> tuple[int, bytes] | None:
        try:
            el = self.client.read_element(max(timeout_s, 1e-4))
        except TimeoutError:
            return None
        parts = el.split(b" ")
        if len(parts) < 5 or parts[1] != b"frame":
            return None
        return int(parts[2], 16), bytes.fromhex(parts[4].decode())

    def close(self) -> None:
        self.client.close()


def _sync(peer: Any, index: int, timeout_s: float) -> float:
    """READY, then wait for GO; returns the perf_counter time GO arrived."""
    peer.send(READY_ID, bytes([index]))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = peer.recv(0.5)
        if got is not None and got[0] == GO_ID:
            return time.perf_counter()
    raise TimeoutError("no GO from the coordinator")


def _exchange(peer: Any, args: argparse.Namespace) -> dict[str, Any]:
    nxt: dict[int, int] = {}
    errors: list[str] = []
    received = 0
    own = EXCHANGE_BASE_ID + args.index

    def take(got: tuple[int, bytes]) -> None:
        nonlocal received
        cid, data = got
        if not EXCHANGE_BASE_ID <= cid < EXCHANGE_BASE_ID + 64 or cid == own:
            return
        seq = int.from_bytes(data[:4], "little")
        want = nxt.get(cid, 0)
        if seq != want and len(errors) < 10:
            errors.append(f"from {cid:03X}: got seq {seq}, expected {want}")
        nxt[cid] = seq + 1
        received += 1

    t0 = _sync(peer, args.index, args.timeout_s)
    deadline = time.monotonic() + args.timeout_s
    for seq in range(args.count):
        peer.send(own, seq.to_bytes(4, "little") + bytes([args.index, 0xA5, 0x5A, seq & 0xFF]))
        if seq % 8 == 7:  # drain now and then so neither side's buffers pile up
            while (got := peer.recv(0)) is not None:
                take(got)
    while received < args.expect and time.monotonic() < deadline:
        got = peer.recv(0.5)
        if got is not None:
            take(got)
    return {"sent": args.count, "received": received, "expected": args.expect,
            "per_sender": {f"{k:03X}": v for k, v in sorted(nxt.items())}, "errors": errors,
            "elapsed_s": time.perf_counter() - t0,
            "ok": not errors and received == args.expect}


def _source(peer: Any, args: argparse.Namespace) -> dict[str, Any]:
    t0 = _sync(peer, args.index, args.timeout_s)
    if isinstance(peer, _Raw):
        # pre-encoded commands in batches: the hub, not the client, is the bottleneck
        cmds = [f"< send {STREAM_ID:03X} 4 {' '.join(f'{b:x}' for b in i.to_bytes(4, 'little'))} >".encode()
                for i in range(args.count)]
        for k in range(0, len(cmds), 64):
            peer.client.send(b"".join(cmds[k:k + 64]))
    else:
        for i in range(args.count):
            peer.send(STREAM_ID, i.to_bytes(4, "little"))
    return {"sent": args.count, "elapsed_s": time.perf_counter() - t0, "ok": True}


def _sink(peer: Any, args: argparse.Namespace) -> dict[str, Any]:
    t0 = _sync(peer, args.index, args.timeout_s)
    deadline = time.monotonic() + args.timeout_s
    n = 0
    in_order = True
    t_last = t0
    if isinstance(peer, _Raw):
        sock, buf = peer.client.sock, peer.client.buf
        sock.settimeout(1.0)
        while n < args.count and time.monotonic() < deadline:
            try:
                chunk = sock.recv(1 << 16)
            except TimeoutError:
                continue
            if not chunk:
                break
            buf += chunk
            *lines, buf = buf.split(b">")
            for ln in lines:
                parts = ln.split()
                if len(parts) == 5 and parts[2] == b"%03X" % STREAM_ID:
                    seq = int.from_bytes(bytes.fromhex(parts[4].decode()), "little")
                    in_order &= seq == n
                    n += 1
            t_last = time.perf_counter()
    else:
        while n < args.count and time.monotonic() < deadline:
            got = peer.recv(0.5)
            if got is not None and got[0] == STREAM_ID:
                in_order &= int.from_bytes(got[1], "little") == n
                n += 1
                t_last = time.perf_counter()
    elapsed = t_last - t0
    return {"received": n, "expected": args.count, "in_order": in_order, "elapsed_s": elapsed,
            "frames_per_s": n / elapsed if elapsed > 0 else 0.0,
            "ok": in_order and n == args.count}


def _echo(peer: Any, args: argparse.Namespace) -> dict[str, Any]:
    _sync(peer, args.index, args.timeout_s)
    n = 0
    deadline = time.monotonic() + args.timeout_s
    while time.monotonic() < deadline:
        got = peer.recv(0.5)
        if got is None:
            continue
        if got[0] == PING_ID:
            peer.send(PONG_ID, got[1])
            n += 1
        elif got[0] == STOP_ID:
            break
    return {"echoed": n, "ok": True}


def _ping(peer: Any, args: argparse.Namespace) -> dict[str, Any]:
    _sync(peer, args.index, args.timeout_s)
    rtt_ns: list[int] = []
    lost = 0
    for i in range(args.warmup + args.count):
        data = i.to_bytes(4, "little")
        t = time.perf_counter_ns()
        peer.send(PING_ID, data)
        while True:
            got = peer.recv(1.0)
            if got is None:
                lost += 1
                break
            if got[0] == PONG_ID and got[1] == data:
                if i >= args.warmup:
                    rtt_ns.append(time.perf_counter_ns() - t)
                break
    peer.send(STOP_ID, b"")
    rtt_ns.sort()
    q = statistics.quantiles(rtt_ns, n=100) if len(rtt_ns) > 1 else [0.0] * 99
    extra = {"rtt_ns": rtt_ns} if args.samples else {}
    return {"round_trips": len(rtt_ns), "lost": lost, **extra,
            "median_ms": statistics.median(rtt_ns) / 1e6 if rtt_ns else None,
            "p99_ms": q[98] / 1e6, "ok": lost == 0}


def coordinate(host: str, port: int, n_peers: int, *, channel: str = "cdc0",
               timeout_s: float = 30.0) -> None:
    """Wait for ``n_peers`` READY frames on the hub, send GO, leave the bus."""
    from tools.hub.rawclient import RawClient

    with RawClient(host, port, timeout_s=timeout_s) as c:
        c.handshake(channel)
        ready: set[int] = set()
        deadline = time.monotonic() + timeout_s
        while len(ready) < n_peers:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"only {len(ready)} of {n_peers} peers ready")
            parts = c.read_element(left).split()
            if len(parts) >= 5 and parts[1] == b"frame" and int(parts[2], 16) == READY_ID:
                ready.add(int(parts[4], 16))
        c.send_frame(GO_ID, b"")
        c.sock.shutdown(socket.SHUT_WR)  # the hub reads GO, sees EOF and closes: no reset
        c.read_all_until_closed(timeout_s)


def launch(host: str, port: int, peers: list[list[str]], *, timeout_s: float = 60.0,
           channel: str = "cdc0") -> list[dict[str, Any]]:
    """Run one ``python -m tools.hub.peers`` process per argument list, coordinate, collect.

    Every process is waited for, and killed if it outlives ``timeout_s``.
    """
    import subprocess

    procs = [subprocess.Popen([sys.executable, "-m", "tools.hub.peers", *argv, "--hub",
                               f"{host}:{port}", "--timeout-s", str(timeout_s)],
                              stdout=subprocess.PIPE, text=True) for argv in peers]
    results: list[dict[str, Any]] = []
    try:
        coordinate(host, port, len(peers), channel=channel, timeout_s=timeout_s)
        deadline = time.monotonic() + timeout_s + 5
        for p in procs:
            out, _ = p.communicate(timeout=max(0.1, deadline - time.monotonic()))
            line = out.strip().splitlines()[-1] if out.strip() else "{}"
            results.append({"returncode": p.returncode, **json.loads(line)})
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
            if p.stdout is not None:
                p.stdout.close()
    return results


ROLES = {"exchange": _exchange, "source": _source, "sink": _sink, "echo": _echo, "ping": _ping}


def main(argv: list[str] | None = None) -> int:
    from dbc.link.options import add_bus_arguments

    p = argparse.ArgumentParser(prog="python -m tools.hub.peers", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("role", choices=sorted(ROLES))
    p.add_argument("--index", type=int, default=0, help="peer number (0..63)")
    p.add_argument("--count", type=int, default=1000, help="frames to send / round trips")
    p.add_argument("--expect", type=int, default=0, help="exchange: frames expected from others")
    p.add_argument("--warmup", type=int, default=200, help="ping: round trips not measured")
    p.add_argument("--samples", action="store_true", help="ping: include every round trip (ns)")
    p.add_argument("--client", choices=("python-can", "raw"), default="python-can")
    p.add_argument("--tcp-tune", type=lambda s: s == "1", default=None, metavar="0|1",
                   help="python-can socketcand tcp_tune (default: what open_bus picks)")
    p.add_argument("--timeout-s", type=float, default=60.0)
    add_bus_arguments(p)
    args = p.parse_args(argv)
    if args.client == "raw" and args.hub is None:
        p.error("--client raw needs --hub HOST:PORT")
    peer = _Raw(args) if args.client == "raw" else _PyCan(args)
    try:
        result = ROLES[args.role](peer, args)
    except TimeoutError as exc:
        result = {"ok": False, "errors": [str(exc)]}
    finally:
        peer.close()
    result = {"role": args.role, "index": args.index, "client": args.client, **result}
    print(json.dumps(result), flush=True)
    return 0 if result.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
