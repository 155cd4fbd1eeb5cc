"""``cdc-sil bench tracking``: the level-tracking targets, measured (not a timed test).

Runs the lines of ``cdc-sil study tracking`` (:mod:`tools.studies.tracking`) that the targets
name, the built-in scenario's road and the stationary roads at least 0.15 decades inside
their class, by default on the fresh root seed 2026 (never a tuning seed), and prints each
target with the measured figure, its 95 % interval over seeds and whether it is met. With
``--all`` the boundary, short-segment and ramp lines are printed too (no target: they show
what the estimate's spread allows). The wall time and load average are printed with it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HELP = "level-tracking targets: built-in road (share right, median change delay), stationary roads"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, default=4, metavar="N", help="roads per line (default 4)")
    parser.add_argument("--seed", type=int, default=2026, metavar="ROOT",
                        help="root seed (default 2026; the tuning seeds 1001 and 1002 are refused)")
    parser.add_argument("--all", action="store_true", help="also the boundary, short-segment and ramp lines")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures as JSON")
    parser.add_argument("--check", action="store_true", help="exit 1 if a target is missed")


def run(args: argparse.Namespace) -> int:
    from tools.studies import tracking

    tracking.check_args(argparse.Namespace(seeds=args.seeds, seed=args.seed, quick=False))
    chosen = [ln for ln in tracking.lines() if args.all or ln.name == "builtin" or ln.stationary]
    t0 = time.perf_counter()
    rows = []
    for line in chosen:
        rows.append(tracking.summarise(line, tracking.run_line(line, args.seeds, args.seed)))
        print(f"  {line.name}: done", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    print(tracking.markdown(rows, args.seed), end="")
    print(f"\nwall {wall:.0f} s, load average {os.getloadavg()[0]:.1f}")
    res = tracking.targets(rows)
    if args.json:
        args.json.write_text(json.dumps(tracking._json_safe({"root_seed": args.seed, "lines": rows, "targets": res,
                                                             "wall_s": wall}), indent=1))
    return 1 if args.check and not all(ok for _t, _m, ok in res) else 0
