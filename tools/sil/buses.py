"""Which bus each process of a ``cdc-sil run`` is on, checked before any process starts.

By default every process (plant, ECU, logger) is on the run's bus: its own SIL hub, or the
bus options given (``-i socketcan -c vcan0``, ``--hub HOST:PORT``). ``--plant-bus``,
``--ecu-bus`` and ``--logger-bus`` give one process bus options of its own, as one string
(``--ecu-bus "-i slcan -c /dev/ttyACM0"``). The common bench set-up is the plant and the
logger on the hub and the ECU on an adapter; then something must carry frames between the
hub and the adapter's CAN wire:

- ``--bridge-bus OPTS``: a bridge process (:mod:`tools.adapters.bridge`) between the run's
  hub and a second adapter on the ECU's wire;
- ``--ecu-slcan-emulator``: the ECU on an emulated slcan adapter (:mod:`tools.adapters.slcan_pty`)
  whose CAN side is the run's bus, through python-can's own slcan interface: the adapter
  path without hardware.

Most adapters belong to one process: a serial port or a USB device is opened once (python-can's
slcan, pcan, gs_usb ...). :func:`plan_buses` refuses a run that would open such an interface in
two processes, with one line that says what to do instead; ``--shared-adapter`` tells it the
driver lets processes share the channel and see each other's frames.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

#: interfaces several processes can open at once and hear each other on
SHARED_INTERFACES = ("socketcan", "socketcand", "cdcsil", "udp_multicast")
#: python-can interfaces that can drive the emulated slcan adapter
SLCAN_INTERFACES = ("slcan", "cdcsil_slcan")
#: the run's processes that join a bus, in the order they are named in messages
NODES = ("plant", "ecu", "logger")


@dataclass
class BusPlan:
    """The buses of a run's processes (see the module doc).

    Attributes
    ----------
    own_hub : bool
        The run starts its own hub (no common bus options were given).
    common : list of str or None
        The common bus options as child arguments; None when the run's own hub is it.
    nodes : dict
        ``plant``/``ecu``/``logger`` -> that process's own bus options, or None (the common bus).
    bridge : list of str or None
        The other side of a bridge to the common bus.
    slcan_emulator : str or None
        The python-can interface of the ECU on an emulated slcan adapter bridged to the
        common bus (None: no emulator).
    uart_baud : int or None
        The emulated adapter's UART limit.
    """

    own_hub: bool
    common: list[str] | None
    nodes: dict[str, list[str] | None] = field(default_factory=dict)
    bridge: list[str] | None = None
    slcan_emulator: str | None = None
    uart_baud: int | None = None

    def bus_of(self, node: str, common: list[str]) -> list[str]:
        """The bus options of ``node`` given the common bus's (the hub's, once it runs)."""
        own = self.nodes.get(node)
        return list(common) if own is None else list(own)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The per-process bus options of ``cdc-sil run``."""
    g = parser.add_argument_group("buses per process (default: every process on the run's bus)")
    for node in NODES:
        g.add_argument(f"--{node}-bus", metavar="'BUS OPTIONS'",
                       help=f"bus options of the {node} alone, as one string "
                            f"(e.g. --{node}-bus \"-i slcan -c /dev/ttyACM0\")")
    g.add_argument("--bridge-bus", metavar="'BUS OPTIONS'",
                   help="start a bridge forwarding frames both ways between the run's hub and this bus "
                        "(a second adapter on the CAN wire of a process given its own adapter)")
    g.add_argument("--ecu-slcan-emulator", nargs="?", const="slcan", choices=SLCAN_INTERFACES, metavar="INTERFACE",
                   help="put the ECU on an emulated slcan adapter (a pseudo-terminal whose CAN side is the run's "
                        "bus): the adapter path without hardware, through python-can's slcan interface (default) "
                        "or cdcsil_slcan (the same protocol read in blocks: fast enough for realtime)")
    g.add_argument("--slcan-uart-baud", type=int, metavar="BAUD",
                   help="with --ecu-slcan-emulator: the emulated port carries BAUD/10 characters/s each way, "
                        "as a UART adapter (default: unlimited, as a USB adapter)")
    g.add_argument("--shared-adapter", action="store_true",
                   help="the interface's driver lets several processes open one channel and hear each other: "
                        "allow it for more than one process")


