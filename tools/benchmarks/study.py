"""``cdc-sil bench study``: wall time of Tables 5 and 6 together, cases per second, and where
the time goes (plant simulation, sensor model, fixed-point classifier).

Tables 5 and 6 together = the 15 plant variants (3 masses x 0/+-20/+-40 % tyre) x seeds, one
plant run each serving both sensors and both noise levels (the noise is added after the
simulation), then 2 sensors x 2 sigmas classifier runs per plant run. The run goes through
the same sweep engine as ``study table5/table6`` (local processes by default, ``--scheduler``
for Dask) in two stages: the plant in one vectorised batch, then the classifier runs spread over
the workers; each stage reports its busy time per phase. The road is set by the body
sensor's 360 m window (the axle classifier stops after its own first full window).

Also measured, in this process: the plant batch's cost per step against the batch size
(numpy overhead per step dominates small batches, so one big batch beats many small ones),
and the classifier's cost per 2 ms cycle. The machine's load average is printed because the
figures are wall times on a shared machine.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HELP = "Tables 5+6 wall time (target < 60 s at 4 seeds), cases/s, plant vs classifier split"
DESCRIPTION = __doc__

TARGET_WALL_S = 60.0
PAPER_CASES = 36


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from tools.studies.sweep import add_sweep_arguments

    parser.add_argument("--seeds", type=int, default=4, metavar="N", help="seeds per case (default 4)")
    parser.add_argument("--no-micro", action="store_true",
                        help="skip the in-process plant-per-step and classifier-per-cycle measurements")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures as JSON")
    parser.add_argument("--check", action="store_true", help=f"exit 1 if the wall time is >= {TARGET_WALL_S:g} s")
    add_sweep_arguments(parser)


def _plant_per_step(batch_sizes=(1, 16, 64, 128), seconds: float = 1.0) -> dict[int, float]:
    """Plant batch cost per RK4 step [us] for several batch sizes (class C, 50 km/h)."""
    import numpy as np

    from plant.params import NOMINAL
    from plant.reference_control import HybridController
    from plant.road import RoadSegment, temporal_road_inputs
    from plant.simulate import simulate_batch

    _t, q1, q2 = temporal_road_inputs(RoadSegment(length_m=50.0, level=2), 50 / 3.6, 1e-3, seconds, 1,
                                      NOMINAL.wheelbase_m)
    out = {}
    for n in batch_sizes:
        t0 = time.perf_counter()
        simulate_batch(NOMINAL, np.broadcast_to(q1, (n, q1.size)), np.broadcast_to(q2, (n, q2.size)),
                       HybridController(np.full(n, 0.8)), control_period_steps=2)
        out[n] = (time.perf_counter() - t0) / (q1.size - 1) * 1e6
    return out


def run(args: argparse.Namespace) -> int:
    from tools.errors import UsageError
    from tools.studies.robustness import RobustnessSpec, run_robustness, score, signed_vehicles, summarise
    from tools.studies.sweep import options_from_args

    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    opts = options_from_args(args)
    spec = RobustnessSpec(sensors=("axle", "body"), seeds=args.seeds)
    load0 = os.getloadavg()
    timings: dict = {}
    t0 = time.perf_counter()
    results = run_robustness(spec, opts, timings=timings)
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    n_variants = len(signed_vehicles())
    plant_runs = n_variants * spec.seeds
    clf_runs = int(timings["classifier_runs"])
    busy = {k: timings[k] for k in ("plant_s", "sensor_s", "classifier_s")}
    busy_total = sum(busy.values())
    cycles = int(timings["classifier_cycles"])
    scores = {s: score(summarise(results, s)) for s in spec.sensors}
    engine = f"Dask at {opts.scheduler}" if opts.scheduler else f"{opts.resolved_jobs()} local process(es)"
    fig = {
        "wall_time_s": wall, "target_wall_s": TARGET_WALL_S, "met": wall < TARGET_WALL_S,
        "engine": engine, "seeds": spec.seeds,
        "paper_cases": PAPER_CASES, "paper_cases_per_s": PAPER_CASES / wall,
        "plant_runs": plant_runs, "plant_runs_per_s": plant_runs / wall,
        "classifier_runs": clf_runs, "classifier_runs_per_s": clf_runs / wall,
        "road_m": spec.settle_m + spec.road_m(),
        "busy_s": busy, "busy_share": {k: v / busy_total for k, v in busy.items()} if busy_total else {},
        "classifier_us_per_cycle": busy["classifier_s"] / cycles * 1e6 if cycles else None,
        "plant_us_per_step": timings["plant_s"] / timings["plant_steps"] * 1e6,
        "plant_batch_cases": int(timings["plant_cases"]),
        "cases_correct": {s: f"{sc.cases_correct}/{sc.cases_total}" for s, sc in scores.items()},
        "load_average_before_after": [round(load0[0], 2), round(load1[0], 2)], "cores": os.cpu_count(),
    }
    if not args.no_micro:
        fig["plant_us_per_step_by_batch"] = _plant_per_step()

    print(f"Tables 5+6 together ({PAPER_CASES} paper cases = {n_variants} plant variants x {spec.seeds} seeds "
          f"= {plant_runs} plant runs of {fig['road_m']:.0f} m at 50 km/h, {clf_runs} fixed-point classifier runs) "
          f"on {engine}:")
    print(f"  wall time            {wall:7.1f} s   (target < {TARGET_WALL_S:g} s: {'met' if fig['met'] else 'MISSED'})")
    print(f"  paper cases per s    {fig['paper_cases_per_s']:7.2f}     plant runs/s {fig['plant_runs_per_s']:.2f}, "
          f"classifier runs/s {fig['classifier_runs_per_s']:.1f}")
    print(f"  busy time by phase   plant {busy['plant_s']:.1f} s ({fig['busy_share'].get('plant_s', 0):.0%}), "
          f"sensor model {busy['sensor_s']:.1f} s ({fig['busy_share'].get('sensor_s', 0):.0%}), "
          f"classifier {busy['classifier_s']:.1f} s ({fig['busy_share'].get('classifier_s', 0):.0%})")
    print(f"  plant per RK4 step   {fig['plant_us_per_step']:.0f} us for the batch of {fig['plant_batch_cases']} "
          f"cases (one batch, then the classifier runs spread over the workers)")
    if fig["classifier_us_per_cycle"] is not None:
        print(f"  classifier           {fig['classifier_us_per_cycle']:.1f} us per 2 ms cycle "
              f"({cycles} cycles)")
    if "plant_us_per_step_by_batch" in fig:
        print("  plant batch cost     " + ", ".join(f"{n} cases {u:.0f} us/step" for n, u in
                                                    fig["plant_us_per_step_by_batch"].items()))
    print(f"  cases correct        Table 5 (axle) {fig['cases_correct']['axle']}, Table 6 (body) "
          f"{fig['cases_correct']['body']}")
    print(f"  load average         {load0[0]:.2f} before, {load1[0]:.2f} after ({os.cpu_count()} cores)")
    if args.json:
        args.json.write_text(json.dumps(fig, indent=1) + "\n", encoding="utf-8")
        print(f"wrote {args.json}", file=sys.stderr)
    return 1 if args.check and not fig["met"] else 0
