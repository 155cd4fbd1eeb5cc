"""``cdc-sil``: one console script, one module per subcommand under :mod:`tools.commands`.

Each subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``; heavy imports live inside ``run`` so ``--help`` stays fast.
Errors follow the entry-point policy of :mod:`tools.errors`: the project's packages' errors,
``OSError`` and ``ValueError`` become one line on stderr and exit code 2 (a failed check is
1); ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from tools.errors import add_debug_argument, run_entry_point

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
    "diag": "diag",
    "test": "test",
}


def _load(name: str):
    return importlib.import_module(f"tools.commands.{SUBCOMMANDS[name]}")


def _available() -> dict[str, object]:
    """Every subcommand's module, by subcommand name."""
    return {name: _load(name) for name in SUBCOMMANDS}


def _selected(argv: Sequence[str]) -> str | None:
    """The subcommand named in argv (the first token that is one), or None."""
    for tok in argv:
        if tok in SUBCOMMANDS:
            return tok
        if not tok.startswith("-"):
            return None
    return None


def version_line() -> str:
    """``cdc-sil VERSION`` (the installed distribution's), with python-can's and cantools' versions."""
    from importlib import metadata

    def ver(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    return f"cdc-sil {ver('cdc-sil')} (python-can {ver('python-can')}, cantools {ver('cantools')})"


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``selected`` only that subcommand's module is imported (fast start-up),
    without it every module is imported for the listing."""
    from tools.outputs import OUTPUT_RULE

    parser = argparse.ArgumentParser(
        prog="cdc-sil",
        description="CAN-bus software-in-the-loop emulator for a road-adaptive semi-active "
        "suspension ECU (half-car plant, fixed-point ECU, SIL hub).",
        epilog=OUTPUT_RULE,
    )
    add_debug_argument(parser)
    parser.add_argument("--version", action="version", version=version_line())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    mods = {selected: _load(selected)} if selected is not None else _available()
    for name, mod in mods.items():
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        add_debug_argument(p, default=argparse.SUPPRESS)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


#: options whose value is a string of bus options (``--ecu-bus "-i slcan -c /dev/ttyACM0"``)
OPTION_STRING_FLAGS = ("--plant-bus", "--ecu-bus", "--logger-bus", "--bridge-bus")


def join_option_strings(argv: Sequence[str]) -> list[str]:
    """``--ecu-bus "-i slcan ..."`` -> ``--ecu-bus=-i slcan ...``: argparse takes a value that
    starts with a known option (``-i``) for that option and says "expected one argument"."""
    out: list[str] = []
    it = iter(argv)
    for tok in it:
        if tok == "--":
            out.append(tok)
            out.extend(it)
            break
        if tok in OPTION_STRING_FLAGS:
            value = next(it, None)
            out.append(tok if value is None else f"{tok}={value}")
            continue
        out.append(tok)
    return out


#: subcommands whose process needs python-can's MF4 support only for an ``.mf4`` path it is given
MF4_ONLY_BY_PATH = ("run",)


def main(argv: Sequence[str] | None = None) -> int:
    own_process = argv is None
    argv = join_option_strings(sys.argv[1:] if argv is None else argv)
    selected = _selected(argv)
    if own_process and selected in MF4_ONLY_BY_PATH and "can" not in sys.modules \
            and not any(tok.lower().endswith(".mf4") for tok in argv):
        # a run that logs no MF4 never needs asammdf, which python-can imports at ``import
        # can`` (with pandas: 0.8 s of every run's start here, tools/sil/child.py)
        from tools.sil.child import skip_unused_log_libraries

        skip_unused_log_libraries()
    parser = build_parser(selected)
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    return run_entry_point(f"cdc-sil {args.command}", lambda: args._run(args), debug=args.debug,
                           interrupted_prog="cdc-sil")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
