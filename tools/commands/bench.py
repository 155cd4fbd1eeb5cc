"""``cdc-sil bench NAME``: benchmarks that print their figures (plant, bus, ecu, sil, study, tracking, test).

Each benchmark lives in ``tools/benchmarks/<name>.py`` with ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse

from tools.commands._named import add_named_subparsers, run_named

HELP = "benchmarks that print measured figures: plant, bus, ecu, sil, study, tracking, test"
NAMES = ("plant", "bus", "ecu", "sil", "study", "tracking", "test")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_named_subparsers(parser, "tools.benchmarks", NAMES, dest="bench_name")


def run(args: argparse.Namespace) -> int:
    return run_named(args)
