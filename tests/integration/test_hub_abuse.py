"""Hub abuse (the hub's limits, docs/design.md#bus): garbage, half frames, floods, clients that never read.

None of them may stall or starve the well-behaved clients; each is counted. Hubs bind
127.0.0.1 ephemeral ports; every thread and process a test starts, it stops.
"""

from __future__ import annotations

import logging
import random
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import can
import pytest

from tools.hub import Hub, HubConfigError, HubLimits, NonLoopbackRefusedError, check_bind_address
from tools.hub.rawclient import RawClient

logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)


@pytest.fixture
def made() -> Iterator[list[RawClient]]:
    clients: list[RawClient] = []
    yield clients
    for c in clients:
        c.close()


def _join(hub: Hub, made: list[RawClient], **kw: object) -> RawClient:
    c = RawClient(hub.host, hub.port, **kw).handshake()
    made.append(c)
    return c


def _wait(pred, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def _frame_fields(line: bytes) -> tuple[bytes, bytes]:
    parts = line.split()
    return parts[2], parts[4] if len(parts) == 6 else b""


def test_garbage_client_gets_errors_and_is_dropped_after_the_limit(made: list[RawClient]) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(max_bad_commands=5, rawmode_grace_s=0)) as hub:
        tx, rx = _join(hub, made), _join(hub, made)
        bad = _join(hub, made)
        assert hub.wait_for_clients(3)
        bad.send(b"< hello >" b"junk>" b"< send 999 1 0 >" b"< send 1 9 >" b"< send 1 1 zz >")
        reply = bad.read_all_until_closed(5)
        errors = [e for e in reply.split(b">") if e.strip()]
        assert len(errors) == 6 and all(e.startswith(b"< error ") for e in errors)
        assert b"5 bad commands: closing" in errors[-1]
        tx.send_frame(0x10, b"\x01")
        assert _frame_fields(rx.read_element(2)) == (b"010", b"01")
        s = hub.stats()
        assert s.bad_commands == 5 and s.drops["garbage"] == 1 and s.frames_in == 1


def test_random_binary_garbage_never_harms_the_hub(made: list[RawClient]) -> None:
    rng = random.Random(7)
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)) as hub:
        tx, rx = _join(hub, made), _join(hub, made)
        for i in range(30):
            g = RawClient(hub.host, hub.port)
            made.append(g)
            if i % 2:
                g.handshake()
            alphabet = b"<> send0123456789abcdefABCDEF\x00\xff\n" if i % 3 else bytes(range(256))
            blob = bytes(rng.choice(alphabet) for _ in range(rng.randrange(1, 4000)))
            try:
                g.send(blob)
            except OSError:
                pass  # the hub may already have dropped it
            tx.send_frame(0x20, bytes([i]))
            assert _frame_fields(rx.read_element(3)) == (b"020", b"%02X" % i)
        assert hub.wait_for_clients(2)
        s = hub.stats()
        assert s.bad_commands > 0 and s.drops["internal_error"] == 0


def test_endless_command_without_close_bracket_is_bounded(made: list[RawClient]) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(max_bad_commands=3, rawmode_grace_s=0)) as hub:
        tx, rx = _join(hub, made), _join(hub, made)
        g = _join(hub, made)
        try:
            for _ in range(100):
                g.send(b"< send 123 8" + b" 0" * 500)
        except OSError:
            pass  # dropped mid-way: that is the point
        assert _wait(lambda: hub.stats().drops["garbage"] == 1)
        tx.send_frame(0x30, b"")
        assert _frame_fields(rx.read_element(2)) == (b"030", b"")


def test_half_frames_from_many_clients_interleave_correctly(made: list[RawClient]) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)) as hub:
        senders = [_join(hub, made) for _ in range(4)]
        rx = _join(hub, made)
        assert hub.wait_for_clients(5)
        wires = [b"< send %03X 2 %x %x >" % (0x40 + k, k, i) for i in range(20) for k in range(4)]
        per = {k: b"".join(w for w in wires if w.startswith(b"< send %03X" % (0x40 + k))) for k in range(4)}
        pos = dict.fromkeys(range(4), 0)
        rng = random.Random(1)
        while any(pos[k] < len(per[k]) for k in range(4)):  # ragged slices, round robin
            for k in range(4):
                n = rng.randrange(1, 9)
                if pos[k] < len(per[k]):
                    senders[k].send(per[k][pos[k]:pos[k] + n])
                    pos[k] += n
        got = [_frame_fields(x) for x in rx.read_elements(80, 5)]
        for k in range(4):
            mine = [d for i, d in got if i == b"%03X" % (0x40 + k)]
            assert mine == [b"%02X%02X" % (k, i) for i in range(20)]
        assert hub.stats().bad_commands == 0


