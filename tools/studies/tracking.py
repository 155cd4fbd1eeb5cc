"""``cdc-sil study tracking``: is the ECU's confirmed road level right while it drives?

Drives of several segments (:mod:`tools.studies.drives`: the plant on a generated road, the
ECU's fused classifier fed cycle by cycle, no bus), each scored by distance with
:func:`tools.verdicts.tracking.track_levels`, the function ``cdc-sil run`` scores its bus log
with. One line per kind of road, each over ``--seeds`` roads (road and noise drawn from the
root seed and the line's key):

- ``builtin``: the built-in scenario's road (B-D-C-E-A at 70/50/90/45/100 km/h, 2.5 m/s^2 ramps);
- ``stationary-X``: one 1000 m road of class X at 50 and 90 km/h, Gd(n0) drawn log-uniformly
  at least 0.15 decades inside the class (what the false-switch target is about);
- ``boundary-BC``, ``boundary-DE``: roads alternating 300 m on either side of the B/C or D/E
  boundary, 0.07 decades inside each class;
- ``short-E-in-C``: 80 m of E (shorter than a window) between 400 m stretches of C;
- ``ramp-B-D``: B at 100 km/h into D at 40 km/h, braking at 1 m/s^2 across the change.

Figures per line: share of distance on the correct level, median change delay [m] ("never"
counts as longer than any), changes never shown, false switches per km, share unknown, and
the settled-window accuracy (windows whose whole road was one level: the paper's score), each
as the mean over seeds with a 95 % Student-t interval (delays: pooled median and the range of
the per-seed medians). Root seeds 1001 and 1002 tune the classifier
(:mod:`tools.studies.seeds`) and are refused here.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

HELP = "level tracking by distance on multi-segment drives (built-in road, boundaries, short segments, ramps)"
DESCRIPTION = __doc__

#: Targets (docs/model.md#tracking).
TARGET_BUILTIN_CORRECT = 0.75
TARGET_BUILTIN_MEDIAN_DELAY_M = 80.0
TARGET_STATIONARY_SETTLED = 0.97
TARGET_STATIONARY_FALSE_PER_KM = 0.5
#: How far inside its class a "stationary" road lies at least [decades].
STATIONARY_INSIDE_DEC = 0.15
#: How far inside each class a boundary road lies [decades].
BOUNDARY_INSIDE_DEC = 0.07
LETTERS = "ABCDEFGH"


@dataclass(frozen=True)
class Line:
    """One line of the study: a name and the drive spec of each seed (``spec(seed_index, root_seed)``)."""

    name: str
    what: str
    spec: Callable[[int, int], object]
    stationary: bool = False


def _class_log_bounds(level: int) -> tuple[float, float]:
    from plant.road.iso import class_bounds_gd_n0_m3

    lo, hi = class_bounds_gd_n0_m3(level)
    return math.log10(lo), math.log10(hi)


def _builtin(_s: int, _root: int):
    from plant.scenario import load_default_scenario
    from plant.road import iso_gd_n0_m3
    from tools.studies.drives import DriveSpec

    sc = load_default_scenario()
    segs = tuple((r.length_m, r.gd_n0_m3 if r.gd_n0_m3 is not None else iso_gd_n0_m3(r.level), r.v_mps * 3.6)
                 for r in sc.road)
    return DriveSpec(segments=segs, ramp_mps2=2.5)


def _stationary(level: int, v_kmh: float) -> Callable[[int, int], object]:
    def spec(s: int, root: int):
        from tools.studies.drives import DriveSpec
        from tools.studies.sweep import case_rng

        lo, hi = _class_log_bounds(level)
        u = case_rng("tracking-stationary-gd", level, v_kmh, s, root_seed=root).uniform()
        lg = lo + STATIONARY_INSIDE_DEC + u * (hi - lo - 2 * STATIONARY_INSIDE_DEC)
        return DriveSpec(segments=((1000.0, 10.0 ** lg, v_kmh),))
    return spec


def _boundary(lower: int, v_kmh: float) -> Callable[[int, int], object]:
    def spec(_s: int, _root: int):
        from tools.studies.drives import DriveSpec

        edge = _class_log_bounds(lower)[1]
        lo, hi = 10.0 ** (edge - BOUNDARY_INSIDE_DEC), 10.0 ** (edge + BOUNDARY_INSIDE_DEC)
        return DriveSpec(segments=((300.0, hi, v_kmh), (300.0, lo, v_kmh), (300.0, hi, v_kmh), (300.0, lo, v_kmh)))
    return spec


def _short(_s: int, _root: int):
    from plant.road import iso_gd_n0_m3
    from tools.studies.drives import DriveSpec

    c, e = iso_gd_n0_m3(2), iso_gd_n0_m3(4)
    return DriveSpec(segments=((400.0, c, 50.0), (80.0, e, 50.0), (400.0, c, 50.0)))


def _ramp(_s: int, _root: int):
    from plant.road import iso_gd_n0_m3
    from tools.studies.drives import DriveSpec

    return DriveSpec(segments=((400.0, iso_gd_n0_m3(1), 100.0), (500.0, iso_gd_n0_m3(3), 40.0)), ramp_mps2=1.0)


def lines(quick: bool = False) -> tuple[Line, ...]:
    """The study's lines (``quick``: the built-in road and two stationary roads)."""
    out = [Line("builtin", "built-in scenario B-D-C-E-A, 45-100 km/h", _builtin)]
    levels = (2, 3) if quick else (1, 2, 3, 4)
    speeds = (50.0,) if quick else (50.0, 90.0)
    out += [Line(f"stationary-{LETTERS[lv]}-{v:g}", f"class {LETTERS[lv]} >= {STATIONARY_INSIDE_DEC:g} dec inside, "
                 f"1000 m at {v:g} km/h", _stationary(lv, v), stationary=True)
            for lv in levels for v in speeds]
    if not quick:
        out += [Line("boundary-BC", f"B/C boundary +-{BOUNDARY_INSIDE_DEC:g} dec, 4 x 300 m at 60 km/h", _boundary(1, 60.0)),
                Line("boundary-DE", f"D/E boundary +-{BOUNDARY_INSIDE_DEC:g} dec, 4 x 300 m at 50 km/h", _boundary(3, 50.0)),
                Line("short-E-in-C", "C 400 m, E 80 m, C 400 m at 50 km/h", _short),
                Line("ramp-B-D", "B at 100 km/h into D at 40 km/h, 1 m/s^2 across the change", _ramp)]
    return tuple(out)


