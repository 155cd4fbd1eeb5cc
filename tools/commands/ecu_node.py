"""``cdc-sil ecu``: the ECU node alone on any bus, lockstep or realtime.

It steps the ECU app once per plant cycle (on PLANT_AccelAxle) and runs until SIGINT/SIGTERM,
``--idle-exit-s`` of silence after the plant was seen, or ``--max-cycles``. The final stats go
to ``--stats-file`` (JSON) or as one JSON line on stdout.
"""

from __future__ import annotations

import argparse
import sys

HELP = "the ECU node alone on any bus (lockstep or realtime)"
DESCRIPTION = ("Run the suspension ECU on a CAN bus: sensor frames in, damper commands, status and fault "
               "counters out. Without bus options it joins the SIL hub at 127.0.0.1:29536.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dbc.link.options import add_bus_arguments

    parser.add_argument("--config", metavar="FILE", help="ECU configuration TOML (keys = EcuConfig fields)")
    parser.add_argument("--tables", metavar="FILE", help="transfer-function table file (default: packaged)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep: time from the plant's cycle counter (default); realtime: wall clock")
    parser.add_argument("--stats-file", metavar="FILE", help="write the final stats JSON here (default: stdout)")
    parser.add_argument("--peer-timeout-s", type=float, metavar="S",
                        help="wall time without plant cycles before the plant counts as lost "
                             "(default 1.0 lockstep, 0.05 realtime)")
    parser.add_argument("--idle-exit-s", type=float, metavar="S",
                        help="exit after this long without any frame once the plant was seen")
    parser.add_argument("--max-cycles", type=int, metavar="N", help="exit after N steps")
    parser.add_argument("--rt-priority", type=int, metavar="PRIO",
                        help="run under SCHED_FIFO at PRIO (1..99) for low cycle jitter (needs CAP_SYS_NICE)")
    parser.add_argument("--quiet", action="store_true", help="no messages on stderr")
    add_bus_arguments(parser)


def build_app(args: argparse.Namespace):
    """The ECU app from ``--config`` and ``--tables`` (defaults: packaged)."""
    try:
        from ecu.app import EcuApp
    except ModuleNotFoundError as exc:
        from tools.errors import CliError

        if exc.name != "ecu.app":
            raise
        raise CliError("the ECU application (ecu/app.py) is not installed in this build") from None
    from ecu.config import EcuConfig, load_ecu_config

    config = load_ecu_config(args.config) if args.config else EcuConfig()
    try:
        from ecu.classifier.tables import load_transfer_tables
    except ModuleNotFoundError:  # pragma: no cover - tables module ships with the app
        tables = None
    else:
        tables = load_transfer_tables(args.tables)
    return EcuApp(config, tables)


def run(args: argparse.Namespace) -> int:
    from dbc.link.events import announcer
    from dbc.link.options import open_bus
    from dbc.link.stats import emit_stats
    from dbc.link.stop import StopFlag
    from ecu.node import EcuNode
    from tools.errors import UsageError

    for name in ("peer_timeout_s", "idle_exit_s"):
        v = getattr(args, name)
        if v is not None and not v > 0:
            raise UsageError(f"--{name.replace('_', '-')} must be > 0, got {v}")
    if args.max_cycles is not None and args.max_cycles < 1:
        raise UsageError(f"--max-cycles must be >= 1, got {args.max_cycles}")
    app = build_app(args)
    stop = StopFlag().install()
    if args.rt_priority is not None:
        from dbc.link.realtime import set_realtime_priority

        if not 1 <= args.rt_priority <= 99:
            raise UsageError(f"--rt-priority must be in 1..99, got {args.rt_priority}")
        print(f"ecu: {set_realtime_priority(args.rt_priority)}", file=sys.stderr, flush=True)
    bus = open_bus(args)
    if not args.quiet:
        print(f"ecu: ready ({args.mode})", file=sys.stderr, flush=True)
    node = None
    try:
        node = EcuNode(bus, app, reopen=lambda: open_bus(args), on_event=announcer("ecu"),
                       mode=args.mode, cycle_ns=app.config.cycle_ns, stop=stop,
                       peer_timeout_s=args.peer_timeout_s,
                       max_cycles=args.max_cycles, idle_exit_s=args.idle_exit_s)
        stats = node.run()
    finally:
        try:
            (node.link.bus if node is not None else bus).shutdown()
        finally:
            stop.restore()
    emit_stats(stats, args.stats_file)
    if not args.quiet:
        st = stats["timing_us"]["app_step"]
        print(f"ecu: {stats['steps']} steps ({stats['self_steps']} alone), app step mean {st.get('mean_us')} us "
              f"p99 {st.get('p99_us')} us; peer events {[e['event'] for e in stats['peer_events']]}",
              file=sys.stderr)
    if stop.signum is not None:
        return 128 + stop.signum
    return 0