def test_client_that_never_reads_is_dropped_without_stalling_others(made: list[RawClient]) -> None:
    limits = HubLimits(max_out_bytes=256 << 10, sndbuf_bytes=16 << 10, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits) as hub:
        deaf = _join(hub, made, rcvbuf=4096)
        tx = _join(hub, made)
        kw = dict(interface="socketcand", host=hub.host, port=hub.port, channel="cdc0")
        with can.Bus(**kw) as rx:  # a well-behaved python-can reader beside the deaf one
            assert hub.wait_for_clients(3)
            n = 30_000
            got = 0

            def take(m: can.Message | None) -> None:
                nonlocal got
                assert m is not None, f"stalled after {got} frames"
                assert struct.unpack("<I", m.data)[0] == got
                got += 1

            for k in range(0, n, 100):
                tx.send(b"".join(b"< send 050 4 %x %x %x %x >" % tuple(struct.pack("<I", i))
                                 for i in range(k, k + 100)))
                while got < k + 100:  # rx keeps up; the deaf client falls ever further behind
                    take(rx.recv(10))  # a stall fails here, whatever the machine's speed
        s = hub.stats()
        assert s.drops["slow_reader"] == 1 and s.frames_in == n
        deaf.sock.settimeout(2)
        with pytest.raises(ConnectionError):  # what it had buffered, then the hub's close
            while True:
                if not deaf.sock.recv(1 << 16):
                    raise ConnectionError("closed by the hub")


FLOODER = r"""
import socket, sys, time
s = socket.create_connection(("127.0.0.1", int(sys.argv[1])))
s.recv(64); s.sendall(b"< open cdc0 >"); s.recv(64); s.sendall(b"< rawmode >"); s.recv(64)
blob = b"".join(b"< send 111 8 ff ff ff ff ff ff ff %x >" % (i & 0xff) for i in range(2000))
print("flooding", flush=True)
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    s.sendall(blob)
"""


class _Drain(threading.Thread):
    """Reads and discards everything a client receives (a sender that also listens)."""

    def __init__(self, client: RawClient) -> None:
        super().__init__(daemon=True)
        self.client, self.stopping = client, threading.Event()

    def run(self) -> None:
        self.client.sock.settimeout(0.2)
        while not self.stopping.is_set():
            try:
                if not self.client.sock.recv(1 << 16):
                    return
            except TimeoutError:
                continue
            except OSError:
                return

    def stop(self) -> None:
        self.stopping.set()
        self.join(5)


def test_a_flood_does_not_starve_a_normal_sender(made: list[RawClient]) -> None:
    with Hub("127.0.0.1", 0) as hub:
        normal = _join(hub, made)
        rx = _join(hub, made)
        assert hub.wait_for_clients(2)
        drain = _Drain(normal)
        drain.start()
        # the flood lasts until the test kills it: the normal frames must get through while it runs
        flood = subprocess.Popen([sys.executable, "-c", FLOODER, str(hub.port), "120"],
                                 stdout=subprocess.PIPE, text=True)
        arrivals: dict[int, float] = {}
        flood_at_arrival: dict[int, int] = {}
        flood_seen = [0]
        stop = threading.Event()

        def reader() -> None:
            buf = b""
            rx.sock.settimeout(0.2)
            while not stop.is_set():
                try:
                    chunk = rx.sock.recv(1 << 16)
                except TimeoutError:
                    continue
                if not chunk:
                    return
                now = time.monotonic()
                buf += chunk
                *lines, buf = buf.split(b">")
                for ln in lines:
                    if ln.startswith(b"< frame 111 "):
                        flood_seen[0] += 1
                    elif ln.startswith(b"< frame 0AA "):
                        i = int(ln.split()[4], 16)
                        arrivals[i] = now
                        flood_at_arrival[i] = flood_seen[0]

        t = threading.Thread(target=reader, daemon=True)
        t.start()
        try:
            assert flood.stdout.readline().strip() == "flooding"
            assert _wait(lambda: flood_seen[0] > 10_000, 30), "the flood never reached the hub"
            sent_at = {}
            for i in range(100):
                sent_at[i] = time.monotonic()
                normal.send_frame(0xAA, bytes([i]))
                time.sleep(0.005)  # pacing: a normal sender's cycle, not a wait for anything
            assert _wait(lambda: len(arrivals) == 100, 30), f"only {len(arrivals)} of 100 normal frames"
            flood_at_last = flood_at_arrival[99]
            # flood frames keep arriving behind the last normal frame: it was not queued behind the flood
            assert _wait(lambda: flood_seen[0] > flood_at_last + 1000, 30), "the flood stopped arriving"
            flood_running = flood.poll() is None
            lat = [arrivals[i] - sent_at[i] for i in range(100)]
        finally:
            flood.kill()
            flood.wait(5)
            flood.stdout.close()
            stop.set()
            t.join(5)
            drain.stop()
        assert flood_running, "flood ended before the normal frames got through: test proves nothing"
        # in order, and each within a deadline a starved sender would miss (the flood runs for
        # minutes); not a latency figure: a loaded machine delays them by tens of milliseconds
        assert sorted(arrivals, key=arrivals.get) == list(range(100))
        assert max(lat) < 5.0, f"a normal frame took {max(lat):.2f} s behind the flood"
        print(f"\nnormal frames behind the flood: median {sorted(lat)[50] * 1e3:.1f} ms, max {max(lat) * 1e3:.1f} ms")
        assert hub.stats().drops["slow_reader"] == 0


