"""Waiting on the event a test needs, never on a fixed sleep.

A fixed ``time.sleep`` guesses how long something takes; on a loaded machine the guess is
wrong and the test flakes, on an idle one it wastes time. :func:`wait_until` polls the
condition itself (a line in a file, a counter, a socket's state) and fails with a message
naming what did not happen, after a timeout generous enough for a machine at a load
average of 8 on 2 cores. :func:`tcp_queues` reads a loopback connection's kernel queues,
for tests that must know a peer has read everything sent to it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import pytest

T = TypeVar("T")

#: default timeout of a wait [s]: far above what any event takes on an idle machine
WAIT_TIMEOUT_S = 30.0


def wait_until(condition: Callable[[], T], what: str, timeout_s: float = WAIT_TIMEOUT_S,
               poll_s: float = 0.005) -> T:
    """Poll ``condition()`` until it returns a true value, and return that value.

    Fails the test with "timed out after N s waiting for WHAT" when it does not happen
    within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s:g} s waiting for {what}", pytrace=False)
        time.sleep(poll_s)


def file_size(path: Path) -> int:
    """Size of ``path`` in bytes, 0 while it does not exist."""
    try:
        return Path(path).stat().st_size
    except OSError:
        return 0


def tcp_queues(local_port: int, remote_port: int) -> tuple[int, int] | None:
    """(send queue, receive queue) in bytes of the IPv4 TCP socket 127.0.0.1:local_port ->
    127.0.0.1:remote_port, from /proc/net/tcp (Linux); None when there is no such socket.

    The send queue counts bytes not yet acknowledged by the peer, the receive queue bytes
    the owner has not read yet.
    """
    want_local, want_remote = f"0100007F:{local_port:04X}", f"0100007F:{remote_port:04X}"
    with open("/proc/net/tcp") as fh:
        next(fh)
        for line in fh:
            f = line.split()
            if f[1] == want_local and f[2] == want_remote:
                tx, rx = f[4].split(":")
                return int(tx, 16), int(rx, 16)
    return None


def tcp_peer_ports(server_port: int) -> list[int]:
    """Client ports of the established loopback connections to ``server_port`` (Linux)."""
    want = f"0100007F:{server_port:04X}"
    out = []
    with open("/proc/net/tcp") as fh:
        next(fh)
        for line in fh:
            f = line.split()
            if f[2] == want and f[3] == "01":  # remote is the server, state ESTABLISHED
                out.append(int(f[1].split(":")[1], 16))
    return out


def process_state(pid: int) -> str:
    """One-letter state of a process from /proc (R running or runnable, S sleeping ...), "" if gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return ""
