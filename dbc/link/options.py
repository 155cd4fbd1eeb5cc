"""python-can's standard bus options for every command, with the SIL hub as the default bus.

``add_bus_arguments(parser)`` adds python-can's own ``-i/-c/-b/--fd/--data-bitrate/--timing/
--bus-kwargs`` (``can.cli.add_bus_arguments``) and ``--hub HOST:PORT``; ``open_bus(args)``
opens what they select:

1. ``--hub HOST:PORT``: the project's ``cdcsil`` bus (:class:`~dbc.link.bus.SocketcandRawBus`)
   to that hub or socketcand daemon (channel ``-c`` or ``cdc0``); with ``-i socketcand``
   python-can's own socketcand client to it instead.
2. An interface from ``-i``, python-can's config files (``~/can.conf``, ``/etc/can.conf``,
   ``~/.can``, ``~/.canrc``) or ``CAN_INTERFACE``/``CAN_CONFIG``: python-can opens it through
   ``can.cli.create_bus_from_namespace``, so channel, bitrate and the rest merge with the
   config exactly as in python-can's own tools. ``-i cdcsil`` or ``-i socketcand`` without
   ``host``, ``port`` or ``-c`` gets the hub's defaults.
3. Nothing: the SIL hub at 127.0.0.1:29536, channel ``cdc0`` (or ``-c``), through ``cdcsil``.

``needs_own_hub(args)`` says whether case 3 applies (``cdc-sil run`` then starts a hub).

Bit rate: the CAN matrix fixes it (the DBC's ``Baudrate``, :data:`dbc.BITRATE_BPS`). An
interface that sets its controller's bit rate (slcan, pcan, kvaser, vector, gs_usb ...) gets
it when neither ``-b``/``--timing`` nor a python-can config gives one, so an adapter is never
opened without a valid bit rate; a bit rate that differs from the DBC's is refused (every node
on such a bus hears nothing or error frames) unless ``--force-bitrate`` is given.
"""

from __future__ import annotations

import argparse
import logging
import socket
import time
from typing import TYPE_CHECKING, Any, Callable, Final

from dbc.link.bus import DEFAULT_CHANNEL, DEFAULT_HOST, DEFAULT_PORT
from dbc.link.errors import BusOpenError, OptionError

if TYPE_CHECKING:
    import can

DEFAULT_HUB_HOST: Final = DEFAULT_HOST
DEFAULT_HUB_PORT: Final = DEFAULT_PORT
__all__ = ["DEFAULT_CHANNEL", "DEFAULT_HUB_HOST", "DEFAULT_HUB_PORT", "HUB_CONNECT_TIMEOUT_S",
           "HUB_INTERFACES", "NO_BITRATE_INTERFACES", "add_bus_arguments", "check_bitrate", "configured_value",
           "given_bitrate", "parse_hub_address", "given_bus_options",
           "configured_interface", "needs_own_hub", "open_bus", "quiet_socketcand_logger", "reopener",
           "wait_for_hub", "RECONNECT_TIMEOUT_S"]
#: how long open_bus waits for a hub that is still starting [s]
HUB_CONNECT_TIMEOUT_S: Final = 5.0
#: how long a reconnect tries before it gives up until the link's next attempt [s]: short,
#: so a node whose hub is gone keeps polling its stop flag and its peers (the link retries
#: every second anyway)
RECONNECT_TIMEOUT_S: Final = 0.2
#: interfaces that speak socketcand raw mode: ``--hub`` may name one, they get the hub's defaults
HUB_INTERFACES: Final = ("cdcsil", "socketcand")
#: interfaces whose bit rate is not the client's to set (the kernel's ``ip link``, a server, a
#: software bus): they get no default bit rate; every other one gets the DBC's
NO_BITRATE_INTERFACES: Final = ("cdcsil", "socketcand", "socketcan", "virtual", "udp_multicast", "serial")

log = logging.getLogger(__name__)

#: the namespace attributes can.cli.add_bus_arguments may set (it uses default=SUPPRESS)
_STD_KEYS: Final = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing",
                    "can_filters", "bus_kwargs")


def quiet_socketcand_logger() -> None:
    """python-can's socketcand client warns on every TCP read that splits a frame."""
    logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)


def add_bus_arguments(parser: argparse.ArgumentParser, *, filter_arg: bool = False) -> None:
    """python-can's bus options plus ``--hub HOST:PORT``."""
    import can.cli

    can.cli.add_bus_arguments(parser, filter_arg=filter_arg)
    group = next(g for g in parser._action_groups if g.title == "bus arguments")
    group.add_argument(
        "--force-bitrate", action="store_true", default=False,
        help=f"use -b/--timing (or the python-can config's bitrate) even where it differs from the CAN "
             f"matrix's {_dbc_bitrate()} bit/s (the DBC's Baudrate, the default of interfaces that set one)")
    group.add_argument(
        "--hub", metavar="HOST:PORT", default=None, type=parse_hub_address,
        help="connect to a SIL hub (or socketcand daemon) at HOST:PORT with the project's cdcsil "
             "interface (-i socketcand: python-can's socketcand client). Without --hub and "
             "without an interface from -i, python-can config files or CAN_INTERFACE, the bus is "
             f"the SIL hub at {DEFAULT_HUB_HOST}:{DEFAULT_HUB_PORT}, channel {DEFAULT_CHANNEL}.")