# --------------------------------------------------------------------------- compute
@dataclass(frozen=True, eq=False)
class SeedResult:
    """One drive of a line: its tracking figures and settled-window score."""

    line: str
    seed: int
    tracking: object
    settled: tuple[int, int]


def run_line(line: Line, n_seeds: int, root_seed: int, sensor: str = "fused") -> list[SeedResult]:
    """Every seed of one line (drives of one spec share a plant batch)."""
    from ecu.classifier.config import default_config
    from tools.studies.drives import (DriveCase, classify_drive, drive_tracking, settled_window_score,
                                      simulate_drives)

    window_m = float(default_config("axle").window_m)
    by_spec: dict[object, list[DriveCase]] = {}
    for s in range(n_seeds):
        spec = line.spec(s, root_seed)
        by_spec.setdefault(spec, []).append(DriveCase(spec=spec, key=("tracking", line.name, s)))
    out = []
    for cases in by_spec.values():
        for sig in simulate_drives(cases, root_seed=root_seed):
            dec = classify_drive(sig, sensor)
            out.append(SeedResult(line=line.name, seed=sig.case.key[-1], tracking=drive_tracking(sig, dec),
                                  settled=settled_window_score(sig, dec, window_m)))
    return sorted(out, key=lambda r: r.seed)


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of its Student-t interval over seeds (half-width NaN for one value)."""
    import numpy as np
    from scipy import stats

    v = np.asarray([x for x in values if not math.isnan(x)], dtype=float)
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), math.nan
    half = float(stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
    return float(v.mean()), half


def summarise(line: Line, results: Sequence[SeedResult]) -> dict:
    """A line's figures: means over seeds with 95 % intervals, pooled delays."""
    import numpy as np

    from tools.verdicts.tracking import pool

    def ci(f):
        m, h = mean_ci([f(r) for r in results])
        return {"mean": m, "ci95": h}

    settled = [r.settled for r in results]
    pooled = pool(r.tracking for r in results)
    per_seed_median = [r.tracking.median_delay_m for r in results if r.tracking.changes]
    return {
        "line": line.name, "what": line.what, "seeds": len(results), "stationary": line.stationary,
        "correct_share": ci(lambda r: r.tracking.correct_share),
        "false_switches_per_km": ci(lambda r: r.tracking.false_switches_per_km),
        "unknown_share": ci(lambda r: r.tracking.unknown_share),
        "settled_accuracy": ci(lambda r: r.settled[1] / r.settled[0] if r.settled[0] else math.nan),
        "settled_windows": [sum(s[0] for s in settled), sum(s[1] for s in settled)],
        "changes": len(pooled.changes), "never": pooled.never,
        "median_delay_m": pooled.median_delay_m if pooled.changes else math.nan,
        "median_delay_range_m": [float(np.min(per_seed_median)), float(np.max(per_seed_median))]
        if per_seed_median else None,
    }