def test_connect_and_reset_storm(made: list[RawClient]) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)) as hub:
        tx, rx = _join(hub, made), _join(hub, made)
        assert hub.wait_for_clients(2)
        for i in range(40):
            s = socket.create_connection((hub.host, hub.port))
            if i % 2:
                s.sendall(b"< open cdc0 >< rawmode >< send 123 1 ")
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # RST
            s.close()
            tx.send_frame(0x60, bytes([i]))
            assert _frame_fields(rx.read_element(2)) == (b"060", b"%02X" % i)
        assert _wait(lambda: hub.stats().clients_connected == 2)


def test_silent_clients_and_full_hub(made: list[RawClient]) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(max_clients=2, rawmode_grace_s=0)) as hub:
        silent = [RawClient(hub.host, hub.port) for _ in range(2)]  # connect, never say a word
        made.extend(silent)
        tx, rx = _join(hub, made), _join(hub, made)  # silent connections take no raw-mode slot
        extra = RawClient(hub.host, hub.port)
        made.append(extra)
        assert extra.read_element(3) == b"< hi >"
        extra.send(b"< open cdc0 >")
        assert extra.read_all_until_closed(3) == b"< error hub full >"
        tx.send_frame(0x70, b"\x07")
        assert _frame_fields(rx.read_element(2)) == (b"070", b"07")
        assert hub.stats().drops["hub_full"] == 1


def test_stop_closes_every_client(made: list[RawClient]) -> None:
    hub = Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)).start()
    try:
        c = _join(hub, made)
        assert hub.wait_for_clients(1)
    finally:
        stats = hub.stop()
    assert c.read_all_until_closed(3) == b""
    assert stats.clients_connected == 0 and stats.clients_accepted == 1


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.0.2.1"])
def test_non_loopback_bind_is_refused_unless_allowed(host: str) -> None:
    with pytest.raises(NonLoopbackRefusedError, match="non-loopback.*--allow-non-loopback"):
        Hub(host, 0)
    check_bind_address(host, allow_non_loopback=True)  # allowed: no error (and no bind here)


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "127.0.0.2"])
def test_loopback_hosts_pass_the_check(host: str) -> None:
    check_bind_address(host, allow_non_loopback=False)


@pytest.mark.parametrize(("field", "value"), [("max_clients", 0), ("max_out_bytes", -1),
                                               ("read_budget_bytes", 100), ("rawmode_grace_s", 9.0),
                                               ("max_bad_commands", True)])
def test_limits_are_validated_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(HubConfigError, match=field):
        HubLimits(**{field: value})


def test_python_can_clients_can_join_while_frames_flow() -> None:
    """python-can reads the rawmode '< ok >' with one recv(256) and compares it exactly: a
    frame in the same read breaks its constructor. The hub holds frames to a new client
    briefly (HubLimits.rawmode_grace_s), so joining a busy bus works."""
    with Hub("127.0.0.1", 0) as hub:
        with RawClient(hub.host, hub.port) as noisy:
            noisy.handshake()
            drain = _Drain(noisy)
            drain.start()
            stop = threading.Event()

            def chatter() -> None:
                i = 0
                while not stop.is_set():
                    noisy.send_frame(0x123, i.to_bytes(4, "little"))
                    i += 1
                    time.sleep(0.0002)  # pacing: a busy bus, not a wait for anything

            t = threading.Thread(target=chatter, daemon=True)
            t.start()
            buses = []
            try:
                for _ in range(15):
                    buses.append(can.Bus(interface="socketcand", host=hub.host, port=hub.port,
                                         channel="cdc0"))
                for b in buses:
                    m = b.recv(2)
                    assert m is not None and m.arbitration_id == 0x123
            finally:
                stop.set()
                t.join(5)
                for b in buses:
                    b.shutdown()
                drain.stop()
