"""``cdc-sil study table3``: the paper's Table 3 (max suspension deflection per level and beta)
and its Figure 8 (Jacc vs Jhand per level), beside the paper's numbers.

All levels x betas x seeds run as one vectorised batch (hybrid controller with true states,
class roads from the ISO 8608 definition, 50 km/h, 100 m). Prints Markdown tables; writes
``table3.csv``, ``figure8.csv`` and ``figure8.png`` to ``--out``. The deflection in the
table is the mean over seeds of ``max_t max(|d1|, |d2|)``.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

HELP = "Table 3 (max deflection per level and beta) and Figure 8 (Jacc vs Jhand), beside the paper"
DESCRIPTION = __doc__


# -- shared with table4 ----------------------------------------------------------------

def add_common_arguments(parser: argparse.ArgumentParser, default_out: str) -> None:
    """Options both study front-ends take."""
    parser.add_argument("--out", type=Path, default=Path(default_out), metavar="DIR",
                        help=f"output folder for CSV and PNG (default {default_out})")
    parser.add_argument("--seeds", type=int, default=5, metavar="N", help="road seeds 1..N (default 5)")
    parser.add_argument("--length-m", type=float, default=100.0, help="road length in m (default 100)")
    parser.add_argument("--speed-kmh", type=float, default=50.0, help="speed in km/h (default 50)")
    parser.add_argument("--vehicle", default="nominal", metavar="NAME|FILE.toml",
                        help="vehicle parameters: a shipped variant (nominal: with bump and rebound stops; "
                             "no_stops: the paper's stop-free model; wide_current, unilateral_tyre) "
                             "or a TOML file (default nominal)")
    parser.add_argument("--current-range-a", type=float, nargs=2, metavar=("MIN", "MAX"),
                        help="override the damper current range in A, e.g. 0 2")


def vehicle_from_args(args: argparse.Namespace):
    """The VehicleParams the options name."""
    from plant.params import load_builtin_variant, load_vehicle_params

    path = Path(args.vehicle)
    params = load_vehicle_params(path) if path.suffix == ".toml" else load_builtin_variant(args.vehicle)
    if args.current_range_a is not None:
        params = params.with_current_range(*args.current_range_a)
    return params


def vehicle_text(args: argparse.Namespace, params) -> str:
    """What a study prints about its vehicle: variant, stops, current range, tyre."""
    return (f"vehicle {args.vehicle} ({params.describe_stops()}, current range "
            f"[{params.damper.i_min_a:g}, {params.damper.i_max_a:g}] A, "
            f"{'unilateral' if params.unilateral_tyre else 'bilateral'} tyre)")


def check_common(args: argparse.Namespace) -> None:
    """Range checks with one-line errors naming the option."""
    from tools.errors import UsageError

    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if not 0.0 < args.length_m <= 10_000.0:
        raise UsageError(f"--length-m must be in (0, 10000], got {args.length_m}")
    if not 0.0 < args.speed_kmh <= 250.0:
        raise UsageError(f"--speed-kmh must be in (0, 250], got {args.speed_kmh}")


class StderrProgress:
    """``label: 42%`` on one stderr line, then the elapsed time."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.t0 = time.perf_counter()
        self._last = -1

    def __call__(self, fraction: float) -> None:
        # A terminal gets one rewritten line; a log file a line every 10 %.
        tty = sys.stderr.isatty()
        pct = int(fraction * 100) if tty else int(fraction * 10) * 10
        if pct != self._last:
            self._last = pct
            if tty:
                print(f"\r{self.label}: {pct:3d}%", end="", file=sys.stderr, flush=True)
            else:
                print(f"{self.label}: {pct:3d}%", file=sys.stderr, flush=True)

    def done(self) -> None:
        lead = "\r" if sys.stderr.isatty() else ""
        print(f"{lead}{self.label}: done in {time.perf_counter() - self.t0:.1f} s", file=sys.stderr, flush=True)


def write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


# -- table 3 -----------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common_arguments(parser, "out/study_table3")