def targets(rows: Sequence[dict]) -> list[tuple[str, str, bool]]:
    """(target, measured, met) for the lines the targets name."""
    out = []
    for r in rows:
        if r["line"] == "builtin":
            c, d = r["correct_share"]["mean"], r["median_delay_m"]
            out.append((f"built-in: correct level >= {100 * TARGET_BUILTIN_CORRECT:g} % of the distance",
                        _pct(r["correct_share"]), c >= TARGET_BUILTIN_CORRECT))
            out.append((f"built-in: median change delay <= {TARGET_BUILTIN_MEDIAN_DELAY_M:g} m",
                        f"{_m(d)} ({r['never']} of {r['changes']} never)", d <= TARGET_BUILTIN_MEDIAN_DELAY_M))
    stat = [r for r in rows if r["stationary"]]
    if stat:
        tot, ok = sum(r["settled_windows"][0] for r in stat), sum(r["settled_windows"][1] for r in stat)
        worst = min(stat, key=lambda r: r["settled_accuracy"]["mean"])
        acc = ok / tot if tot else math.nan
        out.append((f"stationary (>= {STATIONARY_INSIDE_DEC:g} dec inside): settled windows right "
                    f">= {100 * TARGET_STATIONARY_SETTLED:g} %",
                    f"{100 * acc:.1f} % of {tot} (worst line {worst['line']} {_pct(worst['settled_accuracy'])})",
                    acc >= TARGET_STATIONARY_SETTLED))
        fs = max(stat, key=lambda r: r["false_switches_per_km"]["mean"])
        mean_fs = sum(r["false_switches_per_km"]["mean"] for r in stat) / len(stat)
        out.append((f"stationary: false switches <= {TARGET_STATIONARY_FALSE_PER_KM:g} per km",
                    f"{mean_fs:.2f}/km mean (worst line {fs['line']} {_num(fs['false_switches_per_km'], 2)}/km)",
                    fs["false_switches_per_km"]["mean"] <= TARGET_STATIONARY_FALSE_PER_KM))
    return out


def _pct(ci: dict) -> str:
    m, h = ci["mean"], ci["ci95"]
    if math.isnan(m):
        return "-"
    return f"{100 * m:.1f} %" + ("" if math.isnan(h) else f" +- {100 * h:.1f}")


def _num(ci: dict, nd: int) -> str:
    m, h = ci["mean"], ci["ci95"]
    if math.isnan(m):
        return "-"
    return f"{m:.{nd}f}" + ("" if math.isnan(h) else f" +- {h:.{nd}f}")


def _m(x: float) -> str:
    return "-" if math.isnan(x) else ("never" if math.isinf(x) else f"{x:.0f} m")


def markdown(rows: Sequence[dict], root_seed: int) -> str:
    """The study's table and its targets."""
    n = rows[0]["seeds"] if rows else 0
    out = [f"# Level tracking by distance (fused classifier, {n} seed(s) per line, root seed {root_seed})", "",
           "Means over seeds with a 95 % Student-t interval; delays: median over every change of the line "
           "(\"never\" longer than any) and the range of the per-seed medians. Settled windows: the "
           "paper's score (windows whose whole road was one level).", "",
           "| line | road | correct share | median delay | never | false switches / km | unknown | "
           "settled windows right |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rng = r["median_delay_range_m"]
        delay = _m(r["median_delay_m"]) + (f" ({_m(rng[0])}-{_m(rng[1])})" if rng and r["seeds"] > 1 else "")
        out.append(f"| {r['line']} | {r['what']} | {_pct(r['correct_share'])} | {delay} | "
                   f"{r['never']}/{r['changes']} | {_num(r['false_switches_per_km'], 2)} | "
                   f"{_pct(r['unknown_share'])} | {_pct(r['settled_accuracy'])} ({r['settled_windows'][1]}/"
                   f"{r['settled_windows'][0]}) |")
    out += ["", "## Targets", ""]
    out += [f"- {'met' if ok else 'MISSED'}: {t}: {m}" for t, m, ok in targets(rows)]
    return "\n".join(out) + "\n"


def run_study(n_seeds: int, root_seed: int, quick: bool = False, progress=None) -> list[dict]:
    """Every line's summary (``progress(text)`` after each line)."""
    rows = []
    for line in lines(quick):
        t0 = time.perf_counter()
        res = run_line(line, n_seeds, root_seed)
        rows.append(summarise(line, res))
        if progress is not None:
            progress(f"{line.name}: {len(res)} drive(s) in {time.perf_counter() - t0:.0f} s")
    return rows


# --------------------------------------------------------------------------- command
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/study_tracking"), metavar="DIR",
                        help="output folder (default out/study_tracking): tracking.md, summary.json")
    parser.add_argument("--seeds", type=int, default=4, metavar="N", help="roads per line (default 4)")
    parser.add_argument("--seed", type=int, default=0, metavar="ROOT",
                        help="root seed (default 0; the tuning seeds 1001 and 1002 are refused)")
    parser.add_argument("--quick", action="store_true",
                        help="CI-sized run: the built-in road and stationary C and D at 50 km/h")


def check_args(args: argparse.Namespace) -> None:
    from tools.errors import UsageError
    from tools.studies.seeds import check_scoring_root

    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    check_scoring_root(args.seed)


def _json_safe(x):
    if isinstance(x, float):
        return None if math.isnan(x) else ("never" if math.isinf(x) else round(x, 5))
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def run(args: argparse.Namespace) -> int:
    check_args(args)
    rows = run_study(args.seeds, args.seed, args.quick, progress=lambda s: print(s, file=sys.stderr, flush=True))
    md = markdown(rows, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tracking.md").write_text(md)
    (args.out / "summary.json").write_text(json.dumps(_json_safe({"root_seed": args.seed, "lines": rows,
                                                                   "targets": targets(rows)}), indent=1))
    print(md, end="")
    return 0
