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
