"""``cdc-sil``: one console script, one module per subcommand under :mod:`tools.commands`.

Each subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``; heavy imports live inside ``run`` so ``--help`` stays fast.
Errors of the project's packages, ``OSError`` and ``ValueError`` become one line on stderr
and exit code 2 (1 for a failed check); ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

#: subcommand name -> module under tools.commands
SUBCOMMANDS: dict[str, str] = {
    "run": "run",
    "plant": "plant_node",
    "ecu": "ecu_node",
    "bus": "bus",
    "replay": "replay",
    "decode": "decode",
    "calibrate": "calibrate",
    "study": "study",
    "busload": "busload",
    "budget": "budget",
    "bench": "bench",
    "fuzz": "fuzz",
}


def _available() -> dict[str, object]:
    mods = {}
    for name, modname in SUBCOMMANDS.items():
        try:
            mods[name] = importlib.import_module(f"tools.commands.{modname}")
        except ModuleNotFoundError as exc:  # a subcommand not built yet
            if exc.name != f"tools.commands.{modname}":
                raise
    return mods


def _selected(argv: Sequence[str]) -> str | None:
    """The subcommand named in argv (the first token that is one), or None."""
    for tok in argv:
        if tok in SUBCOMMANDS:
            return tok
        if not tok.startswith("-"):
            return None
    return None


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``selected`` only that subcommand's module is imported (fast start-up),
    without it every module is imported for the listing."""
    parser = argparse.ArgumentParser(
        prog="cdc-sil",
        description="CAN-bus software-in-the-loop emulator for a road-adaptive semi-active "
        "suspension ECU (half-car plant, fixed-point ECU, SIL hub).",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    if selected is not None:
        mods = {selected: importlib.import_module(f"tools.commands.{SUBCOMMANDS[selected]}")}
    else:
        mods = _available()
    for name, mod in mods.items():
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks on errors")
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _expected_errors() -> tuple[type[BaseException], ...]:
    from dbc.errors import DbcError
    from ecu.errors import EcuError
    from plant.errors import PlantError
    from tools.errors import CliError

    errs: list[type[BaseException]] = [CliError, PlantError, EcuError, DbcError, OSError, ValueError]
    try:
        import can

        errs.append(can.CanError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(errs)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_selected(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("cdc-sil: interrupted", file=sys.stderr)
        return 130
    except _expected_errors() as exc:
        if args.debug:
            raise
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"cdc-sil {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
