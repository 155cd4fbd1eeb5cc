"""The hub's connection limits: silent sockets, handshake deadline, reserved slots for the token.

Hubs bind 127.0.0.1 ephemeral ports in this process; every socket and thread a test opens, it
closes. Counts are bounded (at most a few hundred connections) and every wait is on an event
(a reply, a close, a count), never a sleep.
"""

from __future__ import annotations

import logging
import socket
import threading
from collections.abc import Iterator

import can
import pytest

from dbc.link import wire
from dbc.link.bus import SocketcandRawBus
from tools.hub import Hub, HubConfigError, HubLimits, protocol
from tools.hub.rawclient import RawClient

logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)

TOKEN = "0123456789abcdef0123456789abcdef"


@pytest.fixture
def socks() -> Iterator[list[socket.socket]]:
    made: list[socket.socket] = []
    yield made
    for s in made:
        s.close()


def _silent(hub: Hub, socks: list[socket.socket]) -> socket.socket:
    s = socket.create_connection((hub.host, hub.port))
    socks.append(s)
    return s


def _idle_raw(hub: Hub, socks: list[socket.socket]) -> RawClient:
    """A client that joins raw mode and then just sits there (it holds a slot)."""
    c = RawClient(hub.host, hub.port).handshake()
    socks.append(c.sock)
    return c


def _bus(hub: Hub, **kw) -> SocketcandRawBus:
    return SocketcandRawBus("cdc0", hub.host, hub.port, **kw)


def _exchange(a: can.BusABC, b: can.BusABC, can_id: int = 0x123) -> None:
    a.send(can.Message(arbitration_id=can_id, data=b"\x01\x02", is_extended_id=False))
    m = b.recv(10)
    assert m is not None and (m.arbitration_id, bytes(m.data)) == (can_id, b"\x01\x02")


def test_sixty_two_silent_sockets_do_not_lock_a_new_client_out(socks) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)) as hub:
        silent = [_silent(hub, socks) for _ in range(62)]
        with _bus(hub) as a, _bus(hub) as b:
            _exchange(a, b)
        st = hub.stats()
        # the handshake queue holds max_pending: the older silent ones were pushed out, told why
        assert st.drops["pending_evicted"] >= 62 - hub.limits.max_pending
        assert st.peak_pending <= hub.limits.max_pending + 1
        silent[0].settimeout(5)
        first = RawClient.__new__(RawClient)
        first.sock, first.buf = silent[0], b""
        said = first.read_all_until_closed(5)
        assert said.startswith(b"< hi >< error ") and protocol.TRY_AGAIN.encode() in said


def test_a_connection_that_never_finishes_its_handshake_is_closed_at_the_deadline(socks) -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(handshake_timeout_s=0.3, rawmode_grace_s=0)) as hub:
        half = _silent(hub, socks)
        half.sendall(b"< open cdc0 >")  # opens a channel, never enters raw mode
        silent = _silent(hub, socks)
        for s in (half, silent):
            c = RawClient.__new__(RawClient)
            c.sock, c.buf = s, b""
            said = c.read_all_until_closed(10)  # the hub closes them: this returns
            assert said.endswith(b"< error no raw mode within 0.3 s: closing >")
        assert hub.stats().drops["handshake_timeout"] == 2
        with _bus(hub) as a, _bus(hub) as b:  # a raw-mode client is never timed out
            _exchange(a, b)


def test_token_clients_get_reserved_slots_when_the_hub_is_full(socks) -> None:
    limits = HubLimits(max_clients=3, max_pending=4, reserved_clients=2, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits, token=TOKEN) as hub:
        for _ in range(3):
            _idle_raw(hub, socks)       # every general slot held by an idle raw client
        for _ in range(10):
            _silent(hub, socks)         # and the handshake queue by silent ones
        with pytest.raises(can.CanInitializationError, match="hub full"):
            _bus(hub)
        with _bus(hub, token=TOKEN) as a, _bus(hub, token=TOKEN) as b:
            _exchange(a, b)
            _exchange(b, a, 0x321)
            # the reserved slots are taken too: a third token client is refused like anyone
            with pytest.raises(can.CanInitializationError, match="hub full"):
                _bus(hub, token=TOKEN)
        st = hub.stats()
        assert st.clients_reserved == 3 and st.drops["hub_full"] == 2


