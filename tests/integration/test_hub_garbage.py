"""Every kind of garbage is counted and dropped; replies are bounded like frames.

A client that sends ``< echo >`` and never reads grew the hub without bound; a stream of ``>``
was never counted. Hubs bind 127.0.0.1 ephemeral ports in this process; every socket and
thread a test opens, it closes; waits are on events (a reply, a close, a count).
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator

import pytest

from tools.hub import Hub, HubLimits, protocol
from tools.hub.rawclient import RawClient


@pytest.fixture
def made() -> Iterator[list[RawClient]]:
    clients: list[RawClient] = []
    yield clients
    for c in clients:
        c.close()


def _join(hub: Hub, made: list[RawClient], **kw) -> RawClient:
    c = RawClient(hub.host, hub.port, **kw).handshake()
    made.append(c)
    return c


def _frame(line: bytes) -> tuple[bytes, bytes]:
    parts = line.split()
    return parts[2], parts[4] if len(parts) == 6 else b""


def _errors(reply: bytes) -> list[bytes]:
    return [e + b">" for e in reply.split(b">") if e.strip()]


#: (what a raw-mode client sends, the kind the hub counts it as)
GARBAGE = [
    (b">", "stray_close"),
    (b"  \n>", "stray_close"),
    (b"hello>", "outside_brackets"),
    (b"x< echo >", "outside_brackets"),
    (b"< send 123 1 " + b"0 " * 200 + b">", "malformed_send"),       # oversized, closed
    (b"< " + b"a" * 300 + b" >", "oversized"),
    (b"< hello >", "unknown_command"),
    (b"< send 999 1 0 >", "malformed_send"),
    (b"< send 123 9 >", "malformed_send"),
    (b"< send 123 1 zz >", "malformed_send"),
    (b"< send 12345 1 0 >", "malformed_send"),
    (b"< open cdc1 >", "wrong_state"),
    (b"< bcmmode >", "unsupported"),
    (b"< fdsend 123 0 >", "unsupported"),
    (b"< echo extra >", "malformed_command"),
]


@pytest.mark.parametrize(("bad", "kind"), GARBAGE, ids=[k + ":" + b[:12].decode() for b, k in GARBAGE])
def test_each_kind_of_garbage_is_answered_counted_by_kind_and_not_forwarded(made, bad: bytes, kind: str) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)) as hub:
        tx, rx = _join(hub, made), _join(hub, made)
        tx.send(bad + b"< send 010 1 1 >")
        assert tx.read_element(5).startswith(b"< error ")
        assert _frame(rx.read_element(5)) == (b"010", b"01")  # the good frame behind it passes
        st = hub.stats()
        assert st.bad_commands == 1 and st.bad_kinds[kind] == 1 and st.frames_in == 1


def test_an_element_without_its_end_is_one_bad_command_however_long(made) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)) as hub:
        tx, rx = _join(hub, made), _join(hub, made)
        tx.send(b"< send 123 8 " + b"ff " * 100_000)  # 300 kB, no '>': many reads of the hub
        tx.send(b">< send 011 1 2 >")
        assert _frame(rx.read_element(10)) == (b"011", b"02")
        st = hub.stats()
        assert st.bad_commands == 1 and st.bad_kinds["oversized"] == 1


def test_a_stream_of_closing_brackets_is_dropped_after_the_budget(made) -> None:
    limits = HubLimits(max_bad_commands=10, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        tx, rx = _join(hub, made), _join(hub, made)
        bad = _join(hub, made)
        try:
            for _ in range(64):  # 4 MB of '>' at most: the hub drops it in its first read
                bad.send(b">" * 65536)
        except OSError:
            pass
        reply = bad.read_all_until_closed(10)
        assert reply.endswith(b"< error 10 bad commands: closing >") and len(_errors(reply)) == 11
        st = hub.stats()
        assert st.drops["garbage"] == 1 and st.bad_kinds["stray_close"] == 10
        tx.send_frame(0x12, b"\x12")
        assert _frame(rx.read_element(5)) == (b"012", b"12")


def test_frames_before_the_garbage_that_drops_a_client_are_delivered(made) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(max_bad_commands=3, rawmode_grace_s=0)) as hub:
        rx = _join(hub, made)
        bad = _join(hub, made)
        frames = b"".join(b"< send 020 1 %x >" % i for i in range(50))
        bad.send(frames + b">>>" + b"< send 021 0 >")  # one write: 50 frames, 3 strays, a frame
        got = rx.read_elements(50, 10)
        assert [_frame(g) for g in got] == [(b"020", b"%02X" % i) for i in range(50)]
        assert bad.read_all_until_closed(10).endswith(b"3 bad commands: closing >")
        st = hub.stats()
        assert st.frames_in == 50 and st.drops["garbage"] == 1


def test_echo_in_a_loop_is_held_to_the_command_rate(made) -> None:
    """Echo requests beyond max_commands_per_s are bad commands: the client is dropped after
    a few replies instead of growing the hub's queue."""
    limits = HubLimits(max_commands_per_s=100, max_bad_commands=10, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        tx, rx = _join(hub, made), _join(hub, made)
        e = _join(hub, made, rcvbuf=4096)
        try:
            for _ in range(50):
                e.send(b"< echo >" * 4096)
        except OSError:
            pass  # dropped mid-way
        reply = e.read_all_until_closed(10)
        assert reply.count(protocol.ECHO) <= 101 and reply.endswith(b"10 bad commands: closing >")
        st = hub.stats()
        assert st.bad_kinds["command_rate"] == 10 and st.drops["garbage"] == 1
        tx.send_frame(0x13, b"")
        assert _frame(rx.read_element(5)) == (b"013", b"")


def test_replies_count_against_the_output_bound(made) -> None:
    """Without the command rate (set very high), echo replies alone fill a client's queue that
    never reads: it is dropped at max_out_bytes like a slow reader of frames."""
    limits = HubLimits(max_commands_per_s=1e9, max_out_bytes=64 << 10, flood_backlog_bytes=16 << 10,
                       sndbuf_bytes=4096, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        tx, rx = _join(hub, made), _join(hub, made)
        e = _join(hub, made, rcvbuf=4096)
        stop = threading.Event()

        def spam() -> None:
            try:
                while not stop.is_set():
                    e.sock.sendall(b"< echo >" * 1024)
            except OSError:
                pass  # dropped: the point

        t = threading.Thread(target=spam, daemon=True)
        t.start()
        try:
            e.sock.settimeout(30)
            assert wait_for(lambda: hub.stats().drops["slow_reader"] == 1, 30)
        finally:
            stop.set()
            try:
                e.sock.shutdown(socket.SHUT_RDWR)  # unblocks a sendall still waiting
            except OSError:
                pass  # the hub's close already did
            t.join(10)
        st = hub.stats()
        assert st.peak_out_bytes <= limits.max_out_bytes + 4096
        tx.send_frame(0x14, b"\x14")
        assert _frame(rx.read_element(5)) == (b"014", b"14")


def wait_for(pred, timeout_s: float) -> bool:
    """Poll ``pred`` (a counter of the hub's) until true or timeout; no fixed sleeps."""
    import time

    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            return False
        threading.Event().wait(0.005)
    return True


def test_garbage_clients_that_reconnect_do_not_stop_honest_round_trips(made) -> None:
    """200 connections that each send a burst of '>' and get dropped, while two clients keep
    exchanging frames: every honest frame arrives in order, every garbage connection is
    dropped and counted."""
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)) as hub:
        a, b = _join(hub, made), _join(hub, made)
        stop = threading.Event()
        dropped = [0]

        def garbage() -> None:
            for _ in range(200):
                if stop.is_set():
                    return
                try:
                    with socket.create_connection((hub.host, hub.port), timeout=10) as s:
                        s.sendall(b"< open cdc0 >< rawmode >" + b">" * 4096)
                        while s.recv(65536):
                            pass
                    dropped[0] += 1
                except OSError:
                    dropped[0] += 1

        t = threading.Thread(target=garbage, daemon=True)
        t.start()
        try:
            for i in range(300):
                a.send_frame(0x30, i.to_bytes(2, "little"))
                assert _frame(b.read_element(10)) == (b"030", i.to_bytes(2, "little").hex().upper().encode())
        finally:
            t.join(60)
            stop.set()
        assert dropped[0] == 200
        assert wait_for(lambda: hub.stats().drops["garbage"] == 200, 10), hub.stats().drops
