"""``cdc-sil busload``: worst-case bus load of the CAN matrix, bit stuffing counted."""

from __future__ import annotations

import argparse

HELP = "worst-case CAN bus load of the DBC (bit stuffing counted); exit 1 above --max-percent"
DESCRIPTION = (
    "Print the worst-case load of every periodic message of the DBC and the total, with the "
    "worst-case stuffed frame length 47 + 8n + floor((34 + 8n - 1)/4) bits (3-bit interframe "
    "space included) of a classic 11-bit frame with n data bytes, first without and then with a "
    "diagnostic tester attached (the diagnostic IDs at one frame per least frame gap). Exit "
    "status 1 if either total exceeds --max-percent."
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
    from dbc.busload import bus_load, format_table
    from tools.errors import UsageError

    if args.bitrate <= 0:
        raise UsageError(f"--bitrate must be > 0, got {args.bitrate}")
    if not 0 < args.max_percent <= 100:
        raise UsageError(f"--max-percent must be in (0, 100], got {args.max_percent}")
    db = load_database(args.dbc)
    loads = [("without a tester", bus_load(db, args.bitrate))]
    with_tester = bus_load(db, args.bitrate, tester=True)
    if len(with_tester.messages) != len(loads[0][1].messages):
        loads.append(("with a diagnostic tester attached", with_tester))
    worst = 0.0
    for k, (what, load) in enumerate(loads):
        if k:
            print()
        print(f"{what}:")
        print(format_table(load))
        worst = max(worst, load.percent)
    if worst > args.max_percent:
        print(f"FAIL: {worst:.2f} % exceeds the limit of {args.max_percent:g} %")
        return 1
    print(f"OK: within the limit of {args.max_percent:g} %")
    return 0
