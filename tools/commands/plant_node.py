"""``cdc-sil plant``: the plant node alone on any bus, lockstep or realtime.

Start the ECU first (in lockstep the plant is the time master and begins at once). The
final stats go to ``--stats-file`` (JSON) or as one JSON line on stdout; where the time of a
cycle goes is printed on stderr.
"""

from __future__ import annotations

import argparse
import sys

HELP = "the plant node alone on any bus (lockstep or realtime); start the ECU first"
DESCRIPTION = ("Run the half-car plant of a scenario on a CAN bus: sensor frames every 2 ms, damper "
               "commands in. Without bus options it joins the SIL hub at 127.0.0.1:29536.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dbc.link.options import add_bus_arguments

    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the built-in scenario)")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), help="override the scenario's mode")
    parser.add_argument("--duration-s", type=float, metavar="S", help="override the scenario's duration")
    parser.add_argument("--stats-file", metavar="FILE", help="write the final stats JSON here (default: stdout)")
    parser.add_argument("--trace-file", metavar="FILE.npz",
                        help="write per-cycle records (accelerations, deflections, currents) as .npz")
    parser.add_argument("--lockstep-timeout-s", type=float, default=None, metavar="S",
                        help="lockstep: wall-clock wait for a cycle's command before it is a deadline miss "
                             "(default 1.0)")
    parser.add_argument("--rt-priority", type=int, metavar="PRIO",
                        help="run under SCHED_FIFO at PRIO (1..99) for low cycle jitter (needs CAP_SYS_NICE)")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    parser.add_argument("--progress", choices=("auto", "redraw", "sparse", "all"), default="auto",
                        help="progress on stderr: auto redraws one line on a terminal, else a line every "
                             "10 %% of the run or 10 s; all: a line per update (for a supervisor)")
    add_bus_arguments(parser)


def load_scenario_from_args(args: argparse.Namespace):
    """The scenario of ``--scenario`` (or the built-in one) with the command-line overrides."""
    from plant.scenario import load_default_scenario, load_scenario, with_overrides

    sc = load_scenario(args.scenario) if args.scenario else load_default_scenario()
    changes = {}
    if getattr(args, "seed", None) is not None:
        changes["seed"] = args.seed
    if getattr(args, "mode", None) is not None:
        changes["mode"] = args.mode
    if getattr(args, "duration_s", None) is not None:
        changes["duration_s"] = args.duration_s
    return with_overrides(sc, **changes) if changes else sc


def run(args: argparse.Namespace) -> int:
    from dbc.link.events import announcer
    from dbc.link.options import open_bus
    from dbc.link.stats import emit_stats
    from dbc.link.stop import StopFlag
    from plant.app import PlantApp
    from plant.node import LOCKSTEP_TIMEOUT_S, PlantNode, cycle_breakdown
    from plant.scenario import vehicle_params_for
    from tools.errors import UsageError

    if args.lockstep_timeout_s is not None and not args.lockstep_timeout_s > 0:
        raise UsageError(f"--lockstep-timeout-s must be > 0, got {args.lockstep_timeout_s}")
    sc = load_scenario_from_args(args)
    app = PlantApp(sc, vehicle_params_for(sc))
    stop = StopFlag().install()
    if args.rt_priority is not None:
        from dbc.link.realtime import set_realtime_priority

        if not 1 <= args.rt_priority <= 99:
            raise UsageError(f"--rt-priority must be in 1..99, got {args.rt_priority}")
        print(f"plant: {set_realtime_priority(args.rt_priority)}", file=sys.stderr, flush=True)
    bus = open_bus(args)
    print(f"plant: ready ({sc.name}, {sc.mode}, {app.n_cycles} cycles, seed {sc.seed})", file=sys.stderr,
          flush=True)

    from dbc.link.progress import ProgressLine

    printer = ProgressLine(mode=args.progress)
    announce = announcer("plant")

    def progress(k: int, n: int, live: dict) -> None:
        printer.update(f"plant: {100.0 * k / max(n, 1):5.1f}%  t={live['sim_time_s']:.1f} s  "
                       f"{live['real_time_factor']:.1f}x real time  misses={live['deadline_misses']}",
                       k / max(n, 1))

    def on_event(ev: dict) -> None:
        printer.end_line()  # an event line never lands on a redrawn progress line
        announce(ev)

    node = None
    try:
        node = PlantNode(bus, app, reopen=lambda: open_bus(args), on_event=on_event,
                         stop=stop,
                         progress=None if args.quiet else progress,
                         lockstep_timeout_s=args.lockstep_timeout_s or LOCKSTEP_TIMEOUT_S)
        stats = node.run()
        printer.end_line()
        # before the files are written: a supervisor stops the ECU on this line
        print(f"plant: finished ({'complete' if stats['complete'] else 'stopped'})", file=sys.stderr, flush=True)
    finally:
        printer.end_line()
        try:
            (node.link.bus if node is not None else bus).shutdown()
        finally:
            stop.restore()
    if args.trace_file:
        import numpy as np

        np.savez_compressed(args.trace_file, **app.trace())
    emit_stats(stats, args.stats_file)
    if not args.quiet:
        if sc.mode == "lockstep":
            print("plant: " + cycle_breakdown(stats), file=sys.stderr)
        else:
            j = stats.get("jitter_us", {})
            print(f"plant: jitter p50 {j.get('p50_us')} us, p99 {j.get('p99_us')} us, max {j.get('max_us')} us; "
                  f"late cycles {stats.get('realtime_deadline_misses')}", file=sys.stderr)
        print(f"plant: {stats['sim_time_s']:.2f} s simulated in {stats['wall_time_s']:.2f} s "
              f"({stats['real_time_factor']}x), deadline misses {stats['app']['deadline_misses']}",
              file=sys.stderr)
    if stop.signum is not None:
        return 128 + stop.signum
    return 0
