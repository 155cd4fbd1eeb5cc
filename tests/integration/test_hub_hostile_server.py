"""The nodes' ``cdcsil`` client against a hostile server squatting the hub's port.

A scripted fake server (a thread on a 127.0.0.1 ephemeral port, stopped by each test) does the
socketcand handshake and then sends what a real hub never would: malformed and oversized frame
lines, endless elements, a flood of stray ``>``. The client must count and skip each one, keep
the connection and every good frame in order, and keep its buffers bounded; the node's
:class:`~dbc.link.link.BusLink` on it must never count the bus as lost.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator

import can
import pytest

from dbc.link import wire
from dbc.link.bus import SocketcandRawBus
from dbc.link.link import BusLink
from dbc.frame import Frame

#: what a squatter sends between good frames; the count is how many bad elements each one is
HOSTILE = [
    (b"< frame 110 1.000000 " + b"AA" * 9 + b" >", 1),          # 9 bytes on classic CAN
    (b"< frame 110 1.000000 " + b"AB" * 30000 + b" >", 1),      # a 60 kB payload in one element
    (b"< frame " + b"F" * 30 + b" 1.000000 00 >", 1),          # an ID no CAN frame has
    (b"< frame FFF 1.000000 00 >", 1),                          # standard ID above 7FF
    (b"< frame 110 nan 00 >", 1),
    (b"< frame 110 1e999 00 >", 1),
    (b"< frame 110 1.000000 0 >", 1),                           # half a byte
    (b"< frame 110 1.000000 00 11 22 >", 1),
    (b"< frame >", 1),
    (b">" * 5000, 5000),                                        # stray closers
    (b"\x00\xff binary junk >", 1),
    (b"< frame 110 1.000000 0102", 1),                          # never closed: the next '<' wins
    (b"< frame 110 1.000000 " + b"A" * 200_000 + b" >", 1),   # 200 kB: over several reads
]


class HostileServer:
    """Accepts one client, does the handshake, then sends ``script`` and keeps reading."""

    def __init__(self, script: list[bytes]) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.script = script
        self.received = b""
        self.sent_all = threading.Event()
        self.got_probe = threading.Event()
        self.done = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        conn, _ = self.listener.accept()
        with conn:
            conn.settimeout(10)
            conn.sendall(b"< hi >")
            self._read_until(conn, b"< open cdc0 >")
            conn.sendall(b"< ok >")
            self._read_until(conn, b"< rawmode >")
            conn.sendall(b"< ok >")
            for blob in self.script:
                conn.sendall(blob)
            self.sent_all.set()
            try:
                self._read_until(conn, b"< send 123 1 a5 >")
                self.got_probe.set()
                self.done.wait(10)
            except OSError:
                pass

    def _read_until(self, conn: socket.socket, want: bytes) -> None:
        while want not in self.received:
            chunk = conn.recv(4096)
            if not chunk:
                raise ConnectionError("client closed")
            self.received += chunk

    def close(self) -> None:
        self.done.set()
        self._thread.join(10)
        self.listener.close()

    def __enter__(self) -> "HostileServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _good(i: int) -> bytes:
    return b"< frame 111 2.%06d %02X >" % (i, i)


def _script() -> tuple[list[bytes], int]:
    script, bad = [_good(0)], 0
    for i, (blob, n) in enumerate(HOSTILE, start=1):
        script += [blob, _good(i)]
        bad += n
    return script, bad


@pytest.fixture
def hostile() -> Iterator[tuple[HostileServer, int]]:
    script, bad = _script()
    with HostileServer(script) as srv:
        yield srv, bad


def test_bad_frames_from_the_server_are_counted_and_skipped_and_the_connection_stays(hostile) -> None:
    srv, expected_bad = hostile
    with SocketcandRawBus("cdc0", "127.0.0.1", srv.port) as bus:
        got: list[int] = []
        while len(got) < len(HOSTILE) + 1:
            m = bus.recv(10)
            assert m is not None, f"stalled after {got}"
            assert (m.arbitration_id, m.is_extended_id, m.dlc) == (0x111, False, 1)
            got.append(m.data[0])
            assert bus._parser.buffered() <= wire.MAX_ELEMENT_BYTES  # bounded however long the junk
        assert got == list(range(len(HOSTILE) + 1))  # every good frame, in order
        assert srv.sent_all.wait(10)
        assert bus.recv(0.2) is None
        assert bus.bad_elements == expected_bad
        # the connection still works both ways
        bus.send(can.Message(arbitration_id=0x123, data=b"\xa5", is_extended_id=False))
        assert srv.got_probe.wait(10)


def test_a_node_link_on_a_hostile_server_is_never_lost(hostile) -> None:
    srv, _ = hostile
    link = BusLink(SocketcandRawBus("cdc0", "127.0.0.1", srv.port))
    try:
        got = []
        while len(got) < len(HOSTILE) + 1:
            m = link.recv(10)
            assert m is not None and not link.lost
            got.append(m.data[0])
        assert link.send([Frame(0x123, b"\xa5")])
        assert srv.got_probe.wait(10)
        assert not link.lost and link.recv_errors == 0 and link.faults == {}
    finally:
        link.shutdown()


def test_a_server_that_never_ends_its_greeting_is_refused_with_a_bounded_buffer() -> None:
    listener = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def serve() -> None:
        conn, _ = listener.accept()
        with conn:
            try:
                while not stop.is_set():
                    conn.sendall(b"h" * 65536)  # 'hi' that never ends
            except OSError:
                pass

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        with pytest.raises(can.CanInitializationError, match="without an element end"):
            SocketcandRawBus("cdc0", "127.0.0.1", listener.getsockname()[1])
    finally:
        stop.set()
        t.join(10)
        listener.close()
