"""Bus options: the CAN matrix's bit rate is the default of adapters and a different one is refused."""

from __future__ import annotations

import argparse

import pytest

import dbc
from dbc.link import options
from dbc.link.errors import OptionError


def parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    options.add_bus_arguments(p)
    return p.parse_args(list(argv))


@pytest.fixture
def no_can_config(monkeypatch):
    """No python-can config or CAN_* variable of the machine leaks into these tests."""
    import can
    import can.util

    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "load_file_config", lambda *a, **k: {})
    monkeypatch.setattr(can.util, "load_environment_config", lambda *a, **k: {})


@pytest.fixture
def opened(monkeypatch, no_can_config):
    """What open_bus hands to python-can for a non-hub interface (nothing is opened)."""
    seen = {}

    def fake(ns, **kwargs):
        seen.update(kwargs, interface=ns.interface, given_bitrate=getattr(ns, "bitrate", None))
        return "bus"

    monkeypatch.setattr("can.cli.create_bus_from_namespace", fake)
    return seen


@pytest.mark.parametrize("interface", ["slcan", "pcan", "kvaser", "vector", "gs_usb", "ixxat"])
def test_an_adapter_without_b_gets_the_dbc_bitrate(opened, interface):
    assert options.open_bus(parse("-i", interface, "-c", "x")) == "bus"
    assert opened["bitrate"] == dbc.BITRATE_BPS == 500_000


@pytest.mark.parametrize("interface", ["socketcan", "virtual", "udp_multicast"])
def test_buses_whose_bitrate_is_not_ours_get_none(opened, interface):
    options.open_bus(parse("-i", interface, "-c", "x"))
    assert "bitrate" not in opened


def test_the_right_b_is_passed_as_given(opened):
    options.open_bus(parse("-i", "pcan", "-b", "500000"))
    assert opened["given_bitrate"] == 500_000 and "bitrate" not in opened  # python-can takes -b itself


@pytest.mark.parametrize("argv", [("-i", "slcan", "-b", "250000"), ("-i", "pcan", "--bus-kwargs", "bitrate=125000"),
                                  ("--hub", "127.0.0.1:9", "-b", "1000000"), ("-i", "socketcan", "-b", "250000")])
def test_a_bitrate_that_differs_from_the_dbc_is_refused(no_can_config, argv):
    with pytest.raises(OptionError, match=r"differs from the CAN matrix's 500000 bit/s.*--force-bitrate"):
        options.open_bus(parse(*argv))


def test_force_bitrate_lets_a_different_one_through(opened):
    options.open_bus(parse("-i", "slcan", "-b", "250000", "--force-bitrate"))
    assert opened["given_bitrate"] == 250_000


def test_a_config_file_bitrate_is_checked_and_never_overridden(monkeypatch, opened):
    import can.util

    monkeypatch.setattr(can.util, "load_file_config", lambda *a, **k: {"bitrate": "500000"})
    options.open_bus(parse("-i", "kvaser"))
    assert "bitrate" not in opened  # the config's own value reaches python-can unchanged
    monkeypatch.setattr(can.util, "load_file_config", lambda *a, **k: {"bitrate": "250000"})
    with pytest.raises(OptionError, match="the python-can config 250000 differs"):
        options.open_bus(parse("-i", "kvaser"))


# -- a missing driver: one line naming it ---------------------------------------------------
def test_missing_driver_names_what_to_install():
    import errno

    import can

    from dbc.link.drivers import missing_driver

    line = missing_driver("kvaser", NameError("name 'canGetNumberOfChannels' is not defined"))
    assert line.startswith("-i kvaser needs Kvaser's CANlib") and "NameError" in line and "\n" not in line
    assert "PCAN-Basic" in missing_driver("pcan", OSError("pcanbasic library not found."))
    assert "pyserial" in missing_driver("slcan", can.CanInterfaceNotImplementedError("The serial module is not installed"))
    assert "AF_CAN" in missing_driver("socketcan", OSError(errno.EAFNOSUPPORT, "Address family not supported"))
    assert "its driver" in missing_driver("some_plugin", ImportError("No module named 'vendorlib'"))
    # a driver that is there but fails for another reason is not a missing driver
    assert missing_driver("socketcan", OSError(errno.ENODEV, "No such device")) is None
    assert missing_driver("pcan", can.CanInitializationError("channel PCAN_USBBUS1 not available")) is None


def test_kvaser_without_canlib_is_one_line_not_a_name_error(capsys, no_can_config):
    import can.interfaces.kvaser.canlib as canlib

    from tools import cli

    if hasattr(canlib, "canGetNumberOfChannels"):
        pytest.skip("Kvaser's CANlib is installed here")
    assert cli.main(["ecu", "-i", "kvaser", "-c", "0", "--max-cycles", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cdc-sil ecu: error: -i kvaser needs Kvaser's CANlib"), err


def test_quiet_driver_warnings_holds_records_back_and_replays_them_on_success(caplog):
    import logging

    from dbc.link.drivers import quiet_driver_warnings

    with caplog.at_level(logging.WARNING):
        with pytest.raises(RuntimeError):
            with quiet_driver_warnings():
                logging.getLogger("can.vendor").warning("library unavailable")
                raise RuntimeError("open failed")
        assert "library unavailable" not in caplog.text  # the one-line error replaces it
        with quiet_driver_warnings() as held:
            logging.getLogger("can.vendor").warning("uptime not available")
            assert len(held) == 1
        assert "uptime not available" in caplog.text
