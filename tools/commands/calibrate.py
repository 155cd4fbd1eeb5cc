"""``cdc-sil calibrate``: build the classifier's transfer-function tables from the plant."""

from __future__ import annotations

import argparse
import sys
import time

HELP = "transfer-function tables of the road classifier from the plant model"
DESCRIPTION = (
    "Simulate roads of every ISO level A..H at every speed-band centre of the classifier "
    "(at least --runs roads per entry, hybrid control at the level's beta), measure the axle "
    "and body accelerometers with nominal noise, and write the per-band, per-level transfer "
    "functions H(f) as a versioned, checksummed JSON table file (default: the packaged "
    "ecu/data/transfer_tables_v1.json). Progress goes to stderr."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="FILE", default=None,
                        help="output file (default: the packaged ecu/data/transfer_tables_v1.json)")
    parser.add_argument("--runs", type=int, default=10, metavar="N",
                        help="simulated roads per (speed band, level) entry, >= 10 (default 10)")
    parser.add_argument("--jobs", type=int, default=2, metavar="N",
                        help="worker processes (default 2; at most the CPU count unless --force)")
    parser.add_argument("--road-m", type=float, default=400.0, metavar="M",
                        help="length of each simulated road in m (default 400)")
    parser.add_argument("--seed", type=int, default=20240143, help="base seed (default 20240143)")
    from tools.outputs import add_force_argument

    add_force_argument(parser, "overwrite an existing output file (the packaged tables too), and allow --jobs "
                               "above the CPU count")
    parser.add_argument("--sigma", type=float, default=0.05, metavar="MPS2",
                        help="accelerometer noise of the runs in m/s^2 (default 0.05)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tools.calibration.build import CalibrationSettings, calibrate
    from dbc.link.outfile import write_output_text
    from ecu.classifier.tables import DEFAULT_FILE, dumps_transfer_tables, load_transfer_tables
    from tools.errors import UsageError
    from tools.outputs import check_jobs, check_output_file

    if args.runs < 10:
        raise UsageError(f"--runs must be >= 10 (one raw PSD ratio is too noisy), got {args.runs}")
    check_jobs(args.jobs, args.force)
    out = Path(args.out) if args.out else Path(__file__).resolve().parents[2] / "ecu" / "data" / DEFAULT_FILE
    check_output_file(out, args.force)  # before hours of work, not after
    settings = CalibrationSettings(runs=args.runs, road_m=args.road_m, seed=args.seed,
                                   noise_sigma_mps2=args.sigma)
    t0 = time.monotonic()

    def progress(msg: str) -> None:
        print(f"calibrate: {msg} ({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)

    tables = calibrate(settings, jobs=args.jobs, progress=progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_output_text(out, dumps_transfer_tables(tables))
    load_transfer_tables(out)  # the file we wrote must load
    print(f"wrote {out} ({out.stat().st_size} bytes, {time.monotonic() - t0:.0f} s)")
    return 0
