"""Nothing is lost when a sender closes: python-can's player on the cdcsil interface, raw clients.

``python -m can.player`` into the hub lost its last frames while the ECU answered: a socket
closed with unread data in it (the answers the player never reads) is reset, and the kernel
throws away what it had not sent yet. The cdcsil client half-closes and reads until the hub
closes; the hub fans out everything it read before a client's end. Hubs bind 127.0.0.1
ephemeral ports; every process and thread a test starts, it stops.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import can

from dbc.link.bus import SocketcandRawBus
from tools.hub import Hub, HubLimits
from tools.hub.rawclient import RawClient

ROOT = Path(__file__).resolve().parents[2]


class Answerer(threading.Thread):
    """Answers every 0x110 frame with a 0x100 (as the ECU does), so a sender gets frames back."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(daemon=True)
        self.bus, self.halt = bus, threading.Event()

    def run(self) -> None:
        while not self.halt.is_set():
            m = self.bus.recv(0.1)
            if m is not None and m.arbitration_id == 0x110:
                self.bus.send(can.Message(arbitration_id=0x100, data=m.data, is_extended_id=False))


class Counter(threading.Thread):
    """Collects the sequence numbers of 0x110 frames."""

    def __init__(self, bus: can.BusABC, n: int) -> None:
        super().__init__(daemon=True)
        self.bus, self.n, self.halt = bus, n, threading.Event()
        self.seq: list[int] = []
        self.done = threading.Event()

    def run(self) -> None:
        while not self.halt.is_set() and len(self.seq) < self.n:
            m = self.bus.recv(0.1)
            if m is not None and m.arbitration_id == 0x110:
                self.seq.append(int.from_bytes(m.data, "little"))
        self.done.set()


def _log(path: Path, n: int) -> None:
    with open(path, "w") as fh:
        for i in range(n):
            fh.write(f"({1000 + i * 0.0005:.6f}) cdc0 110#{i.to_bytes(4, 'little').hex().upper()}\n")


def test_python_cans_player_on_cdcsil_loses_nothing_while_it_is_answered(tmp_path: Path) -> None:
    n = 3000
    log = tmp_path / "play.log"
    _log(log, n)
    with Hub("127.0.0.1", 0) as hub:
        with SocketcandRawBus("cdc0", hub.host, hub.port) as ans_bus, \
                SocketcandRawBus("cdc0", hub.host, hub.port) as rx_bus:
            ans, counter = Answerer(ans_bus), Counter(rx_bus, n)
            ans.start()
            counter.start()
            try:
                assert hub.wait_for_clients(2)
                env = {**os.environ, "PYTHONPATH": str(ROOT)}
                p = subprocess.run([sys.executable, "-m", "can.player", "-i", "cdcsil", "--bus-kwargs",
                                    f"host={hub.host}", f"port={hub.port}", "-c", "cdc0", "--ignore-timestamps",
                                    str(log)], capture_output=True, text=True, timeout=120, env=env, cwd=ROOT)
                assert p.returncode == 0, p.stderr[-2000:]
                assert counter.done.wait(60), f"{len(counter.seq)} of {n}"
            finally:
                counter.halt.set()
                ans.halt.set()
                counter.join(10)
                ans.join(10)
        assert counter.seq == list(range(n))  # every frame, in order
        st = hub.stats()
        assert st.drops["socket_error"] == 0  # the player closed, no reset


def test_a_raw_sender_that_closes_right_after_its_frames_loses_none(tmp_path: Path) -> None:
    n = 5000
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)) as hub:
        receivers = [RawClient(hub.host, hub.port).handshake() for _ in range(3)]
        try:
            tx = RawClient(hub.host, hub.port).handshake()
            assert hub.wait_for_clients(4)
            tx.send(b"".join(b"< send 110 4 %x %x %x %x >" % tuple(i.to_bytes(4, "little")) for i in range(n)))
            tx.sock.close()  # at once: FIN right behind the data
            for r in receivers:
                got = [el.split()[4] for el in r.read_elements(n, 60)]
                assert got == [i.to_bytes(4, "little").hex().upper().encode() for i in range(n)]
        finally:
            for r in receivers:
                r.close()
        assert hub.stats().frames_in == n


def test_cdcsil_shutdown_delivers_what_it_sent_before(tmp_path: Path) -> None:
    """A sender that also receives (unread frames in its socket) sends a burst and shuts down."""
    n = 20_000
    with Hub("127.0.0.1", 0) as hub:
        with SocketcandRawBus("cdc0", hub.host, hub.port) as rx_bus:
            counter = Counter(rx_bus, n)
            counter.start()
            try:
                noisy = RawClient(hub.host, hub.port).handshake()  # sends to the sender too
                tx = SocketcandRawBus("cdc0", hub.host, hub.port)
                assert hub.wait_for_clients(3)
                noisy.send(b"< send 222 0  >" * 2000)
                tx.send_many([can.Message(arbitration_id=0x110, data=i.to_bytes(4, "little"), is_extended_id=False)
                              for i in range(n)])
                tx.shutdown()  # returns once the hub has read everything and closed its end
                assert counter.done.wait(60), f"{len(counter.seq)} of {n}"
                st = hub.stats()  # before the noisy raw client goes (it never read: a reset)
            finally:
                counter.halt.set()
                counter.join(10)
                noisy.close()
        assert counter.seq == list(range(n))
        assert st.drops["socket_error"] == 0 and st.clients_closed == 1
        assert tx._sock.fileno() == -1