#: The reconstruction's figures are means over 5 seeds of a per-seed maximum, itself noisy:
#: a mean is "within sampling error" of the band when it is no further outside than
#: SAMPLING_SIGMAS standard errors of a 5-seed mean (estimated from our seeds' spread).
RECONSTRUCTION_SEEDS = 5
SAMPLING_SIGMAS = 2.0


def band_verdict(mean_cm, per_seed_cm, band: tuple[float, float]) -> str:
    """'yes', 'within sampling error (...)' or 'no (...)' for one level's means over beta.

    ``mean_cm`` is (n_beta,), ``per_seed_cm`` (n_beta, n_seeds) [cm].
    """
    import numpy as np

    lo, hi = band
    rng_txt = f"{mean_cm.min():.1f}-{mean_cm.max():.1f}"
    if lo <= mean_cm.min() and mean_cm.max() <= hi:
        return "yes"
    if per_seed_cm.shape[1] < 2:
        return f"no ({rng_txt})"
    se = per_seed_cm.std(axis=1, ddof=1) / np.sqrt(RECONSTRUCTION_SEEDS)
    outside = np.maximum(lo - mean_cm, 0.0) + np.maximum(mean_cm - hi, 0.0)
    worst = float(np.max(outside / se))
    if worst <= SAMPLING_SIGMAS:
        return f"within sampling error ({rng_txt}, at most {worst:.1f} SE out)"
    return f"no ({rng_txt}, {worst:.1f} SE out)"


def markdown_table3(res) -> str:
    """Table 3 as Markdown: ours (mean over seeds) and the paper's, per level and beta."""
    from tools.studies.comfort import PAPER_TABLE3_CM, RECONSTRUCTION_TABLE3_CM, level_name

    mean_cm = res.mean_max_deflection_m * 100.0
    head = "| level | " + " | ".join(f"beta={b:g}: ours (paper)" for b in res.betas) + \
        " | reconstruction band (no stops) | ours in band | wheel off road | on a stop |"
    lines = [head, "|" + "---|" * (len(res.betas) + 5)]
    for li, level in enumerate(res.levels):
        name = level_name(level)
        paper = PAPER_TABLE3_CM.get(name)
        cells = []
        for bi, beta in enumerate(res.betas):
            p = "-"
            if paper is not None and beta in (0.0, 0.3, 0.6, 0.8, 1.0):
                p = f"{paper[(0.0, 0.3, 0.6, 0.8, 1.0).index(beta)]:g}"
            cells.append(f"{mean_cm[li, bi]:.1f} ({p})")
        band = RECONSTRUCTION_TABLE3_CM.get(name)
        if band is None:
            band_txt, inside = "-", "-"
        else:
            band_txt = f"{band[0]:g}-{band[1]:g}"
            if res.stop_fraction[li].any():
                # the band was reached without stops: a row that met them is not comparable
                inside = "not comparable (on stops)"
            else:
                inside = band_verdict(mean_cm[li], res.max_deflection_m[li] * 100.0, band)
        lift = 100.0 * res.lift_off_fraction[li].mean()
        stop = 100.0 * res.stop_fraction[li].mean()
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {band_txt} | {inside} | {lift:.1f} % | {stop:.1f} % |")
    return "\n".join(lines)