def _dbc_bitrate() -> int:
    """The CAN matrix's bit rate (the DBC's ``Baudrate``; a unit test holds the two equal)."""
    from dbc import BITRATE_BPS

    return BITRATE_BPS


def configured_value(key: str) -> Any:
    """``key`` from python-can's config sources (``can.rc``, ``CAN_*``, config files), or None."""
    import can
    import can.util

    for source in (can.rc, can.util.load_environment_config(), can.util.load_file_config()):
        if source.get(key) not in (None, ""):
            return source[key]
    return None


def given_bitrate(args: argparse.Namespace) -> tuple[int | None, str]:
    """The bit rate the user selected and where it came from (``(None, "")``: none).

    In python-can's order: ``--timing``, ``-b``, ``--bus-kwargs bitrate=``, then the config.
    """
    timing = getattr(args, "timing", None)
    if timing is not None:
        rate = getattr(timing, "nom_bitrate", None) or getattr(timing, "bitrate", None)
        return (int(rate), "--timing") if rate else (None, "")
    if getattr(args, "bitrate", None) is not None:
        return int(args.bitrate), "-b"
    kw = getattr(args, "bus_kwargs", None) or {}
    if kw.get("bitrate") is not None:
        return int(kw["bitrate"]), "--bus-kwargs bitrate"
    conf = configured_value("bitrate")
    if conf is not None:
        try:
            return int(conf), "the python-can config"
        except (TypeError, ValueError):
            raise OptionError(f"the python-can config's bitrate must be an integer, got {conf!r}") from None
    return None, ""


def check_bitrate(args: argparse.Namespace, interface: str | None) -> int | None:
    """The bit rate to give ``interface``: the user's (checked against the DBC's) or the DBC's.

    Returns None when the interface sets no bit rate itself and none was given. Raises
    :class:`~dbc.link.errors.OptionError` for a bit rate that differs from the DBC's without
    ``--force-bitrate``.
    """
    want = _dbc_bitrate()
    rate, source = given_bitrate(args)
    if rate is not None:
        if rate != want and not getattr(args, "force_bitrate", False):
            raise OptionError(f"{source} {rate} differs from the CAN matrix's {want} bit/s (the DBC's Baudrate): "
                              f"no node on that bus would be heard; give {want}, or --force-bitrate for a bus "
                              f"that really runs at {rate}")
        return rate
    if interface in NO_BITRATE_INTERFACES:
        return None
    return want


