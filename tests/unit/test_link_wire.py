"""The socketcand raw-mode wire format, client side (dbc.link.wire), without sockets."""

from __future__ import annotations

import can
import pytest
from can.interfaces.socketcand.socketcand import convert_can_message_to_ascii_message

from dbc.link import wire
from tools.hub import protocol


def _msg(can_id: int, data: bytes, ext: bool = False, **kw) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=ext, **kw)


@pytest.mark.parametrize(("can_id", "data", "ext"), [
    (0x110, bytes(range(8)), False), (0x7FF, b"", False), (0x000, b"\x0a", False),
    (0x1ABCDEF0, b"\xff\x00", True), (0x0, b"\x01", True)])
def test_send_command_parses_as_python_cans_does(can_id: int, data: bytes, ext: bool) -> None:
    ours = wire.send_command(_msg(can_id, data, ext))
    theirs = convert_can_message_to_ascii_message(_msg(can_id, data, ext)).encode()
    # the hub's parser (socketcand's rules) reads both as the same frame
    parse = lambda cmd: protocol.parse_send(cmd[:-1].split())  # noqa: E731
    assert parse(ours) == parse(theirs)
    assert ours.startswith(b"< send ") and ours.endswith(b" >")


def test_send_command_refuses_what_raw_mode_cannot_carry() -> None:
    with pytest.raises(wire.WireError, match="classic data frames only"):
        wire.send_command(_msg(0x100, b"", is_remote_frame=True, dlc=2))
    with pytest.raises(wire.WireError, match="classic data frames only"):
        wire.send_command(_msg(0x100, bytes(12), is_fd=True))
    with pytest.raises(wire.WireError, match="exceeds 0x7FF"):
        wire.send_command(_msg(0x800, b"\x00"))
    with pytest.raises(wire.WireError, match="exceeds 0x1FFFFFFF"):
        wire.send_command(_msg(0x20000000, b"\x00", ext=True))
    assert isinstance(wire.WireError("x"), can.CanOperationError)


def test_an_error_frame_goes_out_as_a_data_frame_of_its_id() -> None:
    # as python-can's socketcand client does: the client side has no form for an error frame
    assert wire.send_command(can.Message(arbitration_id=0, is_extended_id=False, is_error_frame=True)) == \
        b"< send 000 0  >"


def test_parser_joins_elements_split_across_reads() -> None:
    p = wire.FrameParser("cdc0")
    stream = b"< frame 110 12.000500 0011223344556677 >< frame 1ABCDEF0 12.000501  >< frame 7FF 3.5 AB >"
    for i in range(0, len(stream), 7):
        p.feed(stream[i:i + 7])
    got = [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.timestamp, m.dlc, m.channel, m.is_rx)
           for m in p.messages]
    assert got == [(0x110, False, bytes.fromhex("0011223344556677"), 12.0005, 8, "cdc0", True),
                   (0x1ABCDEF0, True, b"", 12.000501, 0, "cdc0", True),
                   (0x7FF, False, b"\xab", 3.5, 1, "cdc0", True)]
    assert p.bad_elements == 0 and p.notices == []


def test_parser_counts_bad_elements_and_keeps_going() -> None:
    p = wire.FrameParser("cdc0")
    p.feed(b"garbage >< frame XYZ 1.0 00 >< frame 110 1.0 0 >< frame 110 x 00 >< frame 111 2.0 01 >")
    assert [m.arbitration_id for m in p.messages] == [0x111]
    assert p.bad_elements == 4 and len(p.notices) == 4


