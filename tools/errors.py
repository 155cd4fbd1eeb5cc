"""Errors raised by the command line layer, and the one error policy of every entry point.

Every entry point (``cdc-sil`` and, through it, ``python -m plant``, ``python -m ecu`` and
``python -m tools.hub``; the run's logger and the fault injector processes; ``python -m
tools.logs.decode``) runs its work through :func:`run_entry_point`: an error of
:func:`expected_errors` (bad input, an unreadable file, a bus that cannot be opened) becomes
one line ``PROG: error: MESSAGE`` on stderr and exit code :data:`EXIT_ERROR`; with
``--debug`` (:func:`add_debug_argument`) the traceback is shown instead; Ctrl-C exits with
:data:`EXIT_INTERRUPTED`. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable

#: exit code of an entry point stopped by bad input (argparse's own usage errors use it too)
EXIT_ERROR = 2
#: exit code of an entry point stopped by Ctrl-C (128 + SIGINT, as a shell reports it)
EXIT_INTERRUPTED = 130


class CliError(Exception):
    """Bad command-line input: reported as one line and a non-zero exit."""


class UsageError(CliError, ValueError):
    """An argument value that is out of range or inconsistent with another."""


def expected_errors() -> tuple[type[BaseException], ...]:
    """The exception classes an entry point reports as one line (the packages' base errors,
    ``OSError``, ``ValueError`` and python-can's ``CanError``)."""
    from dbc.errors import DbcError
    from ecu.errors import EcuError
    from plant.errors import PlantError

    errs: list[type[BaseException]] = [CliError, PlantError, EcuError, DbcError, OSError, ValueError]
    try:
        import can

        errs.append(can.CanError)
    except ImportError:  # pragma: no cover - python-can is a dependency
        pass
    return tuple(errs)


def one_line(exc: BaseException) -> str:
    """The first line of the error's message (its class name when it has none)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def add_debug_argument(parser: argparse.ArgumentParser, **kwargs) -> None:
    """``--debug``: show the traceback instead of the one-line error."""
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors", **kwargs)


def run_entry_point(prog: str, work: Callable[[], int | None], *, debug: bool = False,
                    interrupted_prog: str | None = None) -> int:
    """Run ``work()`` under the error policy of the module docstring; its exit code.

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
    try:
        return int(work() or 0)
    except KeyboardInterrupt:
        print(f"{interrupted_prog or prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except expected_errors() as exc:
        if debug:
            raise
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR


def module_main(argv, *, prog: str, description: str,
                add_arguments: Callable[[argparse.ArgumentParser], None],
                run: Callable[[argparse.Namespace], int | None], name: str) -> int:
    """``main(argv)`` of a ``python -m`` process: its parser (with ``--debug``), then ``run(args)``
    under :func:`run_entry_point` with ``name`` as the error line's prefix."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_arguments(parser)
    add_debug_argument(parser)
    args = parser.parse_args(argv)
    return run_entry_point(name, lambda: run(args), debug=args.debug)