def parse_hub_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` too) -> ``(host, port)``; argparse turns errors into usage errors."""
    host, sep, port_s = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port_s.isdigit() or not 0 < int(port_s) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT with a port in 1..65535, got {text!r}")
    return host, int(port_s)


def given_bus_options(args: argparse.Namespace) -> dict[str, Any]:
    """The python-can bus options the user gave on the command line (not defaults)."""
    return {k: getattr(args, k) for k in _STD_KEYS if k in vars(args)}


def configured_interface() -> str | None:
    """The interface python-can's config files or ``CAN_*`` variables select, if any.

    Reads the same sources in the same order as ``can.util.load_config`` but without its
    validation (which raises when no interface is configured at all).
    """
    value = configured_value("interface") or configured_value("bustype")
    return str(value) if value else None


def needs_own_hub(args: argparse.Namespace) -> bool:
    """True when no interface (``-i``, config, ``CAN_*``) and no ``--hub`` is given.

    The bus is then the default SIL hub; ``cdc-sil run`` starts one itself and hands its
    children ``--hub 127.0.0.1:PORT``.
    """
    if getattr(args, "hub", None) is not None:
        return False
    if "interface" in vars(args):
        return False
    return configured_interface() is None


def open_bus(args: argparse.Namespace, *, connect_timeout_s: float = HUB_CONNECT_TIMEOUT_S,
             **kwargs: Any) -> "can.BusABC":
    """Open the bus the options select (see the module doc).

    ``kwargs`` go to the bus constructor (e.g. ``receive_own_messages``), under anything the
    user gave. ``connect_timeout_s`` is how long a hub (or socketcand server) that refuses
    connections is retried. Raises :class:`~dbc.link.errors.BusOpenError` with the reason if
    it fails, :class:`~dbc.link.errors.OptionError` for contradicting options.
    """
    quiet_socketcand_logger()
    opts = given_bus_options(args)
    hub = getattr(args, "hub", None)
    if hub is not None:
        interface = opts.get("interface", "cdcsil")
        if interface not in HUB_INTERFACES:
            raise OptionError(f"--hub and -i {interface} contradict each other")
        check_bitrate(args, interface)
        return _open_hub(interface, hub[0], hub[1], opts, kwargs, connect_timeout_s)
    if "interface" not in opts:
        interface = configured_interface()
        if interface is None:
            check_bitrate(args, "cdcsil")
            return _open_hub("cdcsil", DEFAULT_HUB_HOST, DEFAULT_HUB_PORT, opts, kwargs, connect_timeout_s)
    else:
        interface = opts["interface"]
    rate = check_bitrate(args, interface)
    if rate is not None and given_bitrate(args)[0] is None:
        kwargs["bitrate"] = rate  # the DBC's, for an adapter that would otherwise get none
    if interface in HUB_INTERFACES:
        _default_hub_address(opts, kwargs)
    return _python_can_bus(args, kwargs)


def _default_hub_address(opts: dict[str, Any], kwargs: dict[str, Any]) -> None:
    import can.util

    given = {**can.util.load_file_config(), **can.util.load_environment_config(),
             **opts.get("bus_kwargs", {})}
    for key, value in (("host", DEFAULT_HUB_HOST), ("port", DEFAULT_HUB_PORT)):
        if key not in given:
            kwargs.setdefault(key, value)
    if "channel" not in opts and "channel" not in given:
        kwargs.setdefault("channel", DEFAULT_CHANNEL)


def _python_can_bus(args: argparse.Namespace, kwargs: dict[str, Any]) -> "can.BusABC":
    import can.cli

    from dbc.link.drivers import missing_driver, quiet_driver_warnings

    try:
        with quiet_driver_warnings():  # a missing driver's import-time chatter: our one line instead
            return can.cli.create_bus_from_namespace(args, **kwargs)
    except argparse.ArgumentError as exc:
        cause = exc.__cause__ or exc
        interface = getattr(args, "interface", None) or configured_interface() or "?"
        line = missing_driver(interface, cause)
        if line is not None:
            raise BusOpenError(line) from exc
        text = " ".join(str(cause).split())
        raise BusOpenError(f"cannot open the CAN bus: {type(cause).__name__}: {text}") from exc


def reopener(args: argparse.Namespace) -> "Callable[[], can.BusABC]":
    """``reopen`` for a :class:`~dbc.link.link.BusLink`: :func:`open_bus` with the options,
    a refused connection retried only :data:`RECONNECT_TIMEOUT_S` (the link retries later)."""
    return lambda: open_bus(args, connect_timeout_s=RECONNECT_TIMEOUT_S)


def _open_hub(interface: str, host: str, port: int, opts: dict[str, Any],
              kwargs: dict[str, Any], connect_timeout_s: float = HUB_CONNECT_TIMEOUT_S) -> "can.BusABC":
    import can

    from dbc.link.bus import NoServerError, SocketcandRawBus

    if opts.get("fd"):
        raise OptionError("--fd: the SIL hub and socketcand raw mode carry classic CAN only")
    config: dict[str, Any] = dict(kwargs)
    # bitrate and timing describe a physical bus; socketcand carries frames: nothing to set
    if "can_filters" in opts:
        config["can_filters"] = opts["can_filters"]
    config.update(opts.get("bus_kwargs", {}))
    channel = opts.get("channel", DEFAULT_CHANNEL)
    try:
        if interface == "cdcsil":
            config.setdefault("connect_timeout_s", connect_timeout_s)
            return SocketcandRawBus(channel, host, port, **config)
        # python-can's client retries a refused connect in a busy loop with a warning per
        # attempt: wait for the hub with the project's client first (a probe, closed at once)
        SocketcandRawBus(channel, host, port, connect_timeout_s=connect_timeout_s).shutdown()
        # ignore_config: the user's can.conf must not turn the hub connection into another bus
        return can.Bus(interface="socketcand", channel=channel, host=host, port=port,
                       ignore_config=True, **{"tcp_tune": True, **config})
    except NoServerError as exc:
        raise BusOpenError(f"no SIL hub at {host}:{port} ({exc.reason}); start one "
                           "with 'cdc-sil bus' or give bus options (-i/-c or --hub)") from None
    except (can.CanError, OSError) as exc:
        raise BusOpenError(f"cannot join the SIL hub at {host}:{port} channel {channel}: {exc}") from exc



def wait_for_hub(host: str, port: int, timeout_s: float) -> None:
    """Wait until something accepts TCP connections at ``host:port`` (a hub process starting).

    Raises :class:`~dbc.link.errors.BusOpenError` naming the address if nothing does within
    ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    delay_s = 0.01
    while True:
        try:
            with socket.create_connection((host, port), timeout=1.0) as probe:
                try:
                    probe.recv(64)  # the greeting: closing with it unread would reset the link
                except OSError as exc:  # a hub that closes at once is still listening
                    log.debug("probe of %s:%d: %s", host, port, exc)
                return
        except OSError as exc:
            if time.monotonic() + delay_s > deadline:
                raise BusOpenError(f"no SIL hub at {host}:{port} ({exc.strerror or exc}); start one "
                                   "with 'cdc-sil bus' or give bus options (-i/-c or --hub)") from None
            time.sleep(delay_s)
            delay_s = min(delay_s * 2, 0.2)
