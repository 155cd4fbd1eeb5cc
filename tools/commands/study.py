"""``cdc-sil study NAME``: the paper's tables and figures beside the paper's numbers.

Each study lives in ``tools/studies/<name>.py`` with ``HELP``, ``add_arguments(parser)``
and ``run(args) -> int``; the computation itself is pure code in ``plant``/``ecu`` or in
the study modules' compute halves.
"""

from __future__ import annotations

import argparse

from tools.commands._named import add_named_subparsers, run_named

HELP = "reproduce the paper's tables and figures: table3, table4, table5, table6, accuracy, tracking"
NAMES = ("table3", "table4", "table5", "table6", "accuracy", "tracking")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_named_subparsers(parser, "tools.studies", NAMES, dest="study_name")


def run(args: argparse.Namespace) -> int:
    return run_named(args)
