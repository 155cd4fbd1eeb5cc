"""Errors raised by the command line layer, and tools' face of the one entry-point policy.

Every entry point (``cdc-sil``; ``python -m plant`` and ``python -m ecu``; ``python -m
tools.hub``; the run's logger and the fault injector processes; ``python -m
tools.logs.decode``) runs its work under :func:`dbc.link.command.guarded`: an error of
:func:`expected_errors` becomes one line ``PROG: error: MESSAGE`` on stderr and exit code
:data:`EXIT_ERROR`; with ``--debug`` (:func:`add_debug_argument`) the traceback is shown
instead; Ctrl-C exits with :data:`EXIT_INTERRUPTED`. The policy lives with the node runtime
so that the nodes' own mains reach it without importing ``tools``; the functions here add
the errors of the command line and of both nodes.
"""

from __future__ import annotations

import argparse
from typing import Callable

from dbc.link.command import EXIT_ERROR, EXIT_INTERRUPTED, add_debug_argument, guarded, node_main, one_line

__all__ = ["CliError", "UsageError", "EXIT_ERROR", "EXIT_INTERRUPTED", "expected_errors", "one_line",
           "add_debug_argument", "run_entry_point", "module_main"]


class CliError(Exception):
    """Bad command-line input: reported as one line and a non-zero exit."""


class UsageError(CliError, ValueError):
    """An argument value that is out of range or inconsistent with another."""


def _package_errors() -> tuple[type[BaseException], ...]:
    from ecu.errors import EcuError
    from plant.errors import PlantError

    return (CliError, PlantError, EcuError)


def expected_errors() -> tuple[type[BaseException], ...]:
    """The exception classes an entry point reports as one line (the packages' base errors,
    ``OSError``, ``ValueError`` and python-can's ``CanError``)."""
    from dbc.link.command import expected_errors as runtime_errors

    return runtime_errors(*_package_errors())


def run_entry_point(prog: str, work: Callable[[], int | None], *, debug: bool = False,
                    interrupted_prog: str | None = None) -> int:
    """Run ``work()`` under the entry-point policy (see the module doc); its exit code.

    Parameters
    ----------
    prog : str
        Prefix of the error line (``cdc-sil run``, ``logger`` ...).
    work : callable
        The entry point's body; returns an exit code (None counts as 0).
    debug : bool
        Re-raise expected errors (the traceback) instead of the one-line report.
    interrupted_prog : str, optional
        Prefix of the "interrupted" line (default ``prog``).
    """
    return guarded(prog, work, expected=expected_errors(), debug=debug, interrupted_prog=interrupted_prog)


def module_main(argv, *, prog: str, description: str,
                add_arguments: Callable[[argparse.ArgumentParser], None],
                run: Callable[[argparse.Namespace], int | None], name: str) -> int:
    """``main(argv)`` of a ``python -m`` process of ``tools``: its parser (with ``--debug``),
    then ``run(args)`` under the policy with ``name`` as the error line's prefix."""
    return node_main(prog, description, add_arguments, run, argv, expected=_package_errors(), name=name)
