"""``cdc-sil study NAME``: the paper's tables and figures beside the paper's numbers.

Each study lives in ``tools/studies/<name>.py`` with ``HELP``, ``add_arguments(parser)``
and ``run(args) -> int``; the computation itself is pure code in ``plant``/``ecu`` or in
the study modules' compute halves.
"""

from __future__ import annotations

import argparse

from tools.commands._named import add_named_subparsers, run_named
from tools.outputs import OUTPUT_RULE, add_force_argument, check_jobs, prepare_output_folder

HELP = "reproduce the paper's tables and figures: table3, table4, table5, table6, accuracy, tracking"
NAMES = ("table3", "table4", "table5", "table6", "accuracy", "tracking")


def _shared_arguments(parser: argparse.ArgumentParser) -> None:
    add_force_argument(parser)
    parser.epilog = OUTPUT_RULE


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_named_subparsers(parser, "tools.studies", NAMES, dest="study_name", extra=_shared_arguments)


def run(args: argparse.Namespace) -> int:
    # the output rule of every command (tools.outputs): a study writes its --out folder, which
    # must be new or empty unless --force, and runs at most one job per usable CPU unless --force
    if getattr(args, "jobs", None) is not None:
        check_jobs(args.jobs, args.force)
    if getattr(args, "out", None) is not None:
        prepare_output_folder(args.out, args.force)
    return run_named(args)
