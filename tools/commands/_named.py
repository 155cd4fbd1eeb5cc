"""Shared machinery of the subcommands that take a NAME (``bench NAME``, ``study NAME``).

Each name is a module ``<package>.<name>`` with ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; a module not built yet is left out of the listing.
"""

from __future__ import annotations

import argparse
import importlib
from types import ModuleType
from typing import Iterable


def load(package: str, name: str) -> ModuleType | None:
    """Import ``package.name``, or None when that module does not exist."""
    try:
        return importlib.import_module(f"{package}.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"{package}.{name}":
            raise
        return None


def add_named_subparsers(parser: argparse.ArgumentParser, package: str, names: Iterable[str],
                         dest: str) -> None:
    """One sub-parser per existing module; the chosen module's ``run`` lands in ``args._named_run``."""
    sub = parser.add_subparsers(dest=dest, metavar="NAME", required=True)
    for name in names:
        mod = load(package, name)
        if mod is None:
            continue
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.add_arguments(p)
        p.set_defaults(_named_run=mod.run)


def run_named(args: argparse.Namespace) -> int:
    return int(args._named_run(args) or 0)
