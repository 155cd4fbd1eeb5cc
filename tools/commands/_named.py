"""Shared machinery of the subcommands that take a NAME (``bench NAME``, ``study NAME``).

Each name is a module ``<package>.<name>`` with ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
from types import ModuleType
from typing import Callable, Iterable


def load(package: str, name: str) -> ModuleType:
    """Import ``package.name``."""
    return importlib.import_module(f"{package}.{name}")


def add_named_subparsers(parser: argparse.ArgumentParser, package: str, names: Iterable[str],
                         dest: str, extra: Callable[[argparse.ArgumentParser], None] | None = None) -> None:
    """One sub-parser per module; the chosen module's ``run`` lands in ``args._named_run``.

    ``extra``, when given, adds the arguments every sub-command shares (after the module's own).
    """
    sub = parser.add_subparsers(dest=dest, metavar="NAME", required=True)
    for name in names:
        mod = load(package, name)
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.add_arguments(p)
        if extra is not None:
            extra(p)
        p.set_defaults(_named_run=mod.run)


def run_named(args: argparse.Namespace) -> int:
    return int(args._named_run(args) or 0)
