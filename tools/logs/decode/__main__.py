"""``python -m tools.logs.decode``: decode throughput benchmark and synthetic logs.

    python -m tools.logs.decode --make-log big.log --frames 1000000 [--dbc PATH]
    python -m tools.logs.decode --bench big.log [--dbc PATH]
"""

from __future__ import annotations

import argparse
import json
import sys

from tools.errors import add_debug_argument, run_entry_point


def _dbc_path(arg: str | None) -> str:
    if arg:
        return arg
    from dbc import default_dbc_path

    return default_dbc_path()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.logs.decode", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--bench", metavar="LOG", help="time our decode and `cantools decode` on LOG")
    g.add_argument("--make-log", metavar="LOG", help="write a synthetic python-can .log")
    p.add_argument("--frames", type=int, default=1_000_000, help="frames for --make-log")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dbc", help="DBC file (default: the package's dbc/suspension.dbc)")
    add_debug_argument(p)
    args = p.parse_args(argv)
    return run_entry_point("python -m tools.logs.decode", lambda: _run(args), debug=args.debug)


def _run(args: argparse.Namespace) -> int:
    dbc_path = _dbc_path(args.dbc)
    if args.make_log:
        import cantools

        from tools.logs.decode.bench import write_synthetic_log

        db = cantools.database.load_file(dbc_path, strict=True)
        n = write_synthetic_log(args.make_log, db, args.frames, seed=args.seed)
        print(f"wrote {n} frames to {args.make_log}", file=sys.stderr)
        return 0
    from tools.logs.decode.bench import measure_decode_throughput

    r = measure_decode_throughput(args.bench, dbc_path)
    print(f"decode {r['frames']} frames: ours {r['ours_frames_per_s']:,.0f} frames/s "
          f"({r['ours_s']:.2f} s wall, {r['ours_cpu_s']:.2f} s CPU; as a process "
          f"{r['ours_cli_frames_per_s']:,.0f} frames/s), cantools decode "
          f"{r['cantools_frames_per_s']:,.0f} frames/s ({r['cantools_s']:.2f} s wall, "
          f"{r['cantools_cpu_s']:.2f} s CPU): ratio {r['ratio']:.1f}x wall, "
          f"{r['ratio_cpu']:.1f}x CPU, {r['ratio_cli']:.1f}x as processes")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
