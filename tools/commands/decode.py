"""``cdc-sil decode LOG``: a CAN log decoded with the DBC into CSV."""

from __future__ import annotations

import argparse

HELP = "decode a CAN log (.log candump -L, .asc, .blf, ...) with the DBC into CSV"
DESCRIPTION = """\
Decode a CAN log with the DBC into CSV: a `timestamp` column (seconds, as in the log) and
one `Message.Signal` column per signal, one row per decoded frame. Cells of signals that
are not in a row's frame are empty (--fill: the last value of that signal). Physical values
are exact decimals (raw * factor + offset); value tables are kept as raw integers.

Frames with IDs not in the DBC, frames whose length is not the DBC's, remote/FD/error
frames and malformed lines are counted and reported on stderr (--raw keeps the first two
kinds as rows with `raw_id` and `raw_data`). `.log`/`.log.gz` files (candump -L, with or
without the trailing R/T) use a vectorised reader; other suffixes python-can's LogReader.
LOG '-' (standard input) or a pipe is read as candump -L text as it arrives, the CSV written
as it is decoded (to stdout by default):

    candump -L can0 | cdc-sil decode - > can0.csv

A log that ended early (cut mid-line, a .gz or .blf cut short, an .asc without its End
TriggerBlock, a .blf its writer never closed) is decoded up to its last whole frame, with a
warning that says so and how many frames were read.
Exit code: 0 on success, 2 when the log or the DBC cannot be read (or, with --strict, on
the first malformed line or a log that ended early).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("log", metavar="LOG",
                        help="the log to decode; '-' or a pipe: candump -L text from standard input "
                             "(candump -L can0 | cdc-sil decode -)")
    parser.add_argument("--dbc", metavar="PATH",
                        help="DBC file (default: the project's dbc/suspension.dbc)")
    parser.add_argument("--out", "-o", metavar="FILE.csv",
                        help="CSV output, '-' for stdout (default: LOG with suffix .csv; stdout "
                             "when LOG is '-')")
    parser.add_argument("--message", "-m", metavar="NAME",
                        help="decode only this message (rows of its frames only)")
    parser.add_argument("--fill", action="store_true",
                        help="forward-fill every cell with the last value of its signal "
                             "(default: empty cells for signals not in the row's frame)")
    parser.add_argument("--raw", action="store_true",
                        help="keep unknown-ID and wrong-length frames as rows with raw_id "
                             "and raw_data columns")
    parser.add_argument("--strict", action="store_true",
                        help="stop with an error at the first malformed line, and fail on a log that ended "
                             "early (default: a warning saying how many frames were read)")
    parser.add_argument("--jobs", "-j", type=int, default=1, metavar="N",
                        help="worker processes for .log files (default 1; 2 helps on an "
                             "otherwise idle multi-core machine; --fill always uses 1)")
    parser.add_argument("--quiet", "-q", action="store_true",
                        help="no progress and no summary line on stderr (problems still)")
    from tools.outputs import add_force_argument

    add_force_argument(parser, "overwrite an existing output file, and allow --jobs above the CPU count")


def _load_db(path: str | None):
    """The project's DBC, or ``path`` (strict cantools load, one-line DatabaseLoadError)."""
    from dbc import load_database

    return load_database(path)


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from dbc.link.outfile import open_output
    from tools.errors import CliError
    from tools.outputs import check_jobs, check_output_file
    from tools.logs.decode import LogReadError, decode_log, stderr_progress
    from tools.logs.paths import STDIN, check_log_path, is_stream

    check_jobs(args.jobs, args.force)  # never more processes than CPUs, unless --force
    log = check_log_path(args.log, CliError, streams=True)
    live = is_stream(args.log)
    db = _load_db(args.dbc)
    if args.out == "-" or (args.out is None and args.log == STDIN):
        out = sys.stdout.buffer
    else:
        out = Path(args.out) if args.out else log.with_suffix(".csv")
        if args.log != STDIN and out.resolve() == log.resolve():
            raise CliError(f"{out}: the output would overwrite the log")
        check_output_file(out, args.force)
    big = not live and log.stat().st_size >= 32 * 1024 * 1024
    progress = stderr_progress() if big and not args.quiet else None
    # opened here, never through a link (the check above is no guard against one planted since)
    sink = out if out is sys.stdout.buffer else open_output(out, "wb")
    try:
        stats = decode_log(log, sink, db, message=args.message, fill=args.fill,
                           keep_raw=args.raw, strict=args.strict, jobs=args.jobs,
                           progress=progress)
    except LogReadError as exc:
        raise CliError(str(exc)) from exc
    finally:
        if sink is not sys.stdout.buffer:
            sink.close()
    lines = stats.report_lines()
    first, problems = lines[0], lines[1:]
    if not args.quiet:
        where = "stdout" if out is sys.stdout.buffer else str(out)
        print(f"decode: {first} -> {where}", file=sys.stderr)
    for line in problems:
        print(f"decode: {line}", file=sys.stderr)
    if stats.frames == 0:
        print(f"decode: {log} holds no frames", file=sys.stderr)
    return 0