def markdown_figure8(res) -> str:
    """Figure 8 data as Markdown: Jacc and Jhand (mean over seeds) per level and beta."""
    from tools.studies.comfort import level_name, pareto_mask

    jacc = res.jacc.mean(axis=2)
    jhand = res.jhand_m.mean(axis=2)
    lines = ["| level | " + " | ".join(f"beta={b:g}: Jacc / Jhand [cm]" for b in res.betas) + " |",
             "|" + "---|" * (len(res.betas) + 1)]
    for li, level in enumerate(res.levels):
        front = pareto_mask(jhand[li], jacc[li])
        cells = [f"{jacc[li, bi]:.3f} / {100 * jhand[li, bi]:.2f}{' *' if front[bi] else ''}"
                 for bi in range(len(res.betas))]
        lines.append(f"| {level_name(level)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n(* = on the Pareto front of that level: no other beta is better in both)"


def plot_figure8(res, path: Path) -> None:
    """Jacc vs Jhand per level, one panel each, points labelled by beta (paper Figure 8)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tools.studies.comfort import level_name, pareto_mask

    jacc = res.jacc.mean(axis=2)
    jhand = res.jhand_m.mean(axis=2) * 100.0
    n = len(res.levels)
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for li, level in enumerate(res.levels):
        ax = axes[li // cols][li % cols]
        ax.plot(jhand[li], jacc[li], "-", color="0.7", zorder=1)
        front = pareto_mask(jhand[li], jacc[li])
        ax.scatter(jhand[li][~front], jacc[li][~front], color="tab:gray", zorder=2, label="dominated")
        ax.scatter(jhand[li][front], jacc[li][front], color="tab:red", zorder=3, label="Pareto front")
        for bi, beta in enumerate(res.betas):
            ax.annotate(f"β={beta:g}", (jhand[li, bi], jacc[li, bi]), textcoords="offset points",
                        xytext=(4, 4), fontsize=8)
        ax.set_title(f"road level {level_name(level)}")
        ax.set_xlabel("Jhand = rms(d1) + rms(d2) [cm]")
        ax.set_ylabel("Jacc = rms(θ'') + rms(y3'')")
        ax.grid(True, alpha=0.3)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"Jacc vs Jhand per level (hybrid control, {len(res.seeds)} seeds, mean)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from tools.studies.comfort import PAPER_TABLE3_CM, level_name, run_table3

    check_common(args)
    params = vehicle_from_args(args)
    seeds = tuple(range(1, args.seeds + 1))
    progress = StderrProgress(f"table3: {6 * 5 * len(seeds)} cases in one batch")
    res = run_table3(params=params, seeds=seeds, speed_mps=args.speed_kmh / 3.6, length_m=args.length_m,
                     progress=progress)
    progress.done()

    print(f"## Table 3: max suspension deflection [cm], ours (paper)\n")
    print(f"{args.speed_kmh:g} km/h, {args.length_m:g} m, seeds {seeds[0]}..{seeds[-1]} (mean of per-seed "
          f"maxima), {vehicle_text(args, params)}.\n")
    print(markdown_table3(res))
    print("\n## Figure 8 data: Jacc and Jhand per level and beta (mean over seeds)\n")
    print(markdown_figure8(res))

    args.out.mkdir(parents=True, exist_ok=True)
    rows3, rows8 = [], []
    for li, level in enumerate(res.levels):
        name = level_name(level)
        for bi, beta in enumerate(res.betas):
            paper = PAPER_TABLE3_CM[name][bi] if name in PAPER_TABLE3_CM and len(res.betas) == 5 else ""
            d = res.max_deflection_m[li, bi] * 100.0
            rows3.append([name, beta, f"{d.mean():.4f}", f"{d.min():.4f}", f"{d.max():.4f}", paper,
                          f"{res.lift_off_fraction[li, bi].mean():.5f}", f"{res.stop_fraction[li, bi].mean():.5f}",
                          params.describe_stops()])
            for si, seed in enumerate(res.seeds):
                rows8.append([name, beta, seed, f"{res.jacc[li, bi, si]:.6f}", f"{res.jhand_m[li, bi, si]:.6f}",
                              f"{res.max_deflection_m[li, bi, si]:.6f}"])
    write_csv(args.out / "table3.csv", ["level", "beta", "max_deflection_cm_mean", "max_deflection_cm_min",
                                        "max_deflection_cm_max", "paper_cm", "lift_off_fraction", "stop_fraction",
                                        "vehicle_stops"], rows3)
    write_csv(args.out / "figure8.csv", ["level", "beta", "seed", "jacc", "jhand_m", "max_deflection_m"], rows8)
    plot_figure8(res, args.out / "figure8.png")
    print(f"\nwrote {args.out / 'table3.csv'}, {args.out / 'figure8.csv'}, {args.out / 'figure8.png'}",
          file=sys.stderr)
    return 0
