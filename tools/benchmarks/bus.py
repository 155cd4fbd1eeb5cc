"""``cdc-sil bench bus``: SIL hub throughput and round-trip latency beside python-can's ``virtual``.

Every hub figure is measured between separate processes (``tools.hub.peers``) through a hub
that runs as its own process (``python -m tools.hub --port 0``), as in a SIL run:

- throughput: one source sends N frames as fast as it can, one sink counts them and checks
  the sequence (lossless and in order); frames/s = N / (time from GO to the sink's last frame);
- round trip: ping sends a frame, echo sends it back; median and p99 over M round trips;

with the nodes' bus at both ends (python-can's API on the project's ``cdcsil`` interface, what
``open_bus`` opens), with python-can's own ``socketcand`` client (``tcp_tune`` on and off), and
with raw sockets (:class:`RawClient`, batched sends) to show the hub's own share. The
``virtual`` row is python-can's in-process bus in this process (threads), the reference for
what python-can itself costs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

HELP = "hub throughput (frames/s, lossless) and round-trip latency vs python-can's virtual bus"
DESCRIPTION = __doc__

#: the bus targets (docs/design.md#targets)
TARGET_FRAMES_PER_S = 30_000
TARGET_MEDIAN_RTT_MS = 0.3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=100_000,
                        help="frames per throughput run (default 100000)")
    parser.add_argument("--round-trips", type=int, default=3000,
                        help="measured round trips per latency run (default 3000)")
    parser.add_argument("--repeat", type=int, default=3,
                        help="latency runs per variant, samples pooled (default 3): a shared "
                             "machine's scheduler noise then moves the median less")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures as JSON")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if a target (>= 30000 frames/s lossless, median round trip "
                             "<= 0.3 ms with the nodes' bus both ends) is missed")


def _virtual(frames: int, round_trips: int) -> dict[str, Any]:
    import threading

    import can

    chan = f"bench-{time.monotonic_ns()}"
    kw = dict(interface="virtual", channel=chan, ignore_config=True)
    with can.Bus(**kw) as tx, can.Bus(**kw) as rx:
        msgs = [can.Message(arbitration_id=0x400, data=i.to_bytes(4, "little"), is_extended_id=False)
                for i in range(frames)]
        got, in_order = 0, True
        t0 = time.perf_counter()
        for m in msgs:
            tx.send(m)
        while got < frames:
            m = rx.recv(1.0)
            if m is None:
                break
            in_order &= int.from_bytes(m.data, "little") == got
            got += 1
        elapsed = time.perf_counter() - t0

        stop = threading.Event()

        def echo() -> None:
            while not stop.is_set():
                m = rx.recv(0.1)
                if m is not None:
                    rx.send(can.Message(arbitration_id=0x301, data=m.data, is_extended_id=False))

        th = threading.Thread(target=echo, daemon=True)
        th.start()
        rtt: list[int] = []
        try:
            for i in range(200 + round_trips):
                data = i.to_bytes(4, "little")
                t = time.perf_counter_ns()
                tx.send(can.Message(arbitration_id=0x300, data=data, is_extended_id=False))
                while True:
                    m = tx.recv(1.0)
                    if m is None or bytes(m.data) == data:
                        break
                if m is not None and i >= 200:
                    rtt.append(time.perf_counter_ns() - t)
        finally:
            stop.set()
            th.join(2)
    return {"frames": frames, "received": got, "lossless": got == frames and in_order,
            "frames_per_s": got / elapsed, **_percentiles(rtt)}


def _percentiles(rtt_ns: list[int]) -> dict[str, float]:
    if len(rtt_ns) < 2:
        return {"median_ms": float("nan"), "p99_ms": float("nan")}
    q = statistics.quantiles(rtt_ns, n=100)
    return {"median_ms": statistics.median(rtt_ns) / 1e6, "p99_ms": q[98] / 1e6}


def _start_hub_process() -> tuple[Any, int]:
    import select
    import subprocess

    proc = subprocess.Popen([sys.executable, "-m", "tools.hub", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 20)
    line = proc.stdout.readline() if ready else ""
    if not line.startswith("listening on "):
        proc.kill()
        proc.wait(5)
        raise RuntimeError(f"hub did not start: {line!r}")
    return proc, int(line.rsplit(":", 1)[1])


def _hub_rows(port: int, frames: int, round_trips: int, repeat: int) -> list[dict[str, Any]]:
    from tools.hub.peers import launch

    variants = [("cdcsil (open_bus, the nodes' bus)", ["--client", "python-can"]),
                ("python-can socketcand, tcp_tune", ["--client", "python-can", "-i", "socketcand",
                                                     "--tcp-tune", "1"]),
                ("python-can socketcand, default", ["--client", "python-can", "-i", "socketcand",
                                                    "--tcp-tune", "0"]),
                ("raw sockets", ["--client", "raw"])]
    rows = []
    for label, client in variants:
        print(f"bench bus: hub throughput, {label} ...", file=sys.stderr, flush=True)
        sink, source = launch("127.0.0.1", port, [
            ["sink", "--index", "0", "--count", str(frames), *client],
            ["source", "--index", "1", "--count", str(frames), *client]], timeout_s=120)
        rows.append({"transport": "SIL hub (2 processes)", "client": label, "frames": frames,
                     "received": sink.get("received", 0),
                     "lossless": bool(sink.get("ok")) and source.get("returncode") == 0,
                     "frames_per_s": sink.get("frames_per_s", 0.0), "round_trips": 0,
                     "lost_round_trips": 0, "_rtt": []})
    # latency runs interleaved across variants, so load from elsewhere hits them alike
    for rep in range(repeat):
        for row, (label, client) in zip(rows, variants):
            print(f"bench bus: hub round trips {rep + 1}/{repeat}, {label} ...", file=sys.stderr,
                  flush=True)
            _, ping = launch("127.0.0.1", port, [
                ["echo", "--index", "0", *client],
                ["ping", "--index", "1", "--count", str(round_trips), "--samples", *client]],
                timeout_s=120)
            row["_rtt"] += ping.get("rtt_ns", [])
            row["lost_round_trips"] += ping.get("lost", round_trips)
    for row in rows:
        rtt = row.pop("_rtt")
        row["round_trips"] = len(rtt)
        row.update(_percentiles(rtt))
    return rows


def _table(rows: list[dict[str, Any]]) -> str:
    head = ("transport", "client", "frames/s", "lossless", "RTT median ms", "RTT p99 ms")
    body = [(r["transport"], r["client"], f"{r['frames_per_s']:,.0f}",
             f"{'yes' if r['lossless'] else 'NO'} ({r['received']}/{r['frames']})",
             f"{r['median_ms']:.3f}", f"{r['p99_ms']:.3f}") for r in rows]
    widths = [max(len(x[i]) for x in (head, *body)) for i in range(len(head))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*head), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*b) for b in body]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import logging
    import platform

    from tools.errors import UsageError

    if args.frames < 1000 or args.round_trips < 100 or args.repeat < 1:
        raise UsageError("--frames must be >= 1000, --round-trips >= 100, --repeat >= 1")
    logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
    print("bench bus: python-can virtual (in-process) ...", file=sys.stderr, flush=True)
    rows = [{"transport": "python-can virtual (1 process)", "client": "python-can",
             **_virtual(args.frames, args.round_trips)}]
    proc, port = _start_hub_process()
    try:
        rows += _hub_rows(port, args.frames, args.round_trips, args.repeat)
    finally:
        import signal

        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=10)
        except Exception:  # noqa: BLE001 - whatever happened, leave no process behind
            proc.kill()
            _, err = proc.communicate(timeout=5)
    hub_summary = err.strip().splitlines()[-1] if err.strip() else ""
    print(_table(rows))
    print(hub_summary)
    load = os.getloadavg()
    print(f"{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} "
          f"(other work on the machine widens p99 most)")
    main = rows[1]
    ok_tp = all(r["lossless"] and r["frames_per_s"] >= TARGET_FRAMES_PER_S for r in rows[1:])
    ok_rtt = main["median_ms"] is not None and main["median_ms"] <= TARGET_MEDIAN_RTT_MS
    print(f"targets: >= {TARGET_FRAMES_PER_S:,} frames/s lossless through the hub: "
          f"{'met' if ok_tp else 'MISSED'}; median round trip <= {TARGET_MEDIAN_RTT_MS} ms with "
          f"the nodes' bus both ends ({main['client']}): {'met' if ok_rtt else 'MISSED'} "
          f"({main['median_ms']:.3f} ms)")
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows, "hub": hub_summary, "python": platform.python_version(),
                                         "machine": platform.machine()}, indent=2) + "\n")
    return 1 if args.check and not (ok_tp and ok_rtt) else 0
