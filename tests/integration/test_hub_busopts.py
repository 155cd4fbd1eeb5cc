"""python-can's bus options everywhere, with the SIL hub as the default bus (dbc.link.options)."""

from __future__ import annotations

import argparse
import logging
import os
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from dbc.link import options as busopts
from dbc.link.bus import SocketcandRawBus
from dbc.link.errors import BusOpenError, OptionError
from tools.hub import Hub

HAVE_VCAN = os.path.exists("/sys/class/net/vcan0")


@pytest.fixture(autouse=True)
def no_user_can_config(monkeypatch: pytest.MonkeyPatch) -> None:
    """A developer's ~/.canrc or CAN_* variables must not leak into these tests."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    monkeypatch.setattr(can, "rc", {})


@pytest.fixture
def hub(monkeypatch: pytest.MonkeyPatch) -> Iterator[Hub]:
    with Hub("127.0.0.1", 0) as h:
        monkeypatch.setattr(busopts, "DEFAULT_HUB_PORT", h.port)  # "the default hub", ephemeral
        yield h


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    busopts.add_bus_arguments(p)
    return p.parse_args(list(argv))


def _exchange(a: can.BusABC, b: can.BusABC) -> None:
    a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
    m = b.recv(2)
    assert m is not None and m.arbitration_id == 0x123 and bytes(m.data) == b"\x01\x02"


def test_the_standard_python_can_options_are_there() -> None:
    a = _args("-i", "virtual", "-c", "x", "-b", "500000", "--bus-kwargs", "preserve_timestamps=True")
    assert (a.interface, a.channel, a.bitrate, a.bus_kwargs) == ("virtual", "x", 500000,
                                                                 {"preserve_timestamps": True})
    assert busopts.given_bus_options(_args()) == {}


@pytest.mark.parametrize(("argv", "env", "own"), [
    ((), {}, True),
    (("-c", "cdc1"), {}, True),            # a channel alone: still the hub, on that channel
    (("-i", "virtual"), {}, False),
    (("--hub", "127.0.0.1:29999"), {}, False),
    ((), {"CAN_INTERFACE": "virtual"}, False),
    ((), {"CAN_CONFIG": '{"interface": "virtual"}'}, False),
])
def test_needs_own_hub(monkeypatch: pytest.MonkeyPatch, argv: tuple[str, ...], env: dict[str, str],
                       own: bool) -> None:
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert busopts.needs_own_hub(_args(*argv)) is own


def test_needs_own_hub_reads_config_files(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    conf = tmp_path / "can.conf"
    conf.write_text("[default]\ninterface = virtual\nchannel = fromfile\n")
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(conf)])
    assert busopts.needs_own_hub(_args()) is False
    with busopts.open_bus(_args()) as a, busopts.open_bus(_args()) as b:
        assert type(a).__name__ == "VirtualBus" and a.channel_info.endswith("fromfile")
        _exchange(a, b)


def test_no_options_join_the_default_hub(hub: Hub) -> None:
    with busopts.open_bus(_args()) as a, busopts.open_bus(_args()) as b:
        assert hub.wait_for_clients(2, channel=busopts.DEFAULT_CHANNEL)
        assert isinstance(a, SocketcandRawBus)
        assert f":{hub.port}" in a.channel_info and "cdc0" in a.channel_info
        _exchange(a, b)
    assert logging.getLogger("can.interfaces.socketcand.socketcand").level == logging.ERROR


def test_channel_option_selects_the_hub_channel(hub: Hub) -> None:
    with busopts.open_bus(_args("-c", "cdc7")) as a, busopts.open_bus(_args("-c", "cdc7")) as b, \
            busopts.open_bus(_args()) as other:
        assert hub.wait_for_clients(2, channel="cdc7") and hub.wait_for_clients(1, channel="cdc0")
        _exchange(a, b)
        assert other.recv(0.1) is None


def test_hub_option(hub: Hub) -> None:
    arg = f"127.0.0.1:{hub.port}"
    with busopts.open_bus(_args("--hub", arg)) as a, busopts.open_bus(_args("--hub", arg)) as b:
        assert isinstance(a, SocketcandRawBus)
        _exchange(b, a)


def test_hub_option_with_python_cans_socketcand_client(hub: Hub) -> None:
    arg = f"127.0.0.1:{hub.port}"
    with busopts.open_bus(_args("--hub", arg, "-i", "socketcand")) as a, \
            busopts.open_bus(_args("--hub", arg, "-i", "cdcsil")) as b:
        assert type(a).__name__ == "SocketCanDaemonBus" and isinstance(b, SocketcandRawBus)
        _exchange(b, a)
        _exchange(a, b)


def test_interface_cdcsil_gets_the_hub_defaults(hub: Hub) -> None:
    with busopts.open_bus(_args("-i", "cdcsil")) as a, busopts.open_bus(_args("-i", "cdcsil", "-c", "cdc0")) as b:
        assert isinstance(a, SocketcandRawBus) and a.channel == "cdc0"
        _exchange(a, b)


def test_interface_socketcand_reaches_a_socketcand_server_unchanged(hub: Hub) -> None:
    # a real socketcand daemon gets exactly this: python-can's interface, host/port kwargs
    argv = ("-i", "socketcand", "-c", "cdc0", "--bus-kwargs", "host=127.0.0.1", f"port={hub.port}")
    with busopts.open_bus(_args(*argv)) as a, busopts.open_bus(_args("-i", "socketcand")) as b:
        assert type(a).__name__ == "SocketCanDaemonBus"
        _exchange(a, b)  # b got host/port from the hub defaults


def test_interface_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "envchan")
    with busopts.open_bus(_args()) as a, busopts.open_bus(_args()) as b:
        assert type(a).__name__ == "VirtualBus" and a.channel_info.endswith("envchan")
        _exchange(a, b)


def test_command_line_beats_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcand")
    with busopts.open_bus(_args("-i", "virtual", "-c", "cli")) as a:
        assert a.channel_info.endswith("cli")


def test_contradictions_and_bad_values_are_usage_errors(hub: Hub) -> None:
    with pytest.raises(OptionError, match="contradict"):
        busopts.open_bus(_args("--hub", f"127.0.0.1:{hub.port}", "-i", "virtual"))
    with pytest.raises(OptionError, match="classic CAN"):
        busopts.open_bus(_args("--fd"))
    with pytest.raises(SystemExit):
        _args("--hub", "localhost")
    with pytest.raises(SystemExit):
        _args("--hub", "127.0.0.1:99999")


def test_missing_hub_is_a_one_line_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import socket

    with socket.socket() as s:  # a port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(busopts, "HUB_CONNECT_TIMEOUT_S", 0.2)
    with pytest.raises(BusOpenError, match=f"no SIL hub at 127.0.0.1:{port} \\(Connection refused\\)"):
        busopts.open_bus(_args("--hub", f"127.0.0.1:{port}"))


def test_python_can_failure_becomes_a_bus_open_error() -> None:
    # without AF_CAN (containers) the one line names what is missing instead
    with pytest.raises(BusOpenError, match="cannot open the CAN bus|needs Linux SocketCAN"):
        busopts.open_bus(_args("-i", "socketcan", "-c", "nosuchcan9"))


@pytest.mark.vcan
@pytest.mark.skipif(not HAVE_VCAN, reason="no vcan0 (modprobe vcan; ip link add vcan0 type vcan; ip link set up vcan0)")
def test_socketcan_vcan0() -> None:
    with busopts.open_bus(_args("-i", "socketcan", "-c", "vcan0")) as a, \
            busopts.open_bus(_args("-i", "socketcan", "-c", "vcan0")) as b:
        assert type(a).__name__ == "SocketcanBus"
        _exchange(a, b)
