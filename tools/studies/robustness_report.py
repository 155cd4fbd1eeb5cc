"""Front-end shared by ``cdc-sil study table5`` (axle) and ``table6`` (body): options, files, plots.

Writes into ``--out``: ``tableN.md`` (the Markdown printed to stdout), ``tableN.csv`` (one row
per variant, beside the paper), ``tableN_runs.csv`` (every run), ``summary.json`` (settings
and score), ``tableN.png`` (classifier error per case, ours and the paper's) and
``figureNN_unK_<sensor>.png`` (the paper's Figures 11-14 for this sensor: road PSD, the
classifier's line, the ISO lines).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from pathlib import Path

TABLE_OF_SENSOR = {"axle": 5, "body": 6}
#: ``--quick``: seeds per case (CI size).
QUICK_SEEDS = 1


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    from tools.studies.sweep import add_sweep_arguments

    parser.add_argument("--out", type=Path, default=Path(f"out/study_{name}"), metavar="DIR",
                        help=f"output folder (default out/study_{name})")
    parser.add_argument("--seeds", type=int, default=4, metavar="N", help="road/noise seeds per case (default 4)")
    parser.add_argument("--seed", type=int, default=0, metavar="ROOT",
                        help="root seed of every random draw (default 0)")
    parser.add_argument("--quick", action="store_true",
                        help=f"CI-sized run: {QUICK_SEEDS} seeds per case, no figures")
    parser.add_argument("--tables", choices=("ecu", "paper"), default="ecu",
                        help="ecu: the ECU's calibrated per-level tables (two passes, default); "
                             "paper: one H (the level-C row) for every level, as the paper")
    parser.add_argument("--tables-file", type=Path, default=None, metavar="FILE",
                        help="transfer-table file (default: the packaged one)")
    parser.add_argument("--window-m", type=int, default=None, metavar="M",
                        help="classifier window in m (default: the ECU's, 180 axle / 360 body)")
    parser.add_argument("--float-ref", action="store_true",
                        help="run the float reference classifier instead of the fixed-point one")
    parser.add_argument("--speed-kmh", type=float, default=50.0, help="speed (default 50, the paper's)")
    parser.add_argument("--beta", type=float, default=0.8, help="hybrid weight of the plant controller (0.8)")
    parser.add_argument("--no-figures", action="store_true", help="skip Figures 11-14")
    add_sweep_arguments(parser)


def _check(args: argparse.Namespace) -> None:
    from tools.errors import UsageError

    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if not 20.0 <= args.speed_kmh <= 200.0:
        raise UsageError(f"--speed-kmh must be in [20, 200] (the classifier's range), got {args.speed_kmh}")
    if not 0.0 <= args.beta <= 1.0:
        raise UsageError(f"--beta must be in [0, 1], got {args.beta}")
    if args.window_m is not None and not 20 <= args.window_m <= 2000:
        raise UsageError(f"--window-m must be in [20, 2000], got {args.window_m}")


def spec_from_args(args: argparse.Namespace, sensors: tuple[str, ...]):
    """The :class:`RobustnessSpec` the options describe."""
    from tools.studies.robustness import RobustnessSpec

    return RobustnessSpec(sensors=sensors, seeds=QUICK_SEEDS if args.quick else args.seeds, root_seed=args.seed,
                          speed_kmh=args.speed_kmh, beta=args.beta,
                          window_m=tuple((s, args.window_m) for s in sensors) if args.window_m else (),
                          tables_mode=args.tables,
                          tables_path=str(args.tables_file) if args.tables_file else None,
                          float_ref=args.float_ref)


def setup_text(spec, sensor: str, engine: str) -> str:
    """The settings paragraph of a table (what was run, including the road length used)."""
    from tools.studies.pipeline import describe_tables, window_geometry

    geo = window_geometry(sensor, spec.speed_kmh, spec.window_of(sensor))
    t = describe_tables(spec.tables_mode, spec.tables_path)
    where = "axle (front, y1'')" if sensor == "axle" else "body centre of mass (P1, y3'')"
    clf = "float reference RoadClassifierFloat" if spec.float_ref else "fixed-point RoadClassifierQ"
    tables = ("the ECU's tables (nominal vehicle, per speed band and level, two passes; calibration "
              f"{t['calibration_runs']} runs x {t['calibration_road_m']:g} m, beta per level "
              f"{t['calibration_beta_by_level']}, sigma {t['calibration_noise_sigma_mps2']})"
              if spec.tables_mode == "ecu" else
              "one H for every level (the nominal vehicle's level-C row, as the paper)")
    from plant.params import NOMINAL

    return (f"Accelerometer: {where}, CAN-quantised. Road class C (ISO geometric mean Gd(n0) = 256e-6 m^3), "
            f"{spec.speed_kmh:g} km/h, plant: the nominal vehicle ({NOMINAL.describe_stops()}) scaled per "
            f"case, with the true-state hybrid controller beta {spec.beta:g} every 2 ms. "
            f"Classifier: {clf}, {tables}. "
            f"Road: {spec.settle_m:g} m run-in, then {spec.road_m():.0f} m scored (the paper: 100 m); the "
            f"score is the classifier's first full window, {geo.k_target} Welch segments = {geo.span_m:.0f} m of "
            f"road, output after {geo.first_window_cycles * 0.002 * spec.speed_kmh / 3.6:.0f} m. "
            f"{spec.seeds} seed(s) per case (road and noise shared by all cases of a seed), root seed "
            f"{spec.root_seed}; engine: {engine}. Each paper row \"+-X %\" is run with both signs.")


def _plot_table(rows, sensor: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4))
    xs_p = sorted({r.case for r in rows})
    ax.scatter(xs_p, [next(r.paper_error for r in rows if r.case == c) for c in xs_p], marker="s",
               color="tab:gray", label="paper")
    for sign, colour, dx in ((1, "tab:blue", -0.15), (-1, "tab:orange", 0.15)):
        sel = [r for r in rows if (r.tyre_pct >= 0) == (sign > 0) and (sign > 0 or r.tyre_pct != 0)]
        ax.errorbar([r.case + dx for r in sel], [r.error_mean for r in sel], yerr=[r.error_sd for r in sel],
                    fmt="o", color=colour, capsize=2,
                    label="ours, tyre + / 0" if sign > 0 else "ours, tyre -")
        for r in sel:
            if not r.correct:
                ax.annotate("x", (r.case + dx, r.error_mean), color="red", ha="center", va="bottom")
    ax.axhline(9.2, color="0.6", ls=":", lw=1)
    ax.text(0.6, 9.6, "cost of a road on a class boundary (9.2)", fontsize=7, color="0.4")
    ax.set_yscale("log")
    ax.set_xticks(xs_p)
    ax.set_xlabel("case (paper numbering)")
    ax.set_ylabel("classifier error (min ISO cost)")
    ax.set_title(f"Table {TABLE_OF_SENSOR[sensor]}: {sensor} sensor, class C, error per case (mean +- sd over seeds)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_figure(fd, path: Path) -> None:
    """One of Figures 11-14 for one sensor: (left) PSDs and the line, (right) ISO lines and the line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from tools.studies.paper_tables import FIGURE_OF_SET, LEVEL_NAMES

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    n_line = np.geomspace(fd.fit_n_lo_cpm, fd.fit_n_hi_cpm, 50)
    line = 10.0 ** (fd.slope * np.log10(n_line) + fd.intercept)
    a1.loglog(fd.road_n_cpm, fd.road_psd_m3, color="0.55", lw=1, label="real road (Welch of the front-wheel input)")
    if fd.est_n_cpm is not None:
        a1.loglog(fd.est_n_cpm, 10.0 ** np.asarray(fd.est_log10_psd_m3), ".", ms=3, color="tab:blue",
                  label="calculated road PSD, PSD_acc / H (Eq. 14)")
    a1.loglog(n_line, line, color="tab:red", lw=2, label="least-squares line")
    a1.set_xlabel("spatial frequency n [cycles/m]")
    a1.set_ylabel("G(n) [m^3]")
    a1.set_title("PSD and LSR line")
    a1.grid(True, which="both", alpha=0.25)
    a1.legend(fontsize=7)
    n_iso = np.geomspace(0.011, 2.83, 50)
    for k in range(8):
        a2.loglog(n_iso, 16e-6 * 4.0 ** k * (n_iso / 0.1) ** -2, lw=1, color=plt.cm.viridis(k / 7))
        a2.text(0.011, 16e-6 * 4.0 ** k * (0.011 / 0.1) ** -2, LEVEL_NAMES[k], fontsize=7, ha="right")
    a2.loglog(n_line, line, color="tab:red", lw=2.5, label="LSR line")
    a2.set_xlabel("spatial frequency n [cycles/m]")
    a2.set_title("ISO 8608 levels A-H and the LSR line")
    a2.grid(True, which="both", alpha=0.25)
    a2.legend(fontsize=7)
    lv = LEVEL_NAMES[fd.level_q] if fd.level_q < 8 else "?"
    fig.suptitle(f"Figure {FIGURE_OF_SET[fd.set_name]} ({fd.set_name} = [{fd.body_mass_pct:+.0f} %, "
                 f"{fd.tyre_pct:+.0f} %, {fd.sigma_mps2:g}]), {fd.sensor} sensor: fixed-point level {lv}, error "
                 f"{fd.error_q:.2f} (float ref {fd.error_f:.2f}; paper {fd.paper_error:g})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write_csv(path: Path, fields, rows) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(fields))
        w.writeheader()
        w.writerows(rows)


def run_table(args: argparse.Namespace, sensor: str) -> int:
    """The whole ``study table5/table6`` command for one sensor."""
    from tools.studies.robustness import CSV_FIELDS, csv_rows, figure_data, markdown_table, run_robustness, \
        score, summarise
    from tools.studies.sweep import options_from_args

    _check(args)
    n = TABLE_OF_SENSOR[sensor]
    opts = options_from_args(args)
    spec = spec_from_args(args, (sensor,))
    t0 = time.perf_counter()
    results = run_robustness(spec, opts)
    wall = time.perf_counter() - t0
    rows = summarise(results, sensor)
    sc = score(rows)
    engine = f"Dask at {opts.scheduler}" if opts.scheduler else f"{opts.resolved_jobs()} local process(es)"
    md = [f"## Table {n}: classifier robustness, {sensor} accelerometer, beside the paper\n",
          setup_text(spec, sensor, engine), "",
          markdown_table(rows), "",
          f"Cases correct (a +-X case only if both signs are): **{sc.cases_correct}/{sc.cases_total}** "
          f"(paper {sc.paper_cases_correct}/{sc.cases_total}); variants {sc.variants_correct}/{sc.variants_total}; "
          f"windows {sc.windows_correct}/{sc.windows_total}."
          + (f" Failed cases: {', '.join(map(str, sc.failed_cases))}." if sc.failed_cases else ""),
          "", f"Wall time {wall:.1f} s."]
    text = "\n".join(md)
    print(text)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / f"table{n}.md").write_text(text + "\n", encoding="utf-8")
    _write_csv(out / f"table{n}.csv", CSV_FIELDS, csv_rows(rows))
    _write_csv(out / f"table{n}_runs.csv", [f.name for f in dataclasses.fields(results[0])],
               [dataclasses.asdict(r) for r in results if r.sensor == sensor])
    summary = {"table": n, "sensor": sensor, "spec": dataclasses.asdict(spec), "road_m": spec.road_m(),
               "score": dataclasses.asdict(sc), "wall_time_s": wall, "engine": engine}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str) + "\n", encoding="utf-8")
    _plot_table(rows, sensor, out / f"table{n}.png")
    if not (args.quick or args.no_figures):
        from tools.studies.paper_tables import FIGURE_OF_SET

        for fd in figure_data(spec):
            plot_figure(fd, out / f"figure{FIGURE_OF_SET[fd.set_name]}_{fd.set_name.lower()}_{sensor}.png")
    print(f"\nwrote {out}/table{n}.md, .csv, _runs.csv, .png, summary.json"
          + ("" if args.quick or args.no_figures else ", figure11-14_*.png"), file=sys.stderr)
    return 0
