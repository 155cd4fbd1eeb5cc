"""``cdc-sil study table4``: the paper's Table 4 (RMS of th'' and y3'', passive vs hybrid),
beside the paper's numbers and the bands of docs/model.md#reference-figures.

Passive = the CDC damper held at ``--passive-current-a`` (0.95 A); hybrid = skyhook/
groundhook with ``--beta`` (1) and true states. Class C, 50 km/h, 100 m, five seeds, all
cases in one vectorised batch. Prints Markdown; writes ``table4.csv`` and ``table4.png``.
"""

from __future__ import annotations

import argparse
import sys

from tools.studies.table3 import (StderrProgress, add_common_arguments, check_common, vehicle_from_args,
                                  vehicle_text, write_csv)

HELP = "Table 4 (rms th'' and y3'', passive vs hybrid, class C) beside the paper"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common_arguments(parser, "out/study_table4")
    parser.add_argument("--level", default="C", help="ISO road level A..H (default C)")
    parser.add_argument("--beta", type=float, default=1.0, help="hybrid weight (default 1)")
    parser.add_argument("--passive-current-a", type=float, default=0.95,
                        help="current of the passive reference in A (default 0.95)")


def markdown_table4(res) -> str:
    """Per-seed rows, the mean, the paper's rows and the reconstruction's means."""
    from tools.studies.comfort import PAPER_TABLE4, RECONSTRUCTION_TABLE4, RECONSTRUCTION_TABLE4_WIDE_TH

    lines = ["| No. | seed | rms th'' passive: ours (paper) | rms th'' hybrid: ours (paper) "
             "| rms y3'' passive: ours (paper) | rms y3'' hybrid: ours (paper) |",
             "|---|---|---|---|---|---|"]
    cols = (res.rms_th_passive_radps2, res.rms_th_hybrid_radps2, res.rms_y3_passive_mps2, res.rms_y3_hybrid_mps2)
    for k, seed in enumerate(res.seeds):
        paper = PAPER_TABLE4[k] if k < len(PAPER_TABLE4) else ("-",) * 4
        cells = [f"{c[k]:.3f} ({p})" for c, p in zip(cols, paper)]
        lines.append(f"| {k + 1} | {seed} | " + " | ".join(cells) + " |")
    means = res.means()
    paper_means = [sum(r[j] for r in PAPER_TABLE4) / len(PAPER_TABLE4) for j in range(4)]
    lines.append("| mean | | " + " | ".join(f"**{m:.3f}** ({p:.3f})" for m, p in zip(means, paper_means)) + " |")
    lines.append("| reconstruction | [0.3,1.6] A | " + " | ".join(f"{r:g}" for r in RECONSTRUCTION_TABLE4)
                 + " |")
    lines.append("| reconstruction | [0,2] A | " + " | ".join(f"{r:g}" for r in RECONSTRUCTION_TABLE4_WIDE_TH)
                 + " | - | - |")
    imp_th = 100.0 * (1.0 - means[1] / means[0])
    imp_y3 = 100.0 * (1.0 - means[3] / means[2])
    p_th = 100.0 * (1.0 - paper_means[1] / paper_means[0])
    p_y3 = 100.0 * (1.0 - paper_means[3] / paper_means[2])
    return "\n".join(lines) + (f"\n\nhybrid improvement: rms th'' {imp_th:.1f} % (paper {p_th:.1f} %), "
                               f"rms y3'' {imp_y3:.1f} % (paper {p_y3:.1f} %)")


def plot_table4(res, path) -> None:
    """Grouped bars per seed: passive and hybrid, th'' and y3'', paper values as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from tools.studies.comfort import PAPER_TABLE4

    n = len(res.seeds)
    x = np.arange(n)
    paper = np.array(PAPER_TABLE4[:n]) if n <= len(PAPER_TABLE4) else None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (title, p_col, h_col, j) in zip(axes, (
            ("rms θ'' [rad/s²]", res.rms_th_passive_radps2, res.rms_th_hybrid_radps2, 0),
            ("rms y3'' [m/s²]", res.rms_y3_passive_mps2, res.rms_y3_hybrid_mps2, 2))):
        ax.bar(x - 0.2, p_col, 0.4, label=f"passive {res.passive_current_a:g} A")
        ax.bar(x + 0.2, h_col, 0.4, label=f"hybrid β={res.beta:g}")
        if paper is not None:
            ax.plot(x - 0.2, paper[:, j], "k_", markersize=18, mew=2, label="paper")
            ax.plot(x + 0.2, paper[:, j + 1], "k_", markersize=18, mew=2)
        ax.set_xticks(x, [f"seed {s}" for s in res.seeds])
        ax.set_title(title)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Table 4: passive vs hybrid")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from tools.studies.comfort import run_table4
    from plant.road import LEVEL_NAMES
    from tools.errors import UsageError

    check_common(args)
    level = str(args.level).upper()
    if len(level) != 1 or level not in LEVEL_NAMES:
        raise UsageError(f"--level must be one of {', '.join(LEVEL_NAMES)}, got {args.level!r}")
    params = vehicle_from_args(args)
    seeds = tuple(range(1, args.seeds + 1))
    progress = StderrProgress(f"table4: {2 * len(seeds)} cases in one batch")
    res = run_table4(params=params, seeds=seeds, level=LEVEL_NAMES.index(level), speed_mps=args.speed_kmh / 3.6,
                     length_m=args.length_m, passive_current_a=args.passive_current_a, beta=args.beta,
                     progress=progress)
    progress.done()
    print("## Table 4: RMS of th'' and y3'', passive vs hybrid, ours (paper)\n")
    stops = res.stop_fraction
    on_stops = "" if stops is None or not stops.any() else \
        f" A corner was on a stop in {100.0 * stops.mean():.1f} % of the samples."
    print(f"level {level}, {args.speed_kmh:g} km/h, {args.length_m:g} m, {vehicle_text(args, params)}."
          f"{on_stops}\n")
    print(markdown_table4(res))
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [[seed, f"{res.rms_th_passive_radps2[k]:.6f}", f"{res.rms_th_hybrid_radps2[k]:.6f}",
             f"{res.rms_y3_passive_mps2[k]:.6f}", f"{res.rms_y3_hybrid_mps2[k]:.6f}", params.describe_stops()]
            for k, seed in enumerate(res.seeds)]
    write_csv(args.out / "table4.csv", ["seed", "rms_th_passive_radps2", "rms_th_hybrid_radps2",
                                        "rms_y3_passive_mps2", "rms_y3_hybrid_mps2", "vehicle_stops"], rows)
    plot_table4(res, args.out / "table4.png")
    print(f"\nwrote {args.out / 'table4.csv'}, {args.out / 'table4.png'}", file=sys.stderr)
    return 0
