"""``cdc-sil bench NAME``: benchmarks that print their figures (plant, bus, ecu, sil, study).

Each benchmark lives in ``tools/benchmarks/<name>.py`` with ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib

HELP = "benchmarks that print measured figures: plant, bus, ecu, sil, study"
NAMES = ("plant", "bus", "ecu", "sil", "study")


def _load(name: str):
    try:
        return importlib.import_module(f"tools.benchmarks.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"tools.benchmarks.{name}":
            raise
        return None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench_name", metavar="NAME", required=True)
    for name in NAMES:
        mod = _load(name)
        if mod is None:
            continue
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.add_arguments(p)
        p.set_defaults(_bench_run=mod.run)


def run(args: argparse.Namespace) -> int:
    return int(args._bench_run(args) or 0)
