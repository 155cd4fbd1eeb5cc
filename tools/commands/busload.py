"""``cdc-sil busload``: worst-case bus load of the CAN matrix, bit stuffing counted."""

from __future__ import annotations

import argparse

HELP = "worst-case CAN bus load of the DBC (bit stuffing counted); exit 1 above --max-percent"
DESCRIPTION = (
    "Print the worst-case load of every periodic message of the DBC and the total, with the "
    "worst-case stuffed frame length 47 + 8n + floor((34 + 8n - 1)/4) bits (3-bit interframe "
    "space included) of a classic 11-bit frame with n data bytes, first without and then with a "
    "diagnostic tester attached (the diagnostic IDs at one frame per least frame gap). A variant "
    "message sent instead of another when its option is on (the SecOC command, "
    "ECU_DamperCmdSecured, with --secoc-key) is its own configuration: its total is printed too, "
    "and the worst configuration is checked. Exit status 1 if a total exceeds --max-percent."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bitrate", type=int, default=500_000, metavar="BIT/S",
                        help="nominal bit rate (default: 500000)")
    parser.add_argument("--dbc", metavar="PATH", default=None,
                        help="DBC file (default: the packaged suspension.dbc)")
    parser.add_argument("--max-percent", type=float, default=50.0, metavar="PERCENT",
                        help="fail (exit 1) above this total load (default: 50)")


def run(args: argparse.Namespace) -> int:
    from dbc import load_database
    from dbc.busload import bus_loads, format_table, replaced_by
    from tools.errors import UsageError

    if args.bitrate <= 0:
        raise UsageError(f"--bitrate must be > 0, got {args.bitrate}")
    if not 0 < args.max_percent <= 100:
        raise UsageError(f"--max-percent must be in (0, 100], got {args.max_percent}")
    db = load_database(args.dbc)
    variants = replaced_by(db)
    sections = [("without a tester", bus_loads(db, args.bitrate))]
    with_tester = bus_loads(db, args.bitrate, tester=True)
    if len(with_tester["default"].messages) != len(sections[0][1]["default"].messages):
        sections.append(("with a diagnostic tester attached", with_tester))
    worst_name, worst = "", None
    for k, (what, loads) in enumerate(sections):
        if k:
            print()
        print(f"{what}:")
        print(format_table(loads["default"]))
        for name, load in loads.items():
            if name != "default":
                print(f"with {name} instead of {variants[name]}: {load.percent:.2f} % "
                      f"({load.bits_per_s:.0f} bit/s)")
            if worst is None or load.percent > worst.percent:
                worst_name = " and ".join(([] if name == "default" else [f"with {name}"]) + ([what] if k else []))
                worst = load
    where = f" ({worst_name})" if worst_name else ""
    if worst.percent > args.max_percent:
        print(f"FAIL: {worst.percent:.2f} %{where} exceeds the limit of {args.max_percent:g} %")
        return 1
    tail = f", {worst_name}" if worst_name else ""
    print(f"OK: every configuration within the limit of {args.max_percent:g} % (worst {worst.percent:.2f} %{tail})")
    return 0
