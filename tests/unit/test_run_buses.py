"""cdc-sil run's buses per process: single-owner adapters refused, a way between hub and adapter."""

from __future__ import annotations

import argparse

import pytest

from tools import cli
from tools.commands import run as run_cmd
from tools.errors import UsageError
from tools.sil.buses import plan_buses


@pytest.fixture(autouse=True)
def no_can_config(monkeypatch):
    import can
    import can.util

    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "load_file_config", lambda *a, **k: {})
    monkeypatch.setattr(can.util, "load_environment_config", lambda *a, **k: {})


def plan(*argv: str):
    p = argparse.ArgumentParser()
    run_cmd.add_arguments(p)
    args = p.parse_args(cli.join_option_strings(list(argv)))
    from dbc.link.options import needs_own_hub

    return plan_buses(args, None if needs_own_hub(args) else run_cmd.bus_argv(args))


def test_option_strings_are_joined_to_their_flag():
    assert cli.join_option_strings(["run", "--ecu-bus", "-i slcan -c /dev/x", "--seed", "1"]) == \
        ["run", "--ecu-bus=-i slcan -c /dev/x", "--seed", "1"]
    assert cli.join_option_strings(["--", "--ecu-bus", "x"]) == ["--", "--ecu-bus", "x"]


def test_by_default_every_process_is_on_the_runs_hub():
    p = plan()
    assert p.own_hub and p.nodes == {"plant": None, "ecu": None, "logger": None} and p.bridge is None
    assert p.bus_of("ecu", ["--hub", "127.0.0.1:5"]) == ["--hub", "127.0.0.1:5"]


@pytest.mark.parametrize("argv", [("-i", "slcan", "-c", "/dev/ttyACM0"),
                                  ("-i", "pcan", "-c", "PCAN_USBBUS1"),
                                  ("--ecu-bus", "-i slcan -c /dev/x", "--plant-bus", "-i slcan -c /dev/x",
                                   "--bridge-bus", "-i pcan")])
def test_a_single_owner_adapter_in_two_processes_is_refused(argv):
    with pytest.raises(UsageError, match="only one process can own"):
        plan(*argv)


def test_shared_interfaces_and_the_override():
    assert plan("-i", "socketcan", "-c", "vcan0").common == ["-i", "socketcan", "-c", "vcan0"]
    assert plan("-i", "kvaser", "-c", "0", "--shared-adapter").nodes["ecu"] is None


def test_an_adapter_off_the_runs_own_hub_needs_a_bridge_or_the_emulator():
    with pytest.raises(UsageError, match="nothing to carry frames between them: add --bridge-bus"):
        plan("--ecu-bus", "-i slcan -c /dev/ttyACM0")
    p = plan("--ecu-bus", "-i slcan -c /dev/ttyACM0", "--bridge-bus", "-i slcan -c /dev/ttyACM1")
    assert p.nodes["ecu"] == ["-i", "slcan", "-c", "/dev/ttyACM0"]
    assert p.bridge == ["-i", "slcan", "-c", "/dev/ttyACM1"]
    # on the user's own hub they may bridge it themselves (an emulator of their own)
    assert plan("--hub", "127.0.0.1:9", "--ecu-bus", "-i slcan -c /dev/x").nodes["ecu"][:2] == ["-i", "slcan"]
    assert plan("--ecu-slcan-emulator", "--slcan-uart-baud", "115200").uart_baud == 115_200


@pytest.mark.parametrize("argv, match", [
    (("--ecu-bus", "-i slcan -c /dev/x -b 250000", "--bridge-bus", "-i pcan"), "differs from the CAN matrix"),
    (("--ecu-bus", "-i virtual"), "in-process bus"),
    (("--ecu-bus", "--bogus"), "--ecu-bus: unrecognized arguments: --bogus"),
    (("--ecu-bus", "-i slcan 'unbalanced"), "--ecu-bus: No closing quotation"),
    (("--slcan-uart-baud", "9600"), "needs --ecu-slcan-emulator"),
    (("--ecu-slcan-emulator", "--ecu-bus", "-i pcan"), "contradict"),
])
def test_bad_bus_options_are_one_line(argv, match):
    from dbc.link.errors import OptionError

    with pytest.raises((UsageError, OptionError), match=match):
        plan(*argv)


def test_the_run_refuses_before_any_process_or_file(tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["run", "-i", "slcan", "-c", "/dev/ttyACM0", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "only one process can own" in err[0] and not out.exists()
