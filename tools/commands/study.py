"""``cdc-sil study NAME``: the paper's tables and figures beside the paper's numbers.

Each study lives in ``tools/studies/<name>.py`` with ``HELP``, ``add_arguments(parser)``
and ``run(args) -> int``; the computation itself is pure code in ``plant``/``ecu``.
"""

from __future__ import annotations

import argparse
import importlib

HELP = "reproduce the paper's tables and figures: table3, table4, table5, table6, accuracy"
NAMES = ("table3", "table4", "table5", "table6", "accuracy")


def _load(name: str):
    try:
        return importlib.import_module(f"tools.studies.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"tools.studies.{name}":
            raise
        return None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="study_name", metavar="NAME", required=True)
    for name in NAMES:
        mod = _load(name)
        if mod is None:
            continue
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.add_arguments(p)
        p.set_defaults(_study_run=mod.run)


def run(args: argparse.Namespace) -> int:
    return int(args._study_run(args) or 0)
