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
    "only unless --allow-non-loopback is given: it has no authentication. "
    "Under abuse: a connection must reach raw mode within --handshake-timeout-s, at most "
    "--max-pending connections wait in their handshake (a newer one closes the oldest, which "
    "is told to try again) and at most --max-clients are in raw mode; --reserved-clients more "
    "slots are kept for clients that present the hub's token (from --token-file, created with "
    "a new random token if missing; clients pass --bus-kwargs token_file=FILE to the cdcsil "
    "interface). cdc-sil run does this for its own hub and children, with a new token per run, "
    "so silent or idle connections never lock its nodes out. A client whose queued output "
    "(frames and replies) passes --max-out-bytes is dropped; every bad element (garbage, a "
    "stray '>', an unknown or malformed command, an oversized one, commands beyond "
    "--max-commands-per-s) is answered with '< error ... >' and counted, and at "
    "--max-bad-commands the client is dropped. While other clients send on its channel, a "
    "client over --client-frames-per-s is throttled (not read until its share has refilled: "
    "nothing is lost), and a throttled sender that leaves an honest receiver far behind is "
    "dropped as a flooder. The counters (hub.json with --stats-file) name every drop and bad "
    "input by kind.")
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
    parser.add_argument("--token-file", type=Path, metavar="FILE",
                        help="the token that gives a client a reserved slot (created with a new "
                             "random token, mode 0600, if FILE does not exist)")
    parser.add_argument("--max-clients", type=int, default=d.max_clients,
                        help=f"raw-mode clients served at once besides the reserved ones (default {d.max_clients})")
    parser.add_argument("--reserved-clients", type=int, default=d.reserved_clients,
                        help=f"more raw-mode slots for clients with the token (default {d.reserved_clients})")
    parser.add_argument("--max-pending", type=int, default=d.max_pending,
                        help=f"connections in their handshake at once; a newer one closes the oldest "
                             f"(default {d.max_pending})")
    parser.add_argument("--handshake-timeout-s", type=float, default=d.handshake_timeout_s, metavar="S",
                        help=f"time from connect to raw mode before a connection is closed "
                             f"(default {d.handshake_timeout_s:g})")
    parser.add_argument("--max-out-bytes", type=int, default=d.max_out_bytes,
                        help="output (frames and replies) queued for one client before it is dropped "
                             f"as a slow reader (default {d.max_out_bytes})")
    parser.add_argument("--max-bad-commands", type=int, default=d.max_bad_commands,
                        help="bad elements before a client is dropped "
                             f"(default {d.max_bad_commands})")
    parser.add_argument("--max-commands-per-s", type=float, default=d.max_commands_per_s, metavar="N",
                        help="commands other than send (echo, open ...) per client and second; more "
                             f"count as bad (default {d.max_commands_per_s:g})")
    parser.add_argument("--client-frames-per-s", type=float, default=d.client_frames_per_s, metavar="N",
                        help="a client's share of a shared channel in frames per second, beyond which "
                             f"it is throttled; 0: no limit (default {d.client_frames_per_s:g})")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log connections (-v) and protocol details (-vv) to stderr")


def _write_atomic(path: Path, text: str) -> None:
    from dbc.link.outfile import write_output_text

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    write_output_text(tmp, text, replace=False)  # never through a link planted at the name
    os.replace(tmp, path)  # a parent polling the file never reads half of it


def _token(path: Path) -> str:
    """The token in ``path``, or a new one written there (mode 0600, never through a link)."""
    import secrets

    from tools.errors import CliError
    from tools.hub.server import valid_token

    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o600)
    except FileExistsError:
        try:
            token = path.read_text(encoding="ascii").strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise CliError(f"--token-file {path}: cannot read it: {exc}") from None
        if not valid_token(token):
            raise CliError(f"--token-file {path}: not a token (16 to 128 letters and digits)")
        return token
    except OSError as exc:
        raise CliError(f"--token-file {path}: cannot create it: {exc.strerror or exc}") from None
    token = secrets.token_hex(16)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(token + "\n")
    return token


def run(args: argparse.Namespace) -> int:
    import logging

    from tools.errors import CliError
    from tools.hub.server import Hub, HubLimits, NonLoopbackRefusedError

    level = logging.WARNING if args.verbose == 0 else logging.INFO if args.verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="cdc-sil bus: %(message)s", stream=sys.stderr)
    limits = HubLimits(max_clients=args.max_clients, reserved_clients=args.reserved_clients,
                       max_pending=args.max_pending, handshake_timeout_s=args.handshake_timeout_s,
                       max_out_bytes=args.max_out_bytes, max_bad_commands=args.max_bad_commands,
                       max_commands_per_s=args.max_commands_per_s,
                       client_frames_per_s=args.client_frames_per_s)
    token = None if args.token_file is None else _token(args.token_file)
    try:
        hub = Hub(args.host, args.port, allow_non_loopback=args.allow_non_loopback, limits=limits,
                  token=token)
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
