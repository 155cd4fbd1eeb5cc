"""``cdc-sil test PATH...``: run test scenarios, print their verdicts as they come, report for CI.

A test scenario is a scenario file with ``[expect]``, ``[[expect.signal]]`` and ``[[fault]]``
tables (docs/testbench.md). Each runs as ``cdc-sil run`` does in its own folder under
``--out``: a lockstep scenario whose faults are the plant's own runs in one process (as
``cdc-sil run --in-process``, the same bus log), the others as processes (hub, plant, ECU,
logger, and the injector or the tester); ``--processes`` takes the processes for every one.
Its verdicts come from its bus log. Without a
PATH the scenario library shipped with the package runs (``--list`` shows it); a PATH may
also name a library scenario (``class_c_50kmh``, ``examples/failing_comfort``).

Exit codes: 0 every check passed; 1 a check failed (or a scenario could not run); 2 bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "run test scenarios (expectations and faults in the scenario file), verdicts from the bus log, JUnit/HTML"
DESCRIPTION = __doc__.split("\n\n", 1)[1]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from tools.outputs import add_force_argument, default_out

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("paths", nargs="*", metavar="PATH",
                        help="scenario files, folders of them, or library names (default: the library)")
    parser.add_argument("--list", action="store_true", help="list the scenario library and exit")
    parser.add_argument("--out", metavar="DIR", default=str(default_out("test")),
                        help=f"output folder, one run folder per scenario (default {default_out('test')}); "
                             "refused if not empty, unless --force")
    add_force_argument(parser, "write into a non-empty --out folder, or over an existing --junit/--html file; "
                               "--jobs beyond the usable CPUs")
    parser.add_argument("--junit", metavar="FILE", help="write a JUnit XML report (GitLab, Jenkins, GitHub)")
    parser.add_argument("--html", metavar="FILE", help="write one self-contained HTML page (verdicts, plots)")
    parser.add_argument("--jobs", type=int, default=1, metavar="N",
                        help="scenarios in parallel on this machine (default 1; at most the usable CPUs)")
    parser.add_argument("--scheduler", metavar="ADDR",
                        help="run the scenarios on a Dask distributed scheduler (tcp://HOST:PORT), as the studies do")
    parser.add_argument("--processes", action="store_true",
                        help="run every scenario as processes (hub, plant, ECU, logger: the realistic path), "
                             "also those that would run in one process")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def run(args: argparse.Namespace) -> int:
    from tools.outputs import check_jobs, check_output_file, prepare_output_folder
    from tools.testbench.library import library_listing, resolve_paths
    from tools.testbench.spec import load_test
    from tools.testbench.suite import Case, run_suite

    if args.list:
        print(library_listing())
        return 0
    jobs = check_jobs(args.jobs, args.force)
    files = resolve_paths(args.paths)
    specs = [load_test(f) for f in files]  # every file checked before anything runs
    for report in (args.junit, args.html):
        if report:
            check_output_file(report, args.force)
    out = prepare_output_folder(args.out, args.force)
    width = len(str(len(specs)))
    cases = [Case(i, str(f), str(out / f"{i + 1:0{width}d}-{Path(f).stem}"), plots=bool(args.html),
                  processes=args.processes) for i, f in enumerate(files)]
    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    results = [None] * len(cases)
    for n, (case, result) in enumerate(run_suite(cases, jobs=jobs, scheduler=args.scheduler,
                                                 on_start=lambda where: progress and progress(
                                                     f"test: {len(cases)} scenario(s) on {where}")), 1):
        results[case.index] = result
        print(scenario_table(result, n, len(cases)), flush=True)
    print(totals_line(results))
    if args.junit:
        from tools.testbench.junit import write_junit

        print(f"  JUnit report: {write_junit(args.junit, results)}")
    if args.html:
        from tools.testbench.html import write_html

        print(f"  HTML report: {write_html(args.html, results)}")
    return 0 if all(r.passed for r in results) else 1


def scenario_table(result, n: int, total: int) -> str:
    """The lines of one finished scenario: a header, then one line per check."""
    state = "PASS" if result.passed else "FAIL"
    if result.expect_fail:
        state += " (expected to fail)" if result.passed else " (was expected to fail)"
    lines = [f"[{n}/{total}] {state}  {result.name}  ({result.wall_s:.1f} s, {result.runner})  {result.out}"]
    if result.error is not None:
        lines.append(f"    ERROR  {result.error}")
    if result.run_exit_code not in (None, 0):
        lines.append(f"    note   cdc-sil run exited {result.run_exit_code}: see {Path(result.out) / 'run_report.txt'}")
    for v in result.verdicts:
        mark = "pass" if v["passed"] else ("xfail" if result.expect_fail else "FAIL")
        measured = v["measured"]
        shown = f"{measured:.4g}" if isinstance(measured, float) else str(measured)
        where = f"  at {v['t_s']:.3f} s" + (f", {v['x_m']:.1f} m" if v["x_m"] is not None else "") \
            if v["t_s"] is not None else ""
        lines.append(f"    {mark:<5}  {v['check']:<34} {shown:>14}  {v['limit']}{where}")
    return "\n".join(lines)


def totals_line(results) -> str:
    checks = sum(len(r.verdicts) for r in results)
    failed = [r for r in results if not r.passed]
    bad = sum(len(r.failed_checks) for r in failed)
    return (f"test: {len(results)} scenario(s), {checks} check(s): "
            + ("all passed" if not failed else f"{len(failed)} scenario(s) failed ({bad} failed check(s))"))
