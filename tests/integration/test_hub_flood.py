"""Floods of valid frames: the sender over its share is throttled, or dropped, never the honest.

Hubs bind 127.0.0.1 ephemeral ports in this process; every flooder is a thread of the test
with a bound on its frames, stopped by the test. Rates in the asserts are upper bounds the
hub enforces (a loaded machine only lowers them), never speed targets.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Iterator

import pytest

from tools.hub import Hub, HubLimits
from tools.hub.rawclient import RawClient

FLOOD_ID = 0x111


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


class Flooder(threading.Thread):
    """Sends valid frames as fast as its socket takes them, up to ``limit`` frames."""

    def __init__(self, client: RawClient, limit: int = 5_000_000) -> None:
        super().__init__(daemon=True)
        self.client, self.limit = client, limit
        self.halt = threading.Event()
        self.sent = 0
        self.blob = b"".join(b"< send %03X 8 ff ff ff ff ff ff ff %x >" % (FLOOD_ID, i & 0xFF) for i in range(512))

    def run(self) -> None:
        try:
            while not self.halt.is_set() and self.sent < self.limit:
                self.client.sock.sendall(self.blob)
                self.sent += 512
        except OSError:
            pass  # throttled into a timeout or dropped: both fine

    def stop(self) -> None:
        self.halt.set()
        self.client.sock.settimeout(0.01)
        self.join(30)


class Reader(threading.Thread):
    """Reads one client; keeps the honest sequence (ID 0x0AA) and counts flood frames."""

    def __init__(self, client: RawClient, *, paused: threading.Event | None = None) -> None:
        super().__init__(daemon=True)
        self.client = client
        self.halt = threading.Event()
        self.paused = paused
        self.honest: list[int] = []
        self.flood = 0
        self.got = threading.Condition()

    def run(self) -> None:
        sock, buf = self.client.sock, b""
        sock.settimeout(0.1)
        while not self.halt.is_set():
            if self.paused is not None and self.paused.is_set():
                self.halt.wait(0.01)
                continue
            try:
                chunk = sock.recv(1 << 16)
            except TimeoutError:
                continue
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            *lines, buf = buf.split(b">")
            with self.got:
                for ln in lines:
                    if ln.startswith(b"< frame 0AA "):
                        self.honest.append(struct.unpack("<H", bytes.fromhex(ln.split()[4].decode()))[0])
                    elif ln.startswith(b"< frame 111 "):
                        self.flood += 1
                self.got.notify_all()

    def wait_honest(self, n: int, timeout_s: float) -> bool:
        with self.got:
            return self.got.wait_for(lambda: len(self.honest) >= n, timeout_s)

    def stop(self) -> None:
        self.halt.set()
        self.join(10)


def _honest(client: RawClient, n: int, period_s: float = 0.001, first: int = 0) -> None:
    """A node's traffic: frames ``first`` .. ``n - 1``, one every ``period_s`` (pacing, not a
    wait for anything)."""
    for i in range(first, n):
        client.send_frame(0xAA, struct.pack("<H", i))
        time.sleep(period_s)


@pytest.fixture
def readers() -> Iterator[list[Reader]]:
    """Readers started by a test; stopped after it."""
    made: list[Reader] = []
    yield made
    for r in made:
        r.stop()


def _node(hub: Hub, made: list[RawClient], readers: list[Reader]) -> RawClient:
    """An honest node's connection: it sends (the test does) and reads what it is sent, as a node does."""
    c = _join(hub, made)
    r = Reader(c)
    r.start()
    readers.append(r)
    return c


