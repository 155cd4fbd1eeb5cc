"""The ``cdcsil`` python-can interface (dbc.link.bus.SocketcandRawBus) on the SIL hub and on a
scripted socketcand server: python-can's API and tools, batching, liveness, the handshake."""

from __future__ import annotations

import logging
import os
import queue
import select
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator

import can
import pytest

from dbc.link.bus import ConnectionClosedError, NoServerError, SocketcandRawBus
from tools.hub import Hub, HubLimits
from tools.hub.rawclient import RawClient

logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)


@pytest.fixture
def hub() -> Iterator[Hub]:
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0.0)) as h:
        yield h


def _bus(hub: Hub, **kw) -> can.BusABC:
    return can.Bus(interface="cdcsil", channel="cdc0", host=hub.host, port=hub.port, ignore_config=True, **kw)


def _std(can_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def test_can_bus_opens_it_by_interface_name(hub: Hub) -> None:
    with _bus(hub) as a, _bus(hub) as b:
        assert isinstance(a, SocketcandRawBus) and f"cdc0@{hub.host}:{hub.port}" in a.channel_info
        assert hub.wait_for_clients(2, channel="cdc0")
        a.send(_std(0x123, b"\x01\x02"))
        m = b.recv(2.0)
        assert (m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_rx, m.channel) == \
            (0x123, b"\x01\x02", False, True, "cdc0")
        assert b.recv(0.0) is None


def test_send_many_is_one_write_in_order(hub: Hub) -> None:
    msgs = [_std(0x100 + n, bytes([n] * n)) for n in range(9)]
    msgs.append(can.Message(arbitration_id=0x1ABCDEF, data=b"\xff", is_extended_id=True))
    with _bus(hub) as a, _bus(hub) as b:
        assert hub.wait_for_clients(2, channel="cdc0")
        a.send_many(msgs)
        got = [b.recv(2.0) for _ in msgs]
    assert [(m.arbitration_id, bytes(m.data), m.is_extended_id) for m in got] == \
        [(m.arbitration_id, bytes(m.data), m.is_extended_id) for m in msgs]
    # the hub stamps the frames of one read alike: the batch arrived in one read
    assert len({m.timestamp for m in got}) == 1


def test_received_messages_keep_the_hubs_timestamps(hub: Hub) -> None:
    with _bus(hub) as a, _bus(hub) as b, RawClient(hub.host, hub.port).handshake("cdc0") as raw:
        assert hub.wait_for_clients(3, channel="cdc0")
        a.send(_std(0x321, b"\xaa"))
        element = raw.read_element(2.0)  # b"< frame 321 SECONDS.MICROS AA >"
        m = b.recv(2.0)
    assert m.timestamp == float(element.split()[3].decode())


def test_python_cans_socketcand_client_and_cdcsil_talk_both_ways(hub: Hub) -> None:
    with _bus(hub) as ours, can.Bus(interface="socketcand", channel="cdc0", host=hub.host, port=hub.port,
                                    ignore_config=True) as theirs:
        assert hub.wait_for_clients(2, channel="cdc0")
        ours.send(_std(0x10, b"\x01"))
        m = theirs.recv(2.0)
        assert (m.arbitration_id, bytes(m.data)) == (0x10, b"\x01")
        theirs.send(_std(0x20, bytes(range(8))))
        m = ours.recv(2.0)
        assert (m.arbitration_id, bytes(m.data)) == (0x20, bytes(range(8)))


def test_fileno_is_readable_when_a_frame_is_in(hub: Hub) -> None:
    with _bus(hub) as a, _bus(hub) as b:
        assert hub.wait_for_clients(2, channel="cdc0")
        assert select.select([b], [], [], 0)[0] == []
        a.send(_std(0x55))
        assert select.select([b], [], [], 2.0)[0] == [b]
        assert b.recv(0).arbitration_id == 0x55


def test_filters_apply(hub: Hub) -> None:
    with _bus(hub) as a, _bus(hub, can_filters=[{"can_id": 0x200, "can_mask": 0x700}]) as b:
        assert hub.wait_for_clients(2, channel="cdc0")
        a.send_many([_std(0x100), _std(0x201), _std(0x300), _std(0x2FF)])
        assert [b.recv(2.0).arbitration_id for _ in range(2)] == [0x201, 0x2FF]
        assert b.recv(0.05) is None


def test_a_closed_connection_raises_on_recv_and_send(hub: Hub) -> None:
    with _bus(hub) as bus:
        assert hub.wait_for_clients(1, channel="cdc0")
        hub.stop()
        with pytest.raises(ConnectionClosedError) as info:
            bus.recv(5.0)
        assert isinstance(info.value, can.CanOperationError) and isinstance(info.value, ConnectionError)
        with pytest.raises(can.CanOperationError):
            bus.recv(0.0)  # stays closed: no reading empty forever
        with pytest.raises(can.CanOperationError):
            bus.send(_std(0x1))


def test_frames_it_cannot_carry_are_refused_before_anything_is_written(hub: Hub) -> None:
    with _bus(hub) as a, _bus(hub) as b:
        assert hub.wait_for_clients(2, channel="cdc0")
        with pytest.raises(can.CanOperationError):
            a.send_many([_std(0x1), can.Message(arbitration_id=0x2, is_extended_id=False, is_remote_frame=True)])
        a.send(_std(0x3))
        assert b.recv(2.0).arbitration_id == 0x3


def test_no_server_is_a_quick_initialisation_error() -> None:
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(NoServerError, match=f"no socketcand server at 127.0.0.1:{port}") as info:
        can.Bus(interface="cdcsil", host="127.0.0.1", port=port, connect_timeout_s=0.1, ignore_config=True)
    assert isinstance(info.value, can.CanInitializationError)


class ScriptedServer:
    """A one-connection socketcand stand-in on 127.0.0.1: writes each reply after reading the
    client's next element (``None``: write without waiting)."""

    def __init__(self, script: list[tuple[bytes | None, bytes]]) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.received: list[bytes] = []
        self.done = threading.Event()
        self._script = script
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        conn, _ = self.listener.accept()
        with conn:
            buf = b""
            for wait, reply in self._script:
                while wait is not None and b">" not in buf:
                    chunk = conn.recv(4096)
                    if not chunk:
                        return
                    buf += chunk
                if wait is not None:
                    element, _, buf = buf.partition(b">")
                    self.received.append(element.strip() + b" >")
                conn.sendall(reply)
            self.done.wait(10)

    def close(self) -> None:
        self.done.set()
        self._thread.join(10)
        self.listener.close()

    def __enter__(self) -> "ScriptedServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def test_frames_right_behind_the_last_ok_are_kept() -> None:
    # python-can's client fails here (it reads < ok > with one recv and compares it whole)
    with ScriptedServer([(None, b"< hi >"), (b"open", b"< ok >"),
                         (b"rawmode", b"< ok >< frame 123 1.500000 AB >< error no such thing >")]) as srv:
        with SocketcandRawBus("can0", "127.0.0.1", srv.port) as bus:
            m = bus.recv(2.0)
            assert (m.arbitration_id, bytes(m.data), m.timestamp) == (0x123, b"\xab", 1.5)
            assert bus.recv(0.05) is None and bus.notices == 1
        assert srv.received == [b"< open can0 >", b"< rawmode >"]


def test_a_refusing_server_is_an_initialisation_error() -> None:
    with ScriptedServer([(None, b"< error hub full >")]) as srv:
        with pytest.raises(can.CanInitializationError, match="expected < hi >, got < error hub full >"):
            SocketcandRawBus("cdc0", "127.0.0.1", srv.port)


def test_python_can_logger_runs_on_it(hub: Hub) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "cdcsil", "-c", "cdc0",
                             "--bus-kwargs", f"host={hub.host}", f"port={hub.port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines: queue.Queue[str] = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stdout], daemon=True)
    reader.start()

    def next_line() -> str:
        return lines.get(timeout=60)

    try:
        while not next_line().startswith("Can Logger"):  # it prints this once its bus is open
            pass
        with _bus(hub) as tx:
            tx.send_many([_std(0x110, bytes([n])) for n in range(5)])
            got = [next_line() for _ in range(5)]
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        reader.join(10)
        proc.stdout.close()
        proc.stderr.close()
    assert [(ln.split()[3], ln.split()[-3]) for ln in got] == [("110", f"{n:02x}") for n in range(5)], got
