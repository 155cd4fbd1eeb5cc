"""``cdc-sil study accuracy``: how the ECU's fixed-point classifier does where the paper never
looked: levels A-F, 30-120 km/h, Gd(n0) drawn anywhere inside each class, the Tables 5/6
uncertainty grid, roads that change class (detection delay in metres), and three
classifiers: the axle and the body classifier alone, and the ECU's default one, ``fused``
(:class:`ecu.classifier.fused.FusedClassifier`: both classifiers plus the integer fusion
rule, fed cycle by cycle as on the ECU, so its row is what the ECU reports).

Every accuracy figure is also given as the mean over the roads (seeds) with a 95 % Student-t
interval (:func:`tools.studies.tracking.mean_ci`), and the study adds lines of its own, each
reported on its own row, scored by distance like ``cdc-sil study tracking``: roads 0.05-0.10
decades inside the B/C and D/E boundaries, a segment shorter than a window (80 m of E in C)
and a speed ramp across a change (B at 100 km/h into D at 40 km/h). ``--vehicle`` picks the
base vehicle (the default one with bump stops, or ``no_stops``, the model the tables are
calibrated on). The tuning root seeds (:mod:`tools.studies.seeds`) are refused.

Writes into ``--out``: ``accuracy.md`` (printed too), ``windows.csv`` (every scored window),
``transitions.csv``, ``confusion_<sensor>_<set>.csv``, ``summary.json`` and the plots
``log_gd_<sensor>.png`` (estimated against true log10 Gd(n0)), ``confusion_<sensor>.png``
and ``delays.png``. See :mod:`tools.studies.accuracy_core` for what is simulated.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

HELP = "accuracy benchmark: confusion matrix per level A-F, 30-120 km/h, uncertainty grid, changing roads"
DESCRIPTION = __doc__

LETTERS = "ABCDEFGH"
#: The accuracy targets (docs/design.md#targets).
TARGET_REASONABLE_ACCURACY = 0.95


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from tools.studies.sweep import add_sweep_arguments

    parser.add_argument("--out", type=Path, default=Path("out/study_accuracy"), metavar="DIR",
                        help="output folder (default out/study_accuracy)")
    parser.add_argument("--seeds", type=int, default=3, metavar="N",
                        help="roads per level, their Gd(n0) stratified across the class (default 3)")
    parser.add_argument("--seed", type=int, default=0, metavar="ROOT", help="root seed (default 0)")
    parser.add_argument("--speeds-kmh", type=float, nargs="+", default=None, metavar="V",
                        help="speeds (default 30 50 70 90 120)")
    parser.add_argument("--vehicles", choices=("nominal", "reasonable", "grid"), default="grid",
                        help="plant variants: the nominal vehicle, the paper's reasonable uncertainty "
                             "(<= +15 %% mass, +-20 %% tyre) or the whole Tables 5/6 grid (default)")
    parser.add_argument("--vehicle", choices=("default", "no_stops"), default="default",
                        help="base vehicle: the default one (bump and rebound stops) or no_stops (the paper's "
                             "stop-free model the tables are calibrated on)")
    parser.add_argument("--extra-seeds", type=int, default=None, metavar="N",
                        help="roads per extra line (boundary, short segment, ramp; default --seeds, 0: none)")
    parser.add_argument("--sigma", type=float, default=0.05, help="accelerometer noise in m/s^2 (default 0.05)")
    parser.add_argument("--tables", choices=("ecu", "paper"), default="ecu",
                        help="classifier tables: the ECU's per-level ones (default) or one H (paper)")
    parser.add_argument("--tables-file", type=Path, default=None, metavar="FILE")
    parser.add_argument("--window-m", nargs=2, action="append", default=None, metavar=("SENSOR", "M"),
                        help="classifier window override, e.g. --window-m axle 360 (default: the ECU's)")
    parser.add_argument("--quick", action="store_true",
                        help="CI-sized run: 70 and 120 km/h, nominal and one reasonable variant, 1 seed, "
                             "1 hop past the first full window, two class changes at 120 km/h on the axle "
                             "sensor and the fused classifier")
    add_sweep_arguments(parser)


def spec_from_args(args: argparse.Namespace):
    from tools.errors import UsageError
    from tools.studies.accuracy_core import SPEEDS_KMH, VEHICLE_SETS, AccuracySpec

    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    from tools.studies.seeds import check_scoring_root

    check_scoring_root(args.seed)
    if not 0.0 <= args.sigma <= 5.0:
        raise UsageError(f"--sigma must be in [0, 5] m/s^2, got {args.sigma}")
    speeds = tuple(args.speeds_kmh) if args.speeds_kmh else SPEEDS_KMH
    windows = ()
    for sensor, metres in args.window_m or ():
        if sensor not in ("axle", "body") or not metres.isdigit() or not 20 <= int(metres) <= 2000:
            raise UsageError(f"--window-m takes a sensor (axle, body) and 20..2000 m, got {sensor} {metres}")
        windows += ((sensor, int(metres)),)
    for v in speeds:
        if not 25.0 <= v <= 190.0:
            raise UsageError(f"--speeds-kmh must lie in [25, 190] km/h (the classifier's bands), got {v:g}")
    common = dict(root_seed=args.seed, window_m=windows, sigma_mps2=args.sigma, tables_mode=args.tables,
                  vehicle=getattr(args, "vehicle", "default"),
                  tables_path=str(args.tables_file) if args.tables_file else None)
    if args.quick:
        # the cost is the plant's steps per batch (one batch per speed and one for the changing
        # roads), not the number of cases: short runs at two speeds of different bands
        return AccuracySpec(speeds_kmh=(70.0, 120.0), vehicles=((0.0, 0.0), (15.0, -20.0)), seeds=1, extra_hops=1,
                            transitions=((2, 4), (4, 2)), transition_speeds_kmh=(120.0,), transition_seeds=1,
                            transition_tail_m=300.0, transition_sensors=("axle", "fused"), **common)
    return AccuracySpec(speeds_kmh=speeds, vehicles=tuple(VEHICLE_SETS[args.vehicles]), seeds=args.seeds,
                        **common)


# --------------------------------------------------------------------------- report
def accuracy_ci(records, realised: bool = False) -> tuple[float, float]:
    """Mean over roads (seed index) of each road's window accuracy and its 95 % Student-t
    half-width (:func:`tools.studies.tracking.mean_ci`; NaN half-width for one road)."""
    from tools.studies.accuracy_core import accuracy
    from tools.studies.tracking import mean_ci

    by_seed: dict = {}
    for r in records:
        by_seed.setdefault(r.seed, []).append(r)
    return mean_ci([accuracy(rs, realised=realised) for _s, rs in sorted(by_seed.items())])


def _ci_pct(mh: tuple[float, float]) -> str:
    m, h = mh
    return "-" if math.isnan(m) else f"{100 * m:.1f} %" + ("" if math.isnan(h) else f" +- {100 * h:.1f}")


def _confusion_md(m, levels) -> str:
    head = "| true \\ estimated | " + " | ".join(LETTERS[k] for k in range(8)) + " | accuracy |"
    lines = [head, "|" + "---|" * 10]
    for t in levels:
        row = m[t]
        n = int(row.sum())
        acc = f"{row[t] / n:.1%}" if n else "-"
        lines.append(f"| **{LETTERS[t]}** | " + " | ".join(str(int(v)) if v else "." for v in row) + f" | {acc} |")
    return "\n".join(lines)


def _acc_grid_md(records, levels, speeds) -> str:
    from tools.studies.accuracy_core import accuracy

    lines = ["| level | " + " | ".join(f"{v:g} km/h" for v in speeds) + " |", "|" + "---|" * (len(speeds) + 1)]
    for lv in levels:
        cells = []
        for v in speeds:
            sel = [r for r in records if r.level == lv and r.speed_kmh == v]
            clip = sum(r.clipped for r in sel)
            cells.append(f"{accuracy(sel):.0%} ({len(sel)}{', clipped ' + str(clip) if clip else ''})" if sel else "-")
        lines.append(f"| {LETTERS[lv]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _transitions_md(records) -> str:
    groups: dict = {}
    for r in records:
        groups.setdefault((r.sensor, r.speed_kmh, r.from_level, r.to_level), []).append(r)
    lines = ["| sensor | speed | change | settled before | delay confirmed [m] | delay window decision [m] "
             "| window span [m] |", "|" + "---|" * 7]
    for (s, v, a, b), rs in sorted(groups.items()):
        conf = [r.delay_confirmed_m for r in rs]
        raw = [r.delay_raw_m for r in rs]
        fmt = lambda xs: ", ".join("never" if not math.isfinite(x) else f"{x:.0f}" for x in xs)  # noqa: E731
        lines.append(f"| {s} | {v:g} km/h | {LETTERS[a]} -> {LETTERS[b]} | "
                     f"{sum(r.settled_before for r in rs)}/{len(rs)} | {fmt(conf)} | {fmt(raw)} | {rs[0].span_m:.0f} |")
    return "\n".join(lines)


def _plot_log_gd(records, sensor: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.6))
    speeds = sorted({r.speed_kmh for r in records})
    cmap = plt.cm.plasma
    for i, v in enumerate(speeds):
        sel = [r for r in records if r.speed_kmh == v]
        col = cmap(i / max(1, len(speeds) - 1) * 0.85)
        a1.scatter([r.log_gd_true for r in sel], [r.log_gd_est for r in sel], s=6, color=col, alpha=0.6,
                   label=f"{v:g} km/h")
        a2.scatter([r.log_gd_road for r in sel], [r.log_gd_est for r in sel], s=6, color=col, alpha=0.6)
    lo = math.log10(16e-6 / 2)
    edges = [lo + 0.60206 * k for k in range(7)]
    for ax, xl in ((a1, "drawn log10 Gd(n0) [m^3]"), (a2, "log10 Gd(n0) of the road driven under the window")):
        ax.plot([edges[0], edges[-1]], [edges[0], edges[-1]], color="0.3", lw=1)
        for e in edges:
            ax.axvline(e, color="0.85", lw=0.8)
            ax.axhline(e, color="0.85", lw=0.8)
        for k in range(6):
            ax.text(edges[k] + 0.3, edges[0] + 0.05, LETTERS[k], ha="center", fontsize=8, color="0.4")
        ax.set_xlabel(xl)
        ax.set_ylabel("estimated log10 Gd(n0)")
        ax.set_xlim(edges[0] - 0.1, edges[-1] + 0.1)
        ax.set_ylim(edges[0] - 0.3, edges[-1] + 0.3)
    a1.legend(fontsize=7, markerscale=2)
    a1.set_title(f"{sensor}: estimate vs drawn class Gd")
    a2.set_title(f"{sensor}: estimate vs the driven road (perfect-model reading)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_confusion(mats: dict, path: Path, levels) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, len(mats), figsize=(4.2 * len(mats), 4), squeeze=False)
    for ax, (name, m) in zip(axes[0], mats.items()):
        sub = m[np.ix_(levels, range(8))].astype(float)
        frac = sub / np.maximum(sub.sum(axis=1, keepdims=True), 1)
        ax.imshow(frac, cmap="Blues", vmin=0, vmax=1)
        for i in range(len(levels)):
            for j in range(8):
                if sub[i, j]:
                    ax.text(j, i, f"{frac[i, j]:.0%}", ha="center", va="center", fontsize=7,
                            color="white" if frac[i, j] > 0.5 else "black")
        ax.set_xticks(range(8), list(LETTERS))
        ax.set_yticks(range(len(levels)), [LETTERS[k] for k in levels])
        ax.set_xlabel("estimated")
        ax.set_ylabel("true (drawn)")
        ax.set_title(name, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_delays(records, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict = {}
    for r in records:
        groups.setdefault((r.sensor, r.speed_kmh, r.from_level, r.to_level), []).append(r)
    keys = sorted(groups)
    fig, ax = plt.subplots(figsize=(max(6, 0.5 * len(keys)), 4))
    for i, k in enumerate(keys):
        rs = groups[k]
        ys = [r.delay_confirmed_m for r in rs if math.isfinite(r.delay_confirmed_m)]
        ax.scatter([i] * len(ys), ys, s=14,
                   color={"axle": "tab:blue", "body": "tab:orange"}.get(k[0], "tab:green"))
        ax.hlines(rs[0].span_m, i - 0.3, i + 0.3, color="0.5", lw=1)
    ax.set_xticks(range(len(keys)), [f"{s[0]} {v:g}\n{LETTERS[a]}->{LETTERS[b]}" for s, v, a, b in keys], fontsize=7)
    ax.set_ylabel("delay to the confirmed new level [m]")
    ax.set_title("class-change detection delay (blue axle, orange body, green fused; grey: window span)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write_csv(path: Path, records) -> None:
    if not records:
        path.write_text("", encoding="utf-8")
        return
    fields = [f.name for f in dataclasses.fields(records[0])]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in records:
            w.writerow({k: (round(v, 6) if isinstance(v, float) else v) for k, v in dataclasses.asdict(r).items()})


def run(args: argparse.Namespace) -> int:
    from tools.studies.accuracy_core import VEHICLE_SETS, accuracy, accuracy_by, accuracy_by_boundary_distance, \
        confusion, expected_accuracy, in_set, log_gd_errors, run_accuracy
    from tools.studies.pipeline import describe_tables, vehicle_params
    from tools.studies.sweep import options_from_args

    spec = spec_from_args(args)
    opts = options_from_args(args)
    t0 = time.perf_counter()
    windows, transitions = run_accuracy(spec, opts)
    wall = time.perf_counter() - t0
    engine = f"Dask at {opts.scheduler}" if opts.scheduler else f"{opts.resolved_jobs()} local process(es)"
    sets = {name: [v for v in veh if v in set(spec.vehicles)] for name, veh in VEHICLE_SETS.items()}
    t = describe_tables(spec.tables_mode, spec.tables_path)
    md = ["## Accuracy benchmark: the ECU's fixed-point classifier past the paper\n",
          f"Levels {', '.join(LETTERS[k] for k in spec.levels)}; speeds {', '.join(f'{v:g}' for v in spec.speeds_kmh)} "
          f"km/h; {len(spec.vehicles)} plant variant(s) of the {spec.vehicle} vehicle "
          f"({vehicle_params(spec.vehicle).describe_stops()}; "
          f"body mass/inertia %, tyre %: "
          f"{', '.join(f'{m:+g}/{k:+g}' for m, k in spec.vehicles)}); {spec.seeds} road(s) per level with Gd(n0) "
          f"drawn log-uniformly inside the class, stratified (road s in the s-th of {spec.seeds} slices of the "
          f"class; the same roads for every variant and speed); sigma "
          f"{spec.sigma_mps2:g} m/s^2; plant controller: true-state hybrid at the calibration's beta for the "
          f"true level. Classifier tables: {t['mode']} ({t['path']}). Every full window is scored "
          f"(its own decision); road per run: {spec.settle_m:g} m run-in + the body sensor's first window + "
          f"{spec.extra_hops} hops ({', '.join(f'{spec.road_m(v):.0f} m at {v:g}' for v in spec.speeds_kmh)}). "
          f"Classifiers: {', '.join(spec.sensors)}; 'fused' is the ECU's default classifier "
          f"(ecu.classifier.fused: axle and body classifiers run cycle by cycle with bounded work, the body hop "
          f"deferred when the axle ran one, the integer fusion rule), on the same raw CAN integers as the "
          f"single-sensor rows; a fused output is scored once both windows behind it are full. "
          f"Root seed {spec.root_seed}; "
          f"engine {engine}; wall time {wall:.1f} s.", ""]
    summary: dict = {"spec": dataclasses.asdict(spec), "wall_time_s": wall, "engine": engine, "sensors": {}}
    for sensor in spec.sensors:
        rs = [r for r in windows if r.sensor == sensor]
        s_sum: dict = {}
        md.append("### fused: the ECU's default classifier (axle + body, integer fusion rule)\n" if sensor == "fused"
                  else f"### {sensor} sensor alone\n")
        md.append("| vehicles | windows | accuracy (drawn class) | over roads, 95 % CI | accuracy (class of the "
                  "driven road) | over roads, 95 % CI | log10 Gd error vs drawn: mean +- sd; median +- robust sd "
                  "| Gaussian expectation |")
        md.append("|---|---|---|---|---|---|---|---|")
        mats = {}
        for name, veh in sets.items():
            sel = [r for r in rs if in_set(r, veh)]
            if not sel:
                continue
            a, ar = accuracy(sel), accuracy(sel, realised=True)
            e = log_gd_errors(sel)
            ceil = expected_accuracy(e["median_vs_drawn"], e["robust_sd_vs_drawn"])
            a_ci, ar_ci = accuracy_ci(sel), accuracy_ci(sel, realised=True)
            s_sum[name] = {"windows": len(sel), "accuracy": a, "accuracy_realised": ar,
                           "accuracy_over_roads": {"mean": a_ci[0], "ci95": a_ci[1]},
                           "accuracy_realised_over_roads": {"mean": ar_ci[0], "ci95": ar_ci[1]},
                           "bias_dec": e["bias_vs_drawn"], "sd_dec": e["sd_vs_drawn"],
                           "median_dec": e["median_vs_drawn"], "robust_sd_dec": e["robust_sd_vs_drawn"],
                           "gaussian_expectation": ceil}
            md.append(f"| {name} ({len(veh)}) | {len(sel)} | {a:.1%} | {_ci_pct(a_ci)} | {ar:.1%} | {_ci_pct(ar_ci)} | "
                      f"{e['bias_vs_drawn']:+.3f} +- {e['sd_vs_drawn']:.3f}; {e['median_vs_drawn']:+.3f} +- "
                      f"{e['robust_sd_vs_drawn']:.3f} | {ceil:.1%} |")
            mats[f"{sensor}, {name} vehicles"] = confusion(sel)
        md.append("")
        nominal = [r for r in rs if in_set(r, sets["nominal"])]
        md.append(f"Accuracy per level and speed, nominal vehicle (windows; 'clipped' = windows whose last "
                  f"hop had an axle sample at the int16 rails):\n")
        md.append(_acc_grid_md(nominal, spec.levels, spec.speeds_kmh))
        md.append("")
        grid_name = "grid" if sets["grid"] and any(in_set(r, sets["grid"]) for r in rs) else "nominal"
        md.append(f"Confusion matrix, all {grid_name} vehicles (windows):\n")
        md.append(_confusion_md(confusion([r for r in rs if in_set(r, sets[grid_name])]), spec.levels))
        md.append("")
        err = log_gd_errors(rs)
        s_sum["log_gd_errors"] = err
        md.append(f"log10 Gd(n0) error [decades]: estimate - drawn {err['bias_vs_drawn']:+.3f} +- "
                  f"{err['sd_vs_drawn']:.3f}; estimate - driven road {err['bias_vs_road']:+.3f} +- "
                  f"{err['sd_vs_road']:.3f}; driven road - drawn (the road's own scatter) +- "
                  f"{err['sd_road_vs_drawn']:.3f}. A class is 0.602 decades wide: with Gd drawn uniformly "
                  f"inside the class, a Gaussian error of sd s and no bias allows at most "
                  f"{expected_accuracy(0.0, 0.06):.0%} correct windows at s = 0.06, "
                  f"{expected_accuracy(0.0, 0.035):.0%} at s = 0.035 decades; the 'Gaussian expectation' "
                  f"column applies this to the median and robust sd (1.4826 MAD) above.")
        bins = accuracy_by_boundary_distance(rs)
        s_sum["by_boundary_distance"] = [{"lo_dec": lo, "hi_dec": hi, "accuracy": a, "windows": n}
                                         for lo, hi, a, n in bins]
        md.append("\nAccuracy by the drawn road's distance from the nearest class boundary (all vehicles): " + "; ".join(
            f"{lo:.2f}-{min(hi, 0.301):.2f} dec: {a:.0%} ({n})" for lo, hi, a, n in bins if n))
        per_vehicle = accuracy_by(rs, lambda r: (r.body_mass_pct, r.tyre_pct))
        md.append("\nAccuracy per plant variant (mass %, tyre %): " + "; ".join(
            f"{m:+g}/{k:+g}: {a:.0%}" for (m, k), (a, n) in per_vehicle.items()))
        md.append("")
        s_sum["per_level_speed_nominal"] = {f"{LETTERS[k[0]]}@{k[1]:g}": v for k, v in
                                            accuracy_by(nominal, lambda r: (r.level, r.speed_kmh)).items()}
        summary["sensors"][sensor] = s_sum
        args.out.mkdir(parents=True, exist_ok=True)
        _plot_log_gd(rs, sensor, args.out / f"log_gd_{sensor}.png")
        _plot_confusion(mats, args.out / f"confusion_{sensor}.png", list(spec.levels))
        for name, m in mats.items():
            short = name.split(", ")[1].split(" ")[0]
            with (args.out / f"confusion_{sensor}_{short}.csv").open("w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(["true\\estimated", *LETTERS])
                for k in spec.levels:
                    w.writerow([LETTERS[k], *[int(x) for x in m[k]]])
    fused = [r for r in windows if r.sensor == "fused"]
    if fused:
        md.append("### The ECU's fused classifier beside the single sensors\n")
        md.append("Same runs, same raw integers. 'mean' / 'axle alone' / 'body alone': share of the scored fused "
                  "outputs for which the fusion rule took the mean of the two estimates, the axle alone (the "
                  "estimates more than 0.4 decades apart) or the body alone (axle window clipped).\n")
        md.append("| vehicles | axle alone | body alone | fused (ECU) | fused over roads, 95 % CI | fused windows "
                  "| mean | axle alone | body alone |")
        md.append("|---|---|---|---|---|---|---|---|---|")
        f_sum = {}
        for name, veh in sets.items():
            fs = [r for r in fused if in_set(r, veh)]
            if not fs:
                continue
            a_ax = accuracy([r for r in windows if r.sensor == "axle" and in_set(r, veh)])
            a_bo = accuracy([r for r in windows if r.sensor == "body" and in_set(r, veh)])
            share = {u: sum(r.used == u for r in fs) / len(fs) for u in ("both", "axle", "body")}
            f_sum[name] = {"windows": len(fs), "accuracy": accuracy(fs), "axle": a_ax, "body": a_bo,
                           "used_share": share}
            f_sum[name]["accuracy_over_roads"] = dict(zip(("mean", "ci95"), accuracy_ci(fs)))
            md.append(f"| {name} ({len(veh)}) | {a_ax:.1%} | {a_bo:.1%} | {accuracy(fs):.1%} | "
                      f"{_ci_pct(accuracy_ci(fs))} | {len(fs)} | "
                      f"{share['both']:.0%} | {share['axle']:.0%} | {share['body']:.0%} |")
        summary["fused_vs_single"] = f_sum
        md.append("")
    if transitions:
        md.append("### Roads that change class (nominal vehicle, class centres)\n")
        md.append("Delay = road driven after the boundary until the output shows the new level: the confirmed "
                  "level (anti-chatter rule) and the window's own decision; one value per seed.\n")
        md.append(_transitions_md(transitions))
        md.append("")
    n_extra = spec.seeds if getattr(args, "extra_seeds", None) is None else args.extra_seeds
    if n_extra > 0 and not args.quick:
        from tools.studies.accuracy_lines import lines_md, run_lines

        extra = run_lines(n_extra, spec.root_seed, spec.vehicle,
                          progress=lambda t: print(t, file=sys.stderr, flush=True))
        md.append(f"### Boundary roads, short segments, speed ramps (fused classifier, {spec.vehicle} vehicle)\n")
        md.append("Each line on its own, scored by distance as `cdc-sil study tracking` does "
                  "(tools.studies.accuracy_lines); means over roads with a 95 % Student-t interval.\n")
        md.append(lines_md(extra))
        md.append("")
        from tools.studies.tracking import _json_safe

        summary["extra_lines"] = _json_safe(extra)
    # the accuracy targets (docs/design.md#targets)
    md.append("### Targets\n")
    checks = []
    axle_nom = [r for r in windows if r.sensor == "axle" and in_set(r, sets["nominal"])]
    if axle_nom and spec.sigma_mps2 == 0.05:
        by = accuracy_by(axle_nom, lambda r: (r.level, r.speed_kmh))
        bad = [f"{LETTERS[lv]}@{v:g} ({a:.0%})" for (lv, v), (a, n) in by.items() if a < 1.0]
        checks.append(("nominal, sigma 0.05, axle: every level A-F correct at every speed", not bad,
                       "all windows correct" if not bad else "missed: " + ", ".join(bad)))
    for sensor in spec.sensors:
        sel = [r for r in windows if r.sensor == sensor and in_set(r, sets["reasonable"])]
        if sel:
            a = accuracy(sel)
            who = "fused (the ECU's default classifier)" if sensor == "fused" else sensor
            checks.append((f"reasonable uncertainty, {who}: >= 95 % of windows correct", a >= 0.95,
                           f"{a:.1%} (over roads {_ci_pct(accuracy_ci(sel))})"))
    for name, ok, detail in checks:
        md.append(f"- {'met' if ok else 'MISSED'}: {name}: {detail}")
    summary["targets"] = [{"target": n, "met": ok, "detail": d} for n, ok, d in checks]
    text = "\n".join(md)
    print(text)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "accuracy.md").write_text(text + "\n", encoding="utf-8")
    _write_csv(out / "windows.csv", windows)
    _write_csv(out / "transitions.csv", transitions)
    if transitions:
        _plot_delays(transitions, out / "delays.png")
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str) + "\n", encoding="utf-8")
    print(f"\nwrote {out}/accuracy.md, windows.csv, transitions.csv, confusion_*.csv/png, log_gd_*.png, "
          f"delays.png, summary.json", file=sys.stderr)
    return 0
