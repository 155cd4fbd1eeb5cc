"""``cdc-sil replay LOG``: the ECU logic over a recorded log, as fast as it runs, decisions out."""

from __future__ import annotations

import argparse

HELP = "run the ECU logic over a recorded CAN log (.log, .asc, .blf), write its decisions, compare"
#: with --progress auto, off a terminal, logs at least this large show progress [bytes]
PROGRESS_MIN_BYTES = 32 << 20
DESCRIPTION = """\
Replay a recorded CAN log through the ECU app, as fast as possible, exactly as the lockstep
ECU node drives it: one app step per valid PLANT_AccelAxle (right length, correct E2E CRC)
with the frames received since the previous step, time = the plant's cycle counter
(unwrapped) x the cycle. The ECU's own frames in the log are not fed back.

Writes one CSV row per ECU_DamperCmd (t_ns, cycle_echo, currents in mA, cmd_status bits) and
per ECU_Status (road level, classifier_error_q6, log_gd_q10, beta_q7, fault_bits and the
fault counters of the same step), raw DBC integers.

--compare (the default when the log holds ECU frames) checks that the ECU frames produced
are byte-identical, in order, to those in the log, and reports the first difference. It
compares the interval the plant covered (from the first to the last plant frame of the log,
and the ECU's answers to it) and says so: ECU frames logged before the plant's first frame or
after its last (a recording made by hand: the ECU starting before the plant, or going on to
failsafe on wall-clock time after the plant stopped) are counted, not compared.
Steps a live node took on wall-clock time (plant lost, realtime mode) are not in a log and
show up as differences. A log that ended early (cut mid-line, a .gz or .blf cut short, an
.asc without its End TriggerBlock) is replayed to its last whole frame with a warning saying
how many frames were read (--strict: an error). Exit code: 0 on success, 1 when the
comparison fails, 2 when the log, config or tables cannot be read (a malformed line is named
by its line number; with --strict, a log that ended early).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("log", metavar="LOG", help="the log (.log candump -L, .log.gz, .asc, .blf, ...)")
    parser.add_argument("--out", "-o", metavar="FILE.csv",
                        help="decisions CSV, '-' for stdout (default: LOG with suffix .decisions.csv)")
    parser.add_argument("--compare", action=argparse.BooleanOptionalAction, default=None,
                        help="compare produced and logged ECU frames (default: on when the log "
                             "holds ECU frames)")
    parser.add_argument("--config", metavar="ECU.toml", help="ECU configuration TOML (keys = EcuConfig fields)")
    parser.add_argument("--tables", metavar="FILE", help="transfer-function table file (default: packaged)")
    parser.add_argument("--summary-json", metavar="FILE", help="also write the counts as JSON here")
    parser.add_argument("--strict", action="store_true",
                        help="fail (exit 2) on a log that ended early (default: replay it to its last whole "
                             "frame and say so)")
    parser.add_argument("--progress", choices=("auto", "always", "never"), default="auto",
                        help="progress on stderr, as cdc-sil run shows it: auto (default) on a terminal or "
                             f"for logs of {PROGRESS_MIN_BYTES >> 20} MiB and more, always, never")
    parser.add_argument("--quiet", "-q", action="store_true", help="no summary or progress on stderr (errors still)")
    from tools.outputs import add_force_argument

    add_force_argument(parser, "overwrite existing output files (--out, --summary-json)")


def _progress(args, log: str):
    """The progress callback for ``replay_log`` (``dbc.link.progress.ProgressLine``), or None."""
    import os
    import sys

    from dbc.link.progress import ProgressLine

    if args.quiet or args.progress == "never":
        return None, lambda: None
    if args.progress == "auto" and not sys.stderr.isatty() and os.path.getsize(log) < PROGRESS_MIN_BYTES:
        return None, lambda: None
    line = ProgressLine(mode="auto")

    def show(frames: int, fraction: float | None, sim_s: float) -> None:
        pct = f"{100 * fraction:5.1f}% " if fraction is not None else ""
        count = f"{frames / 1e6:.2f} M" if frames >= 1_000_000 else f"{frames:,}"
        line.update(f"replay: {pct}{count} frames, {sim_s:.1f} s simulated", fraction)

    return show, line.end_line


def build_app(config_path: str | None, tables_path: str | None):
    """The ECU app the node would run with the same ``--config`` and ``--tables``."""
    from ecu.app import EcuApp
    from ecu.config import EcuConfig, load_ecu_config
    from ecu.classifier.tables import load_transfer_tables

    config = load_ecu_config(config_path) if config_path else EcuConfig()
    return EcuApp(config, load_transfer_tables(tables_path))


def _default_out(log: str) -> str:
    from pathlib import Path

    p = Path(log)
    name = p.name
    for suffix in (".gz", ".log", ".asc", ".blf", ".csv", ".trc", ".mf4", ".db"):
        if name.lower().endswith(suffix):
            name = name[: -len(suffix)]
    return str(p.with_name(name + ".decisions.csv"))


def run(args: argparse.Namespace) -> int:
    import contextlib
    import json
    import sys

    from dbc.link.outfile import open_output, write_output_text
    from tools.errors import CliError
    from tools.logs.paths import check_log_path
    from tools.logs.replay import ReplayError, replay_log
    from tools.outputs import check_output_file

    check_log_path(args.log, CliError)
    app = build_app(args.config, args.tables)
    out_path = args.out if args.out is not None else _default_out(args.log)
    for p in (out_path, args.summary_json):
        if p is not None and p != "-":
            check_output_file(p, args.force)  # before the work, not after it
    explicit = args.compare is True
    with contextlib.ExitStack() as stack:
        if out_path == "-":
            out = sys.stdout
        else:
            out = stack.enter_context(open_output(out_path, "w", newline="\n"))
        progress, end_progress = _progress(args, args.log)
        try:
            res = replay_log(args.log, app, decisions=out, compare=args.compare is not False,
                             strict=args.strict, progress=progress)
        except ReplayError as exc:
            raise CliError(str(exc)) from None
        finally:
            end_progress()
    compared = args.compare is not False and (explicit or res.ecu_frames_logged > 0)
    if args.summary_json:
        doc = res.summary()
        doc["compared"] = compared
        doc["identical"] = res.identical if compared else None
        write_output_text(args.summary_json, json.dumps(doc, indent=2) + "\n")
    if not args.quiet:
        skipped = "".join(f", {v} {k} frames skipped" for k, v in res.skipped.items())
        print(f"replay: {res.frames_read} frames ({res.steps} ECU steps, {res.sim_time_s:.3f} s simulated) "
              f"in {res.wall_s:.3f} s: {res.frames_per_s:,.0f} frames/s; {res.decisions} decision rows "
              f"-> {out_path}{skipped}", file=sys.stderr)
    if res.ended_early:  # said even with --quiet: half a log is not a whole one
        print(f"replay: warning: the file ended early ({'; '.join(res.ended_early)}): {res.frames_read} frames "
              "read (--strict makes this an error)", file=sys.stderr)
    if not compared:
        return 0
    ok = res.identical
    if not args.quiet or not ok:
        verdict = "identical" if ok else "MISMATCH"
        compared_n = res.ecu_frames_logged - res.ecu_frames_outside
        print(f"replay: compare {verdict}: {res.matches} of {compared_n} logged ECU frames "
              f"reproduced ({res.ecu_frames_replayed} replayed, {res.mismatches} differ)", file=sys.stderr)
    if not args.quiet or not ok or res.ecu_frames_outside or res.replayed_after_cut:
        print(f"replay: {res.interval_text()}", file=sys.stderr)
        if res.first_mismatch is not None:
            print(f"replay: {res.first_mismatch.describe()}", file=sys.stderr)
    return 0 if ok else 1