def test_a_token_file_works_and_a_wrong_token_is_refused_and_counted(tmp_path, socks) -> None:
    token_file = tmp_path / "hub.token"
    token_file.write_text(TOKEN + "\n")
    with Hub("127.0.0.1", 0, limits=HubLimits(max_clients=1, rawmode_grace_s=0), token=TOKEN) as hub:
        _idle_raw(hub, socks)
        with _bus(hub, token_file=str(token_file)) as a, _bus(hub, token=TOKEN) as b:
            _exchange(a, b)
        with pytest.raises(can.CanInitializationError, match="wrong token"):
            _bus(hub, token="f" * 32)
        st = hub.stats()
        assert st.auth_failed == 1 and st.drops["bad_token"] == 1 and st.clients_reserved == 2
    with pytest.raises(can.CanInitializationError, match="16 to 128 letters and digits"):
        SocketcandRawBus("cdc0", "127.0.0.1", 1, token="short")


def test_a_token_on_a_hub_without_one_is_a_clear_error() -> None:
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0)) as hub:
        with pytest.raises(can.CanInitializationError, match="no token"):
            _bus(hub, token=TOKEN)


def test_token_clients_join_during_a_connect_storm(socks) -> None:
    """Silent connections opened as fast as one thread can (bounded in count) push each other
    out of a small handshake queue; clients with the token still join, every time."""
    limits = HubLimits(max_pending=4, rawmode_grace_s=0)
    with Hub("127.0.0.1", 0, limits=limits, token=TOKEN) as hub:
        stop = threading.Event()
        opened = [0]

        def storm() -> None:
            live: list[socket.socket] = []
            try:
                while not stop.is_set() and opened[0] < 3000:
                    try:
                        live.append(socket.create_connection((hub.host, hub.port), timeout=5))
                        opened[0] += 1
                    except OSError:
                        continue
                    if len(live) > 200:  # keep the storm's own descriptors bounded
                        live.pop(0).close()
            finally:
                for s in live:
                    s.close()

        t = threading.Thread(target=storm, daemon=True)
        t.start()
        try:
            buses = []
            for _ in range(4):
                buses.append(_bus(hub, token=TOKEN))
            _exchange(buses[0], buses[3])
        finally:
            stop.set()
            t.join(30)
            for b in buses:
                b.shutdown()
        st = hub.stats()
        assert st.clients_reserved == 4
        assert opened[0] > limits.max_pending and st.drops["pending_evicted"] > 0, (opened[0], st.drops)


def test_the_hub_token_and_the_client_agree_on_the_words() -> None:
    assert wire.TRY_AGAIN == protocol.TRY_AGAIN.encode()
    assert wire.auth_command(TOKEN) == b"< auth " + TOKEN.encode() + b" >"
    with pytest.raises(HubConfigError, match="token"):
        Hub("127.0.0.1", 0, token="not a token!")


@pytest.mark.skipif(not hasattr(socket, "TCP_QUICKACK"), reason="TCP_QUICKACK is Linux's")
def test_quickack_is_kept_for_clients_that_may_run_nagle_not_for_token_clients(socks) -> None:
    """The hub sets TCP_QUICKACK after each read for a client that may not have disabled
    Nagle; a token client is dbc.link.bus's, which disables it (checked here), so the hub
    spares it that system call per read. Both still exchange frames."""
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0), token=TOKEN) as hub:
        plain = _idle_raw(hub, socks)
        with _bus(hub, token=TOKEN) as a, _bus(hub) as b:
            _exchange(a, b)
            _exchange(b, a)
            assert a._sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
            by_reserved = sorted((c.reserved, c.quickack) for c in hub._clients.values())
        assert plain.sock.fileno() >= 0
    assert by_reserved == [(False, True), (False, True), (True, False)]