def _interface_channel(ns: argparse.Namespace) -> tuple[str, str | None]:
    """(interface, channel) a namespace of bus options opens (the hub's client without any)."""
    from dbc.link.options import configured_interface, configured_value, given_bus_options

    opts = given_bus_options(ns)
    if getattr(ns, "hub", None) is not None:
        return opts.get("interface", "cdcsil"), f"{ns.hub[0]}:{ns.hub[1]}"
    interface = opts.get("interface") or configured_interface() or "cdcsil"
    channel = opts.get("channel")
    if channel is None:
        channel = configured_value("channel")
    return str(interface), None if channel is None else str(channel)


def _describe(interface: str, channel: str | None) -> str:
    return f"-i {interface}" + (f" -c {channel}" if channel else "")


def _names(nodes: list[str]) -> str:
    shown = [{"ecu": "ECU"}.get(n, n) for n in nodes]
    return shown[0] if len(shown) == 1 else ", ".join(shown[:-1]) + " and " + shown[-1]


def plan_buses(args: argparse.Namespace, common: list[str] | None) -> BusPlan:
    """Check the run's bus options and return its :class:`BusPlan`.

    Parameters
    ----------
    args : argparse.Namespace
        ``cdc-sil run``'s options.
    common : list of str or None
        The common bus options as child arguments (None: the run starts its own hub).

    Raises
    ------
    tools.errors.UsageError
        A single-owner interface opened by two processes, a process off the run's own hub
        with nothing to carry its frames, options that are not bus options, or a bit rate
        that differs from the DBC's.
    """
    from dbc.link.options import check_bitrate
    from tools.adapters.bridge import parse_bus_string
    from tools.errors import UsageError

    plan = BusPlan(own_hub=common is None, common=common, slcan_emulator=args.ecu_slcan_emulator,
                   uart_baud=args.slcan_uart_baud)
    if plan.uart_baud is not None and (not plan.slcan_emulator or plan.uart_baud <= 0):
        raise UsageError("--slcan-uart-baud needs --ecu-slcan-emulator and a baud rate > 0")
    users: dict[tuple[str, str | None], list[str]] = {}
    common_ns = None if common is None else args
    for node in NODES:
        text = getattr(args, f"{node}_bus", None)
        if node == "ecu" and plan.slcan_emulator:
            if text is not None:
                raise UsageError("--ecu-bus and --ecu-slcan-emulator contradict each other: give one")
            plan.nodes[node] = None  # set once the emulator's pty exists
            continue
        if text is None:
            plan.nodes[node] = None
            if common_ns is not None:
                users.setdefault(_interface_channel(common_ns), []).append(node)
            continue
        ns = parse_bus_string(text, f"--{node}-bus")
        iface, channel = _interface_channel(ns)
        if iface == "virtual":
            raise UsageError(f"--{node}-bus: -i virtual is python-can's in-process bus: the run's other "
                             "processes would not see it")
        check_bitrate(ns, iface)
        plan.nodes[node] = list(ns.argv)
        users.setdefault((iface, channel), []).append(node)
    if args.bridge_bus is not None:
        if not plan.own_hub and getattr(args, "hub", None) is None:
            raise UsageError("--bridge-bus bridges the run's hub: it needs the run's own hub or --hub HOST:PORT")
        ns = parse_bus_string(args.bridge_bus, "--bridge-bus")
        iface, channel = _interface_channel(ns)
        check_bitrate(ns, iface)
        plan.bridge = list(ns.argv)
        users.setdefault((iface, channel), []).append("bridge")
    if not args.shared_adapter:
        for (iface, channel), who in users.items():
            if iface in SHARED_INTERFACES or len(who) < 2:
                continue
            what = _describe(iface, channel)
            raise UsageError(
                f"{what} is an adapter that only one process can own, but the {_names(who)} would each open it: "
                f"give one process the adapter (e.g. --ecu-bus \"{what} ...\") and leave the others on the run's "
                "hub, joined to the adapter's CAN wire with --bridge-bus (a second adapter on that wire); or try "
                "it without hardware (--ecu-slcan-emulator); or use an interface processes share (socketcan, "
                "socketcand); --shared-adapter if this driver does let processes share the channel")
    # with the user's own --hub, they may bridge it themselves (an emulator, their own bridge)
    off_hub = [n for n, own in plan.nodes.items() if own is not None
               and _interface_channel(parse_bus_string(" ".join(own), f"--{n}-bus"))[0] not in SHARED_INTERFACES]
    if plan.own_hub and off_hub and plan.bridge is None:
        raise UsageError(f"the {_names(off_hub)} would be on an adapter and the rest of the run on its hub, with "
                         "nothing to carry frames between them: add --bridge-bus \"BUS OPTIONS\" (a second adapter "
                         "on that CAN wire), or use --ecu-slcan-emulator to try the adapter path without hardware")
    return plan
