"""Frames both ways between two python-can buses: the SIL hub and a CAN wire behind an adapter.

``python -m tools.adapters.bridge --to "BUS OPTIONS" [bus options]``

The bench set-up this serves: the plant (and the logger) on the SIL hub, the ECU on a real
adapter. The ECU's adapter sits on a CAN wire; a second adapter (or a second channel of the
same one) on that wire is the bridge's ``--to`` bus, the hub its first bus (the usual bus
options, default the SIL hub at 127.0.0.1:29536). Every frame read on one side is sent on
the other, in order; neither side sees its own frames again (the hub does not echo a
client's frames, an adapter does not receive what it transmitted), so nothing loops.

One thread per direction (python-can buses may be read and written from different threads),
each through a :class:`~dbc.link.link.BusLink` (loss, reconnection, counted faults). Stats
(``--stats-file``): frames each way by message, errors, bus events. ``cdc-sil run
--bridge-bus OPTS`` starts one.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import threading
import time


class Bridge:
    """Forwards frames both ways between two python-can buses until :meth:`stop`.

    Parameters
    ----------
    a, b : BusLink
        The two sides (each sends what the other receives).
    """

    def __init__(self, a, b) -> None:
        self.sides = {"a_to_b": (a, b), "b_to_a": (b, a)}
        self.counts = {k: 0 for k in self.sides}
        self.dropped = {k: 0 for k in self.sides}
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._pump, args=(k,), name=f"bridge-{k}", daemon=True)
                         for k in self.sides]

    def start(self) -> "Bridge":
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(5.0)

    def _pump(self, key: str) -> None:
        from dbc.link.frames import frame_of

        src, dst = self.sides[key]
        while not self._stop.is_set():
            msg = src.recv(0.05)
            if msg is None:
                continue
            if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:  # not carried by the hub
                self.dropped[key] += 1
                continue
            if dst.send([frame_of(msg)]):
                self.counts[key] += 1
            else:
                self.dropped[key] += 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dbc.link.options import add_bus_arguments

    parser.add_argument("--to", required=True, metavar="'BUS OPTIONS'",
                        help="the other side's bus options as one string, e.g. \"-i pcan -c PCAN_USBBUS2\"")
    parser.add_argument("--stats-file", metavar="FILE", help="write the stats JSON here at the end")
    add_bus_arguments(parser)


def parse_bus_string(text: str, prog: str) -> argparse.Namespace:
    """A string of bus options (``"-i pcan -c PCAN_USBBUS1 -b 500000"``) as a namespace.

    Raises :class:`tools.errors.UsageError` naming ``prog`` for anything that is not bus options.
    """
    from dbc.link.options import add_bus_arguments
    from tools.errors import UsageError

    class Parser(argparse.ArgumentParser):
        def error(self, message: str):  # one line for the caller, never a SystemExit
            raise UsageError(f"{prog}: {message}")

    parser = Parser(prog=prog, add_help=False)
    add_bus_arguments(parser)
    try:
        argv = shlex.split(text)
    except ValueError as exc:
        raise UsageError(f"{prog}: {exc} in {text!r}") from None
    ns = parser.parse_args(argv)
    ns.argv = argv
    return ns


def run(args: argparse.Namespace) -> int:
    from dbc.link.events import announcer
    from dbc.link.link import BusLink
    from dbc.link.options import open_bus, reopener
    from dbc.link.stats import emit_stats, named_counts
    from dbc.link.stop import StopFlag

    other = parse_bus_string(args.to, "--to")
    stop = StopFlag().install()
    a = BusLink(open_bus(args), reopen=reopener(args), on_event=announcer("bridge"))
    try:
        b = BusLink(open_bus(other), reopen=reopener(other), on_event=announcer("bridge"))
    except BaseException:
        a.shutdown()
        raise
    bridge = Bridge(a, b).start()
    print("bridge: ready", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    try:
        while not stop:
            time.sleep(0.05)
    finally:
        bridge.stop()
        a.shutdown()
        b.shutdown()
        stop.restore()
    emit_stats({"node": "bridge", "forwarded": bridge.counts, "dropped": bridge.dropped,
                "sent_to_a": named_counts(a.sent), "sent_to_b": named_counts(b.sent),
                "send_errors": {"a": a.errors, "b": b.errors}, "bus_events": {"a": a.events, "b": b.events},
                "wall_time_s": round(time.monotonic() - t0, 3), "stopped_by": stop.name}, args.stats_file)
    return 0


def main(argv=None) -> int:
    from tools.errors import module_main

    return module_main(argv, prog="python -m tools.adapters.bridge",
                       description="forward frames both ways between a bus (the SIL hub by default) and "
                                   "another (--to)", add_arguments=add_arguments, run=run, name="bridge")


if __name__ == "__main__":
    sys.exit(main())
