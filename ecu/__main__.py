"""``python -m ecu`` and ``cdc-sil ecu``: the ECU node alone on any bus, lockstep or realtime.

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
    from dbc.link.command import add_node_arguments

    parser.add_argument("--config", metavar="FILE", help="ECU configuration TOML (keys = EcuConfig fields)")
    parser.add_argument("--tables", metavar="FILE", help="transfer-function table file (default: packaged)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep: time from the plant's cycle counter (default); realtime: wall clock")
    parser.add_argument("--peer-timeout-s", type=float, metavar="S",
                        help="wall time without plant cycles before the plant counts as lost "
                             "(default 1.0 lockstep, 0.05 realtime)")
    parser.add_argument("--idle-exit-s", type=float, metavar="S",
                        help="exit after this long without any frame once the plant was seen")
    parser.add_argument("--max-cycles", type=int, metavar="N", help="exit after N steps")
    add_node_arguments(parser, quiet_help="no messages on stderr")


def build_app(args: argparse.Namespace):
    """The ECU app from ``--config`` and ``--tables`` (defaults: packaged)."""
    from ecu.app import EcuApp
    from ecu.config import EcuConfig, load_ecu_config
    from ecu.classifier.tables import load_transfer_tables

    config = load_ecu_config(args.config) if args.config else EcuConfig()
    return EcuApp(config, load_transfer_tables(args.tables))


def run(args: argparse.Namespace) -> int:
    from dbc.link.command import run_node
    from dbc.link.errors import OptionError
    from ecu.node import EcuNode

    for name in ("peer_timeout_s", "idle_exit_s"):
        v = getattr(args, name)
        if v is not None and not v > 0:
            raise OptionError(f"--{name.replace('_', '-')} must be > 0, got {v}")
    if args.max_cycles is not None and args.max_cycles < 1:
        raise OptionError(f"--max-cycles must be >= 1, got {args.max_cycles}")
    app = build_app(args)

    def make_node(bus, **link) -> EcuNode:
        return EcuNode(bus, app, mode=args.mode, cycle_ns=app.config.cycle_ns,
                       peer_timeout_s=args.peer_timeout_s, max_cycles=args.max_cycles,
                       idle_exit_s=args.idle_exit_s, **link)

    def summary(stats: dict) -> list[str]:
        st = stats["timing_us"]["app_step"]
        return [f"ecu: {stats['steps']} steps ({stats['self_steps']} alone), app step mean {st.get('mean_us')} us "
                f"p99 {st.get('p99_us')} us; peer events {[e['event'] for e in stats['peer_events']]}"]

    return run_node(args, "ecu", make_node, ready=None if args.quiet else f"ready ({args.mode})",
                    summary=summary)[1]


if __name__ == "__main__":
    from dbc.link.command import node_main
    from ecu.errors import EcuError

    sys.exit(node_main("python -m ecu", DESCRIPTION, add_arguments, run, sys.argv[1:], expected=(EcuError,)))
