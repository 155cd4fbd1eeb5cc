"""``cdc-sil bench test``: the scenario library as ``cdc-sil test`` runs it, and on the processes' path.

Two passes over the same scenarios (the library's default set, or the PATHs given), each
through the suite engine of ``cdc-sil test`` (:func:`tools.testbench.suite.run_suite`,
``--jobs`` local processes, default 2):

1. as ``cdc-sil test`` chooses: a lockstep scenario whose faults are the plant's own in one
   process (:mod:`tools.sil.inprocess`), the others as processes;
2. as ``cdc-sil test --processes``: every scenario as processes (hub, plant, ECU, logger).

Each pass prints its wall time, scenarios per second and bus frames per second (the lines of
the scenarios' bus logs over the pass's wall time) and how many scenarios passed; then the
ratio of the two wall times, measured in the same run. ``--one-process-only`` keeps only the
scenarios that run in one process, so the ratio is that of the two paths alone. The figures
are wall times on a shared machine: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

HELP = "the scenario library's wall time with --jobs 2, scenarios/s and frames/s, one-process vs processes"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="*", metavar="PATH",
                        help="scenario files, folders or library names (default: the library's default set)")
    parser.add_argument("--jobs", type=int, default=2, metavar="N", help="scenarios in parallel (default 2)")
    parser.add_argument("--one-process-only", action="store_true",
                        help="only the scenarios that run in one process (the ratio of the two paths alone)")
    parser.add_argument("--no-processes", action="store_true", help="skip the second pass (processes for every one)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures as JSON")
    parser.add_argument("--force", action="store_true", help="--jobs beyond the usable CPUs")


def _log_frames(out: str) -> int:
    """Frames in a run folder's bus log (candump -L: one frame a line)."""
    try:
        with open(Path(out) / "bus.log", "rb") as fh:
            return sum(1 for _ in fh)
    except OSError:
        return 0


def _pass(files: list[Path], root: Path, *, jobs: int, processes: bool) -> dict:
    """One pass over ``files`` in ``root``: its figures."""
    from tools.testbench.suite import Case, run_suite

    cases = [Case(i, str(f), str(root / f"{i + 1:02d}-{f.stem}"), processes=processes) for i, f in enumerate(files)]
    t0 = time.perf_counter()
    results = [r for _c, r in run_suite(cases, jobs=jobs)]
    wall = time.perf_counter() - t0
    frames = sum(_log_frames(r.out) for r in results)
    runners = {name: sum(r.runner == name for r in results) for name in ("in-process", "processes")}
    return {"scenarios": len(results), "passed": sum(r.passed for r in results), "wall_s": round(wall, 2),
            "scenarios_per_s": round(len(results) / wall, 3), "frames": frames,
            "frames_per_s": round(frames / wall, 1), "runners": runners,
            "failed": sorted(r.name for r in results if not r.passed)}


def _line(label: str, fig: dict) -> str:
    return (f"  {label:<26} {fig['wall_s']:7.1f} s  {fig['scenarios_per_s']:6.3f} scenarios/s  "
            f"{fig['frames_per_s']:9.0f} frames/s  ({fig['frames']} frames; {fig['passed']}/{fig['scenarios']} passed; "
            f"{fig['runners']['in-process']} in one process, {fig['runners']['processes']} as processes)")


def run(args: argparse.Namespace) -> int:
    from tools.outputs import check_jobs
    from tools.testbench.library import resolve_paths
    from tools.testbench.runner import process_reason
    from tools.testbench.spec import load_test

    jobs = check_jobs(args.jobs, args.force)
    files = resolve_paths(args.paths)
    if args.one_process_only:
        files = [f for f in files if process_reason(load_test(f)) is None]
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="cdc-sil-bench-test-") as tmp:
        fig = {"jobs": jobs, "chosen": _pass(files, Path(tmp) / "chosen", jobs=jobs, processes=False)}
        if not args.no_processes:
            fig["processes"] = _pass(files, Path(tmp) / "processes", jobs=jobs, processes=True)
            fig["wall_ratio_processes_over_chosen"] = round(fig["processes"]["wall_s"] / fig["chosen"]["wall_s"], 2)
    load1 = os.getloadavg()
    fig.update(load_average_before_after=[round(load0[0], 2), round(load1[0], 2)], cores=os.cpu_count())
    what = "one-process scenarios" if args.one_process_only else ("given scenarios" if args.paths else "library")
    print(f"cdc-sil test on the {what} ({len(files)} scenarios, --jobs {jobs})")
    print(_line("as cdc-sil test chooses", fig["chosen"]))
    if "processes" in fig:
        print(_line("all as processes", fig["processes"]))
        print(f"  processes / chosen         {fig['wall_ratio_processes_over_chosen']:.2f} x the wall time")
    print(f"  load average               {load0[0]:.2f} before, {load1[0]:.2f} after ({os.cpu_count()} cores)")
    if args.json:
        args.json.write_text(json.dumps(fig, indent=1) + "\n", encoding="utf-8")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0 if all(fig[k]["passed"] == fig[k]["scenarios"] for k in ("chosen", "processes") if k in fig) else 1
