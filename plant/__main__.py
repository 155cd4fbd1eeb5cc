"""``python -m plant`` and ``cdc-sil plant``: the plant node alone on any bus, lockstep or realtime.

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
    from dbc.link.command import add_node_arguments

    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the built-in scenario)")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), help="override the scenario's mode")
    parser.add_argument("--duration-s", type=float, metavar="S", help="override the scenario's duration")
    parser.add_argument("--trace-file", metavar="FILE.npz",
                        help="write per-cycle records (accelerations, deflections, currents) as .npz")
    parser.add_argument("--lockstep-timeout-s", type=float, default=None, metavar="S",
                        help="lockstep: wall-clock wait for a cycle's command before it is a deadline miss "
                             "(default 1.0)")
    parser.add_argument("--progress", choices=("auto", "redraw", "sparse", "all"), default="auto",
                        help="progress on stderr: auto redraws one line on a terminal, else a line every "
                             "10 %% of the run or 10 s; all: a line per update (for a supervisor)")
    parser.add_argument("--secoc-key", metavar="FILE",
                        help="apply only authenticated damper commands (ECU_DamperCmdSecured: truncated AES-128-CMAC "
                             "checked, freshness = the plant cycle, replays refused) with the AES-128 key in FILE: "
                             "16 raw bytes or 32 hex digits (needs the 'secoc' extra)")
    parser.add_argument("--frame-faults", metavar="FILE.json",
                        help="transmitter faults of the plant's sensor frames (drop, delay, freeze or corrupt, "
                             "stick, bias, noise a signal), a JSON list of plant.app.frame_faults.FrameFault")
    parser.add_argument("--kernels", choices=("auto", "pure", "compiled"), default="auto",
                        help="the per-cycle numeric work: pure Python (the reference), compiled with numba "
                             "(the 'fast' extra) or auto: compiled iff numba imports; the same bits either way "
                             "(default auto)")
    parser.add_argument("--start-after", metavar="FILE",
                        help="build the scenario's app, then wait until FILE exists before joining the bus "
                             "(a supervisor starts the plant beside its peers and creates FILE once they are "
                             "ready: cdc-sil run does)")
    parser.add_argument("--start-after-timeout-s", type=float, default=300.0, metavar="S",
                        help="give up waiting for --start-after's file after S seconds (default 300)")
    add_node_arguments(parser, quiet_help="no progress on stderr")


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


def frame_faults_from_file(path: str | None) -> tuple:
    """The episodes of ``--frame-faults FILE`` (none without it)."""
    if not path:
        return ()
    import json

    from plant.app.frame_faults import load_frame_faults
    from plant.errors import ParameterError

    try:
        with open(path, encoding="utf-8") as fh:
            return load_frame_faults(json.load(fh))
    except (OSError, ValueError) as exc:
        if isinstance(exc, ParameterError):
            raise
        raise ParameterError(f"--frame-faults {path}: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from dbc.link.command import run_node, say
    from dbc.link.errors import OptionError
    from dbc.link.events import announcer
    from dbc.link.progress import ProgressLine
    from plant.app import PlantApp
    from plant.node import LOCKSTEP_TIMEOUT_S, PlantNode, cycle_breakdown
    from plant.scenario import vehicle_params_for

    if args.lockstep_timeout_s is not None and not args.lockstep_timeout_s > 0:
        raise OptionError(f"--lockstep-timeout-s must be > 0, got {args.lockstep_timeout_s}")
    sc = load_scenario_from_args(args)
    key = None
    if args.secoc_key:
        from dbc.secoc import load_key

        key = load_key(args.secoc_key)
    app = PlantApp(sc, vehicle_params_for(sc), secoc_key=key, frame_faults=frame_faults_from_file(args.frame_faults),
                   kernels=getattr(args, "kernels", "auto"))
    if args.trace_file:  # written as the run goes, a chunk of cycles at a time
        app.stream_trace(args.trace_file)
    if args.start_after:  # prepared: join the bus once the supervisor says the peers are there
        from dbc.link.start_gate import wait_for_start

        wait_for_start(args.start_after, args.start_after_timeout_s)
    printer = ProgressLine(mode=args.progress)
    announce = announcer("plant")

    def progress(k: int, n: int, live: dict) -> None:
        printer.update(f"plant: {100.0 * k / max(n, 1):5.1f}%  t={live['sim_time_s']:.1f} s  "
                       f"{live['real_time_factor']:.1f}x real time  misses={live['deadline_misses']}",
                       k / max(n, 1))

    def on_event(ev: dict) -> None:
        printer.end_line()  # an event line never lands on a redrawn progress line
        announce(ev)

    def finished(stats: dict) -> None:
        printer.end_line()
        # before the files are written: a supervisor stops the ECU on this line
        say(f"plant: finished ({'complete' if stats['complete'] else 'stopped'})")

    def outputs(stats: dict) -> None:
        if args.trace_file:
            app.close_trace()

    def make_node(bus, **link) -> PlantNode:
        return PlantNode(bus, app, progress=None if args.quiet else progress,
                         lockstep_timeout_s=args.lockstep_timeout_s or LOCKSTEP_TIMEOUT_S, **link)

    def summary(stats: dict) -> list[str]:
        if sc.mode == "lockstep":
            lines = ["plant: " + cycle_breakdown(stats)]
        else:
            j = stats.get("jitter_us", {})
            lines = [f"plant: jitter p50 {j.get('p50_us')} us, p99 {j.get('p99_us')} us, max {j.get('max_us')} us; "
                     f"late cycles {stats.get('realtime_deadline_misses')}"]
        return lines + [f"plant: {stats['sim_time_s']:.2f} s simulated in {stats['wall_time_s']:.2f} s "
                        f"({stats['real_time_factor']}x), deadline misses {stats['app']['deadline_misses']}"]

    try:
        return run_node(args, "plant", make_node, on_event=on_event, finished=finished, outputs=outputs,
                        summary=summary,
                        ready=f"ready ({sc.name}, {sc.mode}, {app.n_cycles} cycles, seed {sc.seed})")[1]
    finally:
        printer.end_line()


if __name__ == "__main__":
    from dbc.link.command import node_main
    from plant.errors import PlantError

    sys.exit(node_main("python -m plant", DESCRIPTION, add_arguments, run, sys.argv[1:], expected=(PlantError,)))