#: frame elements a hostile server may send that socketcand never writes: each is one bad element
MALFORMED_FRAMES = [
    b"< frame 100 1.000000 " + b"AA" * 9 + b" >",          # 9 data bytes on classic CAN
    b"< frame 100 1.000000 " + b"AB" * 3000 + b" >",       # a 6 kB payload, complete
    b"< frame 800 1.000000 00 >",                           # standard ID above 7FF
    b"< frame FFF 1.000000 00 >",
    b"< frame 20000000 1.000000 00 >",                      # extended ID above 1FFFFFFF
    b"< frame 1234 1.000000 00 >",                          # neither 3 nor 8 digits
    b"< frame " + b"F" * 40 + b" 1.000000 00 >",
    b"< frame 0x1 1.000000 00 >", b"< frame -12 1.000000 00 >", b"< frame 1_0 1.000000 00 >",
    b"< frame 100 nan 00 >", b"< frame 100 inf 00 >", b"< frame 100 1e999 00 >",
    b"< frame 100 -1.000000 00 >", b"< frame 100 1_000.0 00 >", b"< frame 100 " + b"9" * 400 + b" 00 >",
    b"< frame 100 1.000000 0 >", b"< frame 100 1.000000 zz >",   # odd, not hex
    b"< frame 100 1.000000 00 11 >", b"< frame >", b"< frame 100 >",
    b">", b"  >", b"text outside >",
]


@pytest.mark.parametrize("bad", MALFORMED_FRAMES, ids=lambda b: b[:30].decode("ascii", "replace"))
def test_a_malformed_frame_is_counted_and_skipped(bad: bytes) -> None:
    p = wire.FrameParser("cdc0")
    p.feed(b"< frame 110 1.000000 01 >" + bad + b"< frame 111 2.000000 02 >")
    assert [(m.arbitration_id, bytes(m.data)) for m in p.messages] == [(0x110, b"\x01"), (0x111, b"\x02")]
    assert p.bad_elements == 1 and p.buffered() == 0


def test_an_element_the_server_never_closed_does_not_swallow_the_next_frame() -> None:
    p = wire.FrameParser("cdc0")
    p.feed(b"< frame 110 1.0 01 < frame 111 2.000000 02 >")
    assert [m.arbitration_id for m in p.messages] == [0x111] and p.bad_elements == 1


def test_an_oversized_element_split_over_reads_counts_once_and_the_buffer_stays_bounded() -> None:
    p = wire.FrameParser("cdc0")
    p.feed(b"< frame 100 1.000000 ")
    for _ in range(100):  # 6.4 MB without '>'
        p.feed(b"A" * 65536)
        assert p.buffered() <= wire.MAX_ELEMENT_BYTES
    p.feed(b"AA >< frame 111 2.000000 02 >")
    assert [m.arbitration_id for m in p.messages] == [0x111] and p.bad_elements == 1


def test_notices_are_bounded_between_reports() -> None:
    p = wire.FrameParser("cdc0")
    p.feed(b"< echo >" * 1000 + b">" * 1000)
    assert len(p.notices) == wire.MAX_NOTICES and p.bad_elements == 1000


def test_parser_tells_error_frames_from_error_texts() -> None:
    p = wire.FrameParser("cdc0")
    p.feed(b"< error 20000004 7.250000 >< error bad DLC b'9' (classic CAN: 0..8) >< echo >")
    (m,) = p.messages
    assert m.is_error_frame and m.arbitration_id == 0x4 and m.timestamp == 7.25
    assert p.notices == [b"< error bad DLC b'9' (classic CAN: 0..8) >", b"< echo >"]
    assert p.bad_elements == 0


def test_parser_drops_an_endless_element() -> None:
    p = wire.FrameParser("cdc0")
    p.feed(b"< frame " + b"0" * (wire.MAX_ELEMENT_BYTES + 1))
    assert p.bad_elements == 1
    p.feed(b"< frame 110 1.0 01 >")
    assert [bytes(m.data) for m in p.messages] == [b"\x01"]


def test_handshake_elements_then_frames_behind_them() -> None:
    p = wire.FrameParser("cdc0")
    p.buffer(b"< hi >< ok")
    assert p.next_element() == b"< hi >" and p.next_element() is None
    p.buffer(b" >< frame 123 1.500000 AB >")
    assert p.next_element() == b"< ok >"
    p.take_buffered()
    assert [(m.arbitration_id, m.timestamp) for m in p.messages] == [(0x123, 1.5)]


def test_open_command_checks_the_channel() -> None:
    assert wire.open_command("cdc0") == b"< open cdc0 >"
    with pytest.raises(ValueError, match="channel"):
        wire.open_command("a b")
