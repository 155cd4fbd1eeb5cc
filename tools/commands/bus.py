"""``cdc-sil bus``: the SIL hub alone, a socketcand raw-mode server on loopback."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path

HELP = "the SIL hub alone: socketcand raw-mode server on 127.0.0.1 (port 0: ephemeral, printed)"
DESCRIPTION = (
    "Run the SIL hub: a socketcand raw-mode server that fans CAN frames out between its "
    "clients (python-can's 'socketcand' interface, python -m can.logger, the plant and ECU "
    "nodes). The first line on stdout is 'listening on HOST:PORT' (flushed), so a parent "
    "started with --port 0 learns the ephemeral port; --port-file writes the port too. "
    "SIGINT or SIGTERM stop it cleanly and print its counters to stderr. It binds loopback "
    "only unless --allow-non-loopback is given: it has no authentication.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from tools.hub.server import DEFAULT_HOST, DEFAULT_PORT, HubLimits

    d = HubLimits()
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help=f"address to listen on (default {DEFAULT_HOST})")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"TCP port (default {DEFAULT_PORT}, socketcand's; 0 = ephemeral)")
    parser.add_argument("--allow-non-loopback", action="store_true",
                        help="permit a non-loopback --host (anyone reaching it can read and "
                             "inject frames)")
    parser.add_argument("--port-file", type=Path, metavar="FILE",
                        help="write the bound port (one line) to FILE once listening; removed "
                             "on a clean stop")
    parser.add_argument("--stats-file", type=Path, metavar="FILE",
                        help="write the hub's counters as JSON to FILE on stop")
    parser.add_argument("--max-clients", type=int, default=d.max_clients,
                        help=f"connections served at once (default {d.max_clients})")
    parser.add_argument("--max-out-bytes", type=int, default=d.max_out_bytes,
                        help="output queued for one client before it is dropped as a slow "
                             f"reader (default {d.max_out_bytes})")
    parser.add_argument("--max-bad-commands", type=int, default=d.max_bad_commands,
                        help="bad commands before a client is dropped "
                             f"(default {d.max_bad_commands})")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log connections (-v) and protocol details (-vv) to stderr")


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)  # a parent polling the file never reads half of it


def run(args: argparse.Namespace) -> int:
    import logging

    from tools.errors import CliError
    from tools.hub.server import Hub, HubLimits, NonLoopbackRefusedError

    level = logging.WARNING if args.verbose == 0 else logging.INFO if args.verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="cdc-sil bus: %(message)s", stream=sys.stderr)
    limits = HubLimits(max_clients=args.max_clients, max_out_bytes=args.max_out_bytes,
                       max_bad_commands=args.max_bad_commands)
    try:
        hub = Hub(args.host, args.port, allow_non_loopback=args.allow_non_loopback, limits=limits)
    except NonLoopbackRefusedError:
        # the API's message explains Hub(allow_non_loopback=True); a CLI user needs the flag only
        raise CliError(f"refusing non-loopback --host {args.host} (the hub has no authentication): "
                       "pass --allow-non-loopback") from None
    host, port = hub.bind()
    if args.port_file is not None:  # first, so a parent that read stdout finds the file too
        _write_atomic(args.port_file, f"{port}\n")
    print(f"listening on {host}:{port}", flush=True)

    def _on_signal(signum: int, _frame: object) -> None:
        hub.stop()

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        hub.serve_forever()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if args.port_file is not None:
            try:
                args.port_file.unlink()
            except OSError:
                pass
    stats = hub.stats()
    print(f"cdc-sil bus: stopped: {stats.summary()}", file=sys.stderr, flush=True)
    if args.stats_file is not None:
        _write_atomic(args.stats_file, json.dumps(stats.as_dict(), indent=2) + "\n")
    return 0