def test_a_flooder_is_throttled_to_its_share_and_honest_frames_arrive_in_order(made, readers) -> None:
    rate = 5000.0
    # the bus counts as shared for the whole test however long a loaded machine stalls the
    # honest sender between two frames (a gap longer than the window would let the flooder
    # have the bus alone, unthrottled, and break the bound below)
    limits = HubLimits(client_frames_per_s=rate, client_burst_frames=1000, share_window_s=60.0,
                       rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        honest, flood_c, rx = _node(hub, made, readers), _join(hub, made), _join(hub, made)
        reader = Reader(rx)
        reader.start()
        _honest(honest, 1)  # the bus is shared before the flood starts
        assert reader.wait_honest(1, 60)
        flooder = Flooder(flood_c)
        t0 = time.monotonic()
        flooder.start()
        try:
            _honest(honest, 1000, first=1)
            assert reader.wait_honest(1000, 60), f"{len(reader.honest)} of 1000 honest frames"
            elapsed = time.monotonic() - t0
            flood_seen = reader.flood
        finally:
            flooder.stop()
            reader.stop()
        assert reader.honest == list(range(1000))  # lossless, in order
        st = hub.stats()
        assert st.throttles > 0 and st.drops["slow_reader"] == 0
        # the hub read the flooder at its share: the bucket, plus what one read can overshoot
        one_read = limits.read_budget_bytes // 40
        assert flood_seen <= rate * elapsed + limits.client_burst_frames + 2 * one_read, (flood_seen, elapsed)
        assert flooder.sent > flood_seen  # it wanted far more than it got


def test_a_sender_alone_on_its_channel_is_not_throttled(made) -> None:
    """Work-conserving: with nobody else sending, a fast source gets what the receiver takes
    (a benchmark, a replay into a logger)."""
    limits = HubLimits(client_frames_per_s=1000.0, client_burst_frames=100, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        src, rx = _join(hub, made), _join(hub, made)
        reader = Reader(rx)
        reader.start()
        try:
            n = 20_000
            for k in range(0, n, 500):
                src.send(b"".join(b"< send 0AA 2 %x %x >" % (i & 0xFF, i >> 8) for i in range(k, k + 500)))
            assert reader.wait_honest(n, 60)
        finally:
            reader.stop()
        assert reader.honest == list(range(n))
        assert hub.stats().throttles == 0


def test_a_receiver_behind_a_flood_holds_the_flooder_back_and_keeps_its_slot(made, readers) -> None:
    """A receiver that stops reading for a moment while a flooder and an honest sender both fill
    its queue: at flood_backlog_bytes the flooder (over its share) is held back, the honest
    sender is not; the receiver stays and gets every honest frame once it reads again."""
    limits = HubLimits(client_frames_per_s=20_000.0, client_burst_frames=200, flood_backlog_bytes=32 << 10,
                       max_out_bytes=4 << 20, sndbuf_bytes=4096, flood_drop_s=0, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        honest, flood_c = _node(hub, made, readers), _join(hub, made)
        slow = _join(hub, made, rcvbuf=4096)
        fast = _join(hub, made)
        pause = threading.Event()
        pause.set()
        slow_reader, fast_reader = Reader(slow, paused=pause), Reader(fast)
        slow_reader.start()
        fast_reader.start()
        flooder = Flooder(flood_c)
        flooder.start()
        try:
            h = threading.Thread(target=_honest, args=(honest, 400), daemon=True)
            h.start()
            deadline = time.monotonic() + 60
            while hub.stats().backpressure_holds == 0 and time.monotonic() < deadline:
                pause.wait(0.01)  # polls the hub's counter
            assert fast_reader.wait_honest(100, 60)  # the honest sender goes on while the flooder waits
            pause.clear()  # the slow receiver reads again
            h.join(60)
            assert fast_reader.wait_honest(400, 60) and slow_reader.wait_honest(400, 60)
        finally:
            flooder.stop()
            slow_reader.stop()
            fast_reader.stop()
        st = hub.stats()
        assert st.backpressure_holds >= 1 and st.drops["slow_reader"] == 0 and st.drops["flood"] == 0, st
        assert slow_reader.honest == list(range(400)) and fast_reader.honest == list(range(400))


def test_a_flood_that_starts_before_anyone_sends_does_not_drop_the_receivers(made, readers) -> None:
    """Alone on the bus the flooder is not throttled, but the receivers that join (a logger,
    the nodes) hold it back to their pace instead of being dropped as slow readers."""
    limits = HubLimits(flood_backlog_bytes=64 << 10, max_out_bytes=512 << 10, sndbuf_bytes=4096,
                       rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        flooder = Flooder(_join(hub, made))
        flooder.start()
        try:
            pause = threading.Event()
            pause.set()
            late = Reader(_join(hub, made, rcvbuf=4096), paused=pause)  # joins the flood, reads late
            late.start()
            deadline = time.monotonic() + 60
            while hub.stats().backpressure_holds == 0 and time.monotonic() < deadline:
                pause.wait(0.01)
            pause.clear()
            honest = _node(hub, made, readers)
            _honest(honest, 200)
            assert late.wait_honest(200, 60)
        finally:
            flooder.stop()
            late.stop()
        st = hub.stats()
        assert st.backpressure_holds >= 1 and st.drops["slow_reader"] == 0, st
        assert late.honest == list(range(200))


def test_a_flooder_of_a_shared_bus_is_dropped_after_flood_drop_s(made, readers) -> None:
    limits = HubLimits(client_frames_per_s=5000.0, client_burst_frames=500, flood_drop_s=0.5, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        honest, flood_c, rx = _node(hub, made, readers), _join(hub, made), _join(hub, made)
        reader = Reader(rx)
        reader.start()
        flooder = Flooder(flood_c)
        flooder.start()
        try:
            i = 0
            deadline = time.monotonic() + 60
            while hub.stats().drops["flood"] == 0 and time.monotonic() < deadline:
                honest.send_frame(0xAA, struct.pack("<H", i))
                i += 1
                time.sleep(0.001)  # pacing of the honest node
            for _ in range(50):
                honest.send_frame(0xAA, struct.pack("<H", i))
                i += 1
            assert reader.wait_honest(i, 60)
        finally:
            flooder.stop()
            reader.stop()
        assert hub.stats().drops["flood"] == 1 and reader.honest == list(range(i))
        with pytest.raises(ConnectionError):  # the flooder was closed by the hub
            flood_c.sock.settimeout(5)
            while True:
                if not flood_c.sock.recv(1 << 16):
                    raise ConnectionError("closed by the hub")


def test_a_deaf_receiver_of_honest_traffic_is_still_the_one_dropped(made) -> None:
    """No flooder: a receiver that never reads is dropped at max_out_bytes (the honest senders
    are not throttled for it)."""
    limits = HubLimits(max_out_bytes=256 << 10, flood_backlog_bytes=64 << 10, sndbuf_bytes=4096,
                       rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        _join(hub, made, rcvbuf=4096)  # deaf
        a, b = _join(hub, made), _join(hub, made)
        reader = Reader(b)
        reader.start()
        try:
            n = 12_000
            for k in range(0, n, 200):
                a.send(b"".join(b"< send 0AA 2 %x %x >" % (i & 0xFF, i >> 8) for i in range(k, k + 200)))
                assert reader.wait_honest(k + 200, 30)
        finally:
            reader.stop()
        st = hub.stats()
        assert st.drops["slow_reader"] == 1 and st.drops["flood"] == 0 and st.throttles == 0
        assert reader.honest == list(range(n))


def test_a_channel_with_token_clients_is_shared_from_the_moment_they_join(made) -> None:
    """A SIL run's logger joins (with the token) and only listens: a flooder without the token
    is held to its share at once, before any node has sent a frame."""
    from dbc.link.bus import SocketcandRawBus

    token = "feedfacefeedfacefeedfacefeedface"
    limits = HubLimits(client_frames_per_s=5000.0, client_burst_frames=500, flood_drop_s=0, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits, token=token) as hub:
        with SocketcandRawBus("cdc0", hub.host, hub.port, token=token) as logger:
            flooder = Flooder(_join(hub, made))
            got, t0 = 0, time.monotonic()  # before the flood starts: the bound below holds from here
            flooder.start()
            try:
                while got < 20_000:
                    m = logger.recv(10)
                    assert m is not None
                    got += 1
                elapsed = time.monotonic() - t0
            finally:
                flooder.stop()
        st = hub.stats()
        assert st.throttles > 0 and st.clients_reserved == 1
        assert got <= limits.client_frames_per_s * elapsed + limits.client_burst_frames + 2000, (got, elapsed)
