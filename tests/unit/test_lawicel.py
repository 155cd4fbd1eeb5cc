"""The emulated slcan adapter's protocol (tools.adapters.lawicel), without a pty."""

from __future__ import annotations

from tools.adapters.lawicel import ERROR, FLAG_BUS_ERROR, OK, LawicelDevice, WireFrame


def opened(**kw) -> LawicelDevice:
    d = LawicelDevice(**kw)
    assert d.feed(b"C\rS6\rO\r") == (OK * 3, [])
    return d


def test_python_cans_open_sequence_sets_500k_and_opens():
    d = LawicelDevice()
    replies, frames = d.feed(b"C\rS6\rO\rO\r")  # python-can writes O twice: set_bitrate, then open()
    assert replies == OK + OK + OK + ERROR and frames == []
    assert d.bitrate_bps == 500_000 and d.is_open and d.commands == ["C", "S6", "O", "O"]


def test_btr_registers_at_8_mhz():
    d = LawicelDevice()
    assert d.feed(b"s001C\r")[0] == OK and d.bitrate_bps == 500_000


def test_no_bitrate_no_open_and_no_frames_while_closed():
    d = LawicelDevice()
    assert d.feed(b"O\r")[0] == ERROR and not d.is_open
    assert d.feed(b"t1000\r")[0] == ERROR
    assert d.receive(WireFrame(0x110, b"\x00" * 8)) is None and d.counters["dropped_closed"] == 1


def test_frames_both_ways():
    d = opened()
    replies, frames = d.feed(b"t1002ABCD\rT123456783010203\rr1232\r")
    assert replies == b"z\rZ\rz\r"
    assert frames == [WireFrame(0x100, b"\xab\xcd"), WireFrame(0x12345678, b"\x01\x02\x03", True),
                      WireFrame(0x123, b"", False, True, 2)]
    assert d.receive(WireFrame(0x110, bytes(range(8)))) == b"t11080001020304050607\r"
    assert d.receive(WireFrame(0x1ABCDE, b"\xff", True)) == b"T001ABCDE1FF\r"
    assert d.counters["frames_from_host"] == 3 and d.counters["frames_to_host"] == 2


def test_a_split_command_waits_for_its_cr():
    d = opened()
    assert d.feed(b"t10") == (b"", [])
    assert d.feed(b"01AA\r") == (b"z\r", [WireFrame(0x100, b"\xaa")])


def test_a_wrong_bitrate_carries_nothing_and_flags_a_bus_error():
    d = LawicelDevice()
    d.feed(b"S5\rO\r")  # 250 kbit/s on the 500 kbit/s wire
    replies, frames = d.feed(b"t1001AA\r")
    assert frames == [] and d.counters["bit_errors"] == 1
    assert d.receive(WireFrame(0x110, b"\x00")) is None and d.counters["bit_errors"] == 2
    assert d.feed(b"F\r")[0] == f"F{FLAG_BUS_ERROR:02X}\r".encode() and d.feed(b"F\r")[0] == b"F00\r"


def test_bad_commands_are_refused():
    d = opened()
    for bad in (b"t10021\r", b"t8001AA\r", b"t1009" + b"00" * 9 + b"\r", b"Q\r", b"S6\r", b"Z1\r", b"tXYZ0\r"):
        assert d.feed(bad)[0] == ERROR, bad
    d.feed(b"L\r")  # already open: refused
    assert d.is_open and not d.listen_only


def test_listen_only_does_not_transmit_and_timestamps():
    d = LawicelDevice()
    d.feed(b"S6\rZ1\rL\r")
    assert d.feed(b"t1001AA\r") == (ERROR, [])
    assert d.receive(WireFrame(0x110, b"\x01"), t_ms=61234) == b"t110101" + b"04D2" + b"\r"  # 1234 ms = 0x04D2


def test_version_serial_and_a_long_garbage_line():
    d = LawicelDevice()
    assert d.feed(b"V\rN\r")[0] == b"V1013\rNEMU1\r"
    d.feed(b"x" * 200 + b"\r")
    assert d.counters["garbage_bytes"] == 200 - 64


def test_a_power_cycle_forgets_the_bitrate():
    d = opened()
    d.reset()
    assert not d.is_open and d.bitrate_bps is None
