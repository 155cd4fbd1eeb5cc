"""The adapter path without hardware: python-can's real slcan interface on an emulated adapter.

The emulated slcan adapter (tools.adapters.slcan_pty) runs in a thread of the test on a
pseudo-terminal, its CAN side a client of an in-process SIL hub; the host side is
python-can's own ``slcan`` interface, and the project's block-reading ``cdcsil_slcan``, opened
through the project's bus options as a node opens it. Checked: the bit rate command the adapter received (the DBC's 500 kbit/s by
default: ``S6``), frames both ways, a wrong bit rate that hears nothing, a UART-limited
port that overruns, and unplug/replug recovered by the node's BusLink. Loopback only;
every wait is on an event with a deadline; everything started is stopped.
"""

from __future__ import annotations

import argparse

import can
import pytest

from dbc.link.bus import SocketcandRawBus
from dbc.link.link import BusLink
from dbc.link.options import add_bus_arguments, open_bus, reopener
from tools.adapters.slcan_pty import SlcanPty
from tools.hub.server import Hub
from waits import wait_until



def bus_args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    return p.parse_args(list(argv))


@pytest.fixture
def hub():
    with Hub("127.0.0.1", 0) as h:
        yield h


@pytest.fixture
def device(hub, tmp_path):
    dev = SlcanPty(lambda: SocketcandRawBus("cdc0", "127.0.0.1", hub.port), link_path=tmp_path / "ttyEMU0").start()
    yield dev
    dev.stop()


@pytest.fixture
def peer(hub):
    bus = SocketcandRawBus("cdc0", "127.0.0.1", hub.port)
    yield bus
    bus.shutdown()


#: python-can's own slcan (a byte per read) and the project's block-reading one, on one protocol
SLCAN_INTERFACES = ("slcan", "cdcsil_slcan")


@pytest.fixture(params=SLCAN_INTERFACES)
def interface(request) -> str:
    return request.param


def slcan_args(device, interface: str, *extra: str) -> argparse.Namespace:
    return bus_args("-i", interface, "-c", str(device.link_path), "--bus-kwargs", "sleep_after_open=0", *extra)


def test_python_can_slcan_gets_the_dbc_bitrate_and_frames_flow_both_ways(hub, device, peer, interface):
    host = open_bus(slcan_args(device, interface))  # no -b: the DBC's bit rate
    try:
        # the adapter takes the set-up commands in its own thread: wait for it to act on them
        wait_until(lambda: "S6" in device.device.commands and device.device.is_open, "the adapter to open at S6")
        assert hub.wait_for_clients(2)
        host.send(can.Message(arbitration_id=0x100, data=b"\x01\x02\x03", is_extended_id=False))
        got = peer.recv(10.0)
        assert got is not None and (got.arbitration_id, bytes(got.data)) == (0x100, b"\x01\x02\x03")
        peer.send(can.Message(arbitration_id=0x110, data=bytes(range(8)), is_extended_id=False))
        back = wait_until(lambda: host.recv(0.1), "the frame from the hub on the slcan port")
        assert (back.arbitration_id, bytes(back.data), back.is_extended_id) == (0x110, bytes(range(8)), False)
    finally:
        host.shutdown()
    assert device.stats()["to_wire"] == {"ECU_DamperCmd": 1}


def test_a_wrong_bitrate_hears_nothing(hub, device, peer, interface):
    host = open_bus(slcan_args(device, interface, "-b", "250000", "--force-bitrate"))
    try:
        wait_until(lambda: "S5" in device.device.commands and device.device.is_open, "the adapter to open at S5")
        assert hub.wait_for_clients(2)
        peer.send(can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False))
        wait_until(lambda: device.device.counters["bit_errors"] >= 1, "the adapter to meet the 500 kbit/s frame")
        assert host.recv(0.0) is None and device.device.counters["frames_to_host"] == 0
    finally:
        host.shutdown()


def test_a_uart_limited_port_overruns_what_it_cannot_carry(hub, tmp_path, peer, interface):
    dev = SlcanPty(lambda: SocketcandRawBus("cdc0", "127.0.0.1", hub.port), uart_baud=115_200,
                   rx_buffer_frames=32).start()
    host = open_bus(bus_args("-i", interface, "-c", dev.path, "--bus-kwargs", "sleep_after_open=0"))
    try:
        assert hub.wait_for_clients(2)
        n = 300  # 300 frames of 22 characters: ~0.6 s of a 115 200-baud line, sent at once
        peer.send_many([can.Message(arbitration_id=0x110, data=bytes([k % 256] * 8), is_extended_id=False)
                        for k in range(n)])
        received = []
        wait_until(lambda: dev.device.counters["frames_to_host"] == n, "every frame to reach the adapter")

        def drained() -> bool:
            m = host.recv(0.05)
            if m is not None:
                received.append(m)
            return not dev._has_output() and m is None

        wait_until(drained, "the adapter's buffer to drain to the host")
        overruns = dev.device.counters.get("overruns", 0)
        assert overruns > 0 and len(received) + overruns == n
    finally:
        host.shutdown()
        dev.stop()


def test_unplug_and_replug_is_recovered_by_the_nodes_link(hub, device, peer, interface):
    args = slcan_args(device, interface)
    events = []
    link = BusLink(open_bus(args), reopen=reopener(args), retry_s=0.2, on_event=events.append)
    try:
        assert hub.wait_for_clients(2)
        device.unplug()

        def lost() -> bool:
            link.recv(0.01)
            return link.lost

        wait_until(lost, "the node's link to see the adapter gone")
        device.replug()

        def back() -> bool:
            link.recv(0.01)
            return not link.lost

        wait_until(back, "the node's link to reopen the replugged adapter")
        assert [e["event"] for e in events] == ["bus_lost", "bus_back"]
        peer.send(can.Message(arbitration_id=0x111, data=bytes(8), is_extended_id=False))
        got = wait_until(lambda: link.recv(0.05), "a frame through the replugged adapter")
        assert got.arbitration_id == 0x111
        # a frame reached the host, so the adapter had taken its set-up commands before it
        assert device.plugs == 2 and device.device.commands.count("S6") == 2  # opened afresh
    finally:
        link.shutdown()
