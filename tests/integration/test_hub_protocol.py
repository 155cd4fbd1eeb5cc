"""The SIL hub speaks socketcand raw mode as python-can 4.6's client and socketcand define it.

In-process hub on an ephemeral 127.0.0.1 port; raw sockets send exactly the bytes a test
means, python-can's own client checks that what the hub writes parses.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Iterator

import can
import pytest
from can.interfaces.socketcand.socketcand import (
    convert_ascii_message_to_can_message,
    convert_can_message_to_ascii_message,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.hub import Hub, HubLimits, protocol
from tools.hub.rawclient import RawClient
from waits import wait_until

logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)

FRAME_RE = re.compile(rb"^< frame ([0-9A-F]{3}|[0-9A-F]{8}) (\d+)\.(\d{6}) ((?:[0-9A-F]{2})*) >$")


@pytest.fixture
def hub() -> Iterator[Hub]:
    with Hub("127.0.0.1", 0, limits=HubLimits(rawmode_grace_s=0.0)) as h:
        yield h


@pytest.fixture
def clients(hub: Hub) -> Iterator[list[RawClient]]:
    made: list[RawClient] = []
    yield made
    for c in made:
        c.close()


def _raw(hub: Hub, clients: list[RawClient], channel: str = "cdc0", n_raw: int | None = None) -> RawClient:
    c = RawClient(hub.host, hub.port).handshake(channel)
    clients.append(c)
    want = n_raw if n_raw is not None else sum(1 for _ in clients)
    assert hub.wait_for_clients(want, timeout_s=5)
    return c


def test_greeting_open_rawmode_are_exact_elements(hub: Hub, clients: list[RawClient]) -> None:
    c = RawClient(hub.host, hub.port)
    clients.append(c)
    assert c.read_element(2) == b"< hi >"
    c.send(b"< open cdc0 >")
    assert c.read_element(2) == b"< ok >"
    c.send(b"< rawmode >")
    assert c.read_element(2) == b"< ok >"
    c.send(b"< echo >")
    assert c.read_element(2) == b"< echo >"
    assert c.buf == b""


@pytest.mark.parametrize(("send", "frame_id", "hex_data"), [
    (b"< send 110 8 1 2 ff 0 a B 7f 80 >", b"110", b"0102FF000A0B7F80"),
    (b"< send 7ff 0 >", b"7FF", b""),
    (b"< send 1 1 0 >", b"001", b"00"),
    (b"< send 1234abcd 3 de ad 01 >", b"1234ABCD", b"DEAD01"),
    (b"< send 00000005 0 >", b"00000005", b""),
])
def test_send_becomes_frame_line(hub: Hub, clients: list[RawClient], send: bytes, frame_id: bytes,
                                 hex_data: bytes) -> None:
    tx, rx = _raw(hub, clients), _raw(hub, clients)
    t0 = time.time()
    tx.send(send)
    line = rx.read_element(2)
    t1 = time.time()
    m = FRAME_RE.match(line)
    assert m, line
    assert m.group(1) == frame_id and m.group(4) == hex_data
    stamp = float(m.group(2) + b"." + m.group(3))
    assert t0 - 0.01 <= stamp <= t1 + 0.01
    if not hex_data:
        assert line.endswith(b"  >")  # python-can needs the empty data field
    msg = convert_ascii_message_to_can_message(line.decode())
    assert msg.arbitration_id == int(frame_id, 16)
    assert msg.is_extended_id == (len(frame_id) == 8)
    assert bytes(msg.data) == bytes.fromhex(hex_data.decode())


def test_no_echo_to_sender_and_fan_out_in_order(hub: Hub, clients: list[RawClient]) -> None:
    a, b, c = _raw(hub, clients), _raw(hub, clients), _raw(hub, clients)
    for i in range(50):
        (a if i % 2 == 0 else b).send_frame(0x100 + (i % 2), bytes([i]))
        # a and b alternate; wait for c to see each so the hub's total order is the send order
        assert c.read_element(2).split()[4] == b"%02X" % i
    got_b = [b.read_element(2) for _ in range(25)]
    got_a = [a.read_element(2) for _ in range(25)]
    assert [int(x.split()[4], 16) for x in got_b] == list(range(0, 50, 2))
    assert [int(x.split()[4], 16) for x in got_a] == list(range(1, 50, 2))
    with pytest.raises(TimeoutError):
        a.read_element(0.1)
    assert hub.stats().frames_in == 50
    assert hub.stats().frames_out == 100


def test_channels_are_separate(hub: Hub, clients: list[RawClient]) -> None:
    a0 = _raw(hub, clients, "cdc0", 1)
    b0 = _raw(hub, clients, "cdc0", 2)
    a1 = _raw(hub, clients, "other", 3)
    b1 = _raw(hub, clients, "other", 4)
    a0.send_frame(0x10, b"\x00")
    a1.send_frame(0x11, b"\x01")
    assert b0.read_element(2).split()[2] == b"010"
    assert b1.read_element(2).split()[2] == b"011"
    for c in (a0, a1, b0, b1):
        with pytest.raises(TimeoutError):
            c.read_element(0.05)


def test_half_commands_split_across_writes_are_buffered(hub: Hub, clients: list[RawClient]) -> None:
    tx, rx = _raw(hub, clients), _raw(hub, clients)
    wire = b"< send 123 4 de ad be ef >< send 124 0 >"
    for i in range(len(wire)):
        n_in = hub.stats().bytes_in
        tx.send(wire[i:i + 1])
        # the hub has read this byte before the next is sent: every write is a read of its own
        wait_until(lambda: hub.stats().bytes_in > n_in, f"the hub to read byte {i} of {wire!r}")
    lines = rx.read_elements(2, 3)
    assert [ln.split()[2] for ln in lines] == [b"123", b"124"]
    assert lines[0].split()[4] == b"DEADBEEF"
    assert hub.stats().bad_commands == 0


def test_disconnect_mid_frame_is_counted_and_harms_nobody(hub: Hub, clients: list[RawClient]) -> None:
    tx, rx = _raw(hub, clients), _raw(hub, clients)
    quitter = _raw(hub, clients)
    half = b"< send 123 8 01 02 03"
    n_in = hub.stats().bytes_in
    quitter.send(half)
    wait_until(lambda: hub.stats().bytes_in >= n_in + len(half), "the hub to read the half frame")
    quitter.close()
    wait_until(lambda: hub.stats().incomplete_at_close >= 1, "the hub to count the close mid-frame")
    assert hub.stats().incomplete_at_close == 1
    tx.send_frame(0x55, b"\x01")
    assert rx.read_element(2).split()[2] == b"055"
    assert hub.stats().frames_in == 1  # the half frame was never forwarded


def test_commands_before_rawmode(hub: Hub, clients: list[RawClient]) -> None:
    c = RawClient(hub.host, hub.port)
    clients.append(c)
    assert c.read_element(2) == b"< hi >"
    c.send(b"< rawmode >")
    assert c.read_element(2).startswith(b"< error open a channel first")
    c.send(b"< send 123 0 >")
    assert c.read_element(2).startswith(b"< error not in raw mode")
    c.send(b"< open bad/name >")
    assert c.read_element(2).startswith(b"< error could not open bus")
    c.send(b"< open cdc0 >< bcmmode >< rawmode >")
    assert c.read_elements(3, 2) == [b"< ok >", b"< error bcmmode is not supported by the SIL hub "
                                     b"(raw mode only) >", b"< ok >"]
    assert hub.stats().bad_commands == 4


@pytest.mark.parametrize("bad", [
    b"< send 123 9 1 2 3 4 5 6 7 8 9 >",    # DLC above 8
    b"< send 123 2 1 >",                    # fewer bytes than the DLC
    b"< send 800 0 >",                      # 11-bit ID out of range
    b"< send 3FFFFFFF 0 >",                 # 29-bit ID out of range
    b"< send 12345 0 >",                    # neither 3 nor 8 digits
    b"< send 12x 0 >",                      # not hex
    b"< send 123 1 100 >",                  # byte too wide
    b"< send 123 1 -1 >",
    b"< fdsend 123 0 0 >",
    b"< frobnicate >",
    b"hello >",
])
def test_bad_command_gets_an_error_and_is_not_forwarded(hub: Hub, clients: list[RawClient], bad: bytes) -> None:
    tx, rx = _raw(hub, clients), _raw(hub, clients)
    tx.send(bad)
    assert tx.read_element(2).startswith(b"< error ")
    tx.send_frame(0x42, b"")
    assert rx.read_element(2).split()[2] == b"042"  # the good frame after it still flows
    assert hub.stats().bad_commands == 1
    assert hub.stats().frames_in == 1


def test_python_can_clients_exchange_frames() -> None:
    with Hub("127.0.0.1", 0) as hub, \
            can.Bus(interface="socketcand", host=hub.host, port=hub.port, channel="cdc0") as a, \
            can.Bus(interface="socketcand", host=hub.host, port=hub.port, channel="cdc0") as b:
        assert hub.wait_for_clients(2)
        sent = [can.Message(arbitration_id=0x110, data=bytes(range(8)), is_extended_id=False),
                can.Message(arbitration_id=0x120, data=b"", is_extended_id=False),
                can.Message(arbitration_id=0x1ABCDEF0, data=b"\x01\x02", is_extended_id=True)]
        for m in sent:
            a.send(m)
        got = [b.recv(2) for _ in sent]
        assert a.recv(0.1) is None  # no echo
        for s, g in zip(sent, got):
            assert g is not None
            assert (g.arbitration_id, g.is_extended_id, bytes(g.data), g.dlc) == \
                (s.arbitration_id, s.is_extended_id, bytes(s.data), s.dlc)
        assert got[0].timestamp <= got[1].timestamp <= got[2].timestamp
        assert abs(got[0].timestamp - time.time()) < 5


@settings(max_examples=300, deadline=None)
@given(extended=st.booleans(), ident=st.integers(0, protocol.MAX_EXT_ID),
       data=st.binary(max_size=8), upper=st.booleans(), t_us=st.integers(0, 2**41))
def test_parse_and_format_round_trip_through_python_can(extended: bool, ident: int, data: bytes,
                                                       upper: bool, t_us: int) -> None:
    ident = ident if extended else ident & protocol.MAX_STD_ID
    msg = can.Message(arbitration_id=ident, data=data, is_extended_id=extended)
    tokens = convert_can_message_to_ascii_message(msg).encode()[:-1].split()
    if upper:
        tokens = tokens[:2] + [t.upper() for t in tokens[2:]]
    frame_id, hex_data = protocol.parse_send(tokens)
    line = protocol.frame_line(frame_id, protocol.timestamp_text(t_us), hex_data)
    back = convert_ascii_message_to_can_message(line.decode())
    assert (back.arbitration_id, back.is_extended_id, bytes(back.data)) == (ident, extended, data)
    assert round(back.timestamp * 1e6) == pytest.approx(t_us, abs=1)


def _random_send(rng) -> bytes:
    """A send command that is well formed most of the time and subtly wrong otherwise."""
    good = [f"{rng.randrange(0x800):x}", f"{rng.randrange(0x800):03X}", f"{rng.randrange(1 << 29):08x}"]
    ident = rng.choice(good * 6 + ["800", "1FFFFFFFF", "0x1", "g1", "12345"])
    n = rng.randrange(9)
    dlc = rng.choice([str(n)] * 8 + ["9", "a", str((n + 1) % 9)])
    data = [rng.choice([f"{b:x}", f"{b:02X}", f"{b:X}"]) for b in rng.randbytes(n)]
    if rng.random() < 0.05:
        data.append(rng.choice(["zz", "100", "-1"]))
    return f"< send {ident} {dlc} {' '.join(data)} >".replace("  ", " ").encode()


def test_hub_fast_path_agrees_with_parse_send(hub: Hub, clients: list[RawClient]) -> None:
    """The hub's inlined hot path and the reference parser accept and spell the same frames."""
    import random

    rng = random.Random(11)
    cmds = [_random_send(rng) for _ in range(400)]
    expected: list[bytes] = []
    n_bad = 0
    for cmd in cmds:
        try:
            frame_id, hex_data = protocol.parse_send(cmd[:-1].split())
            expected.append(frame_id + b" " + hex_data)
        except protocol.ProtocolError:
            n_bad += 1
    assert 20 < n_bad < 200 and len(expected) > 200  # the generator exercises both sides
    limits = HubLimits(rawmode_grace_s=0.0, max_bad_commands=10_000)
    with Hub("127.0.0.1", 0, limits=limits) as h:
        tx = RawClient(h.host, h.port).handshake()
        rx = RawClient(h.host, h.port).handshake()
        clients += [tx, rx]
        assert h.wait_for_clients(2)
        tx.send(b"".join(cmds))
        got = [ln.split() for ln in rx.read_elements(len(expected), 5)]
        assert [g[2] + b" " + (g[4] if len(g) == 6 else b"") for g in got] == expected
        errors = tx.read_elements(n_bad, 5)
        assert all(e.startswith(b"< error ") for e in errors)
        assert h.stats().bad_commands == n_bad
