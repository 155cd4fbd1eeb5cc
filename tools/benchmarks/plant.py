"""``cdc-sil bench plant``: speed of the plant's two integration paths.

- one case: the scalar stepper :class:`plant.simulate.HalfCarPlant` with the hybrid
  reference controller (beta = 0.8, true states) in the loop, class C, 50 km/h, 100 m, at
  dt = 1 ms: simulated seconds per wall second (target >= 50x real time). The road inputs
  are precomputed (as the SIL plant does); the timed loop is controller + step + sample.
- batch: the 36 cases of the paper's robustness grid (body mass +0/15/30 %, tyre stiffness
  +0/20/40 %, two noise levels, two sensor locations) through
  :func:`plant.simulate.simulate_batch` on 100 m class-C roads at 50 km/h, wall time
  (target < 10 s), with the road generation timed separately.

The best of ``--repeat`` runs is reported, since a shared machine only ever adds time.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

HELP = "plant speed: one case (scalar stepper, x real time) and the 36-case batch (wall s)"
DESCRIPTION = __doc__

#: the plant targets (docs/design.md#targets)
TARGET_SINGLE_RTF = 50.0
TARGET_BATCH_WALL_S = 10.0
SPEED_MPS = 50.0 / 3.6
LENGTH_M = 100.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeat", type=int, default=3, help="runs per figure, best reported (default 3)")
    parser.add_argument("--length-m", type=float, default=LENGTH_M, help="road length in m (default 100)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures as JSON")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if a target (one case >= 50x real time, 36-case batch < 10 s) is missed")


def _single(q1: list[float], q2: list[float], params, dt_s: float) -> float:
    from plant.reference_control import HybridController
    from plant.simulate import HalfCarPlant

    plant = HalfCarPlant(params, dt_s)
    law = HybridController(0.8).scalar_law(params)
    plant.reset(q1[0], q2[0])
    step = plant.step
    t0 = time.perf_counter()
    for k in range(len(q1) - 1):
        i1, i2 = law(plant.state)
        step(i1, i2, q1[k], q1[k + 1], q2[k], q2[k + 1])
    return time.perf_counter() - t0


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from plant.params import NOMINAL
    from plant.reference_control import HybridController
    from plant.road import RoadSegment, temporal_road_inputs
    from plant.simulate import DT_S, simulate_batch
    from plant.uncertainty import paper_grid
    from tools.errors import UsageError

    if args.repeat < 1:
        raise UsageError(f"--repeat must be >= 1, got {args.repeat}")
    if not 1.0 <= args.length_m <= 10_000.0:
        raise UsageError(f"--length-m must be in [1, 10000], got {args.length_m}")
    dt = DT_S
    seg = RoadSegment(args.length_m, level=2)
    _, q1, q2 = temporal_road_inputs(seg, SPEED_MPS, dt, None, 1, NOMINAL.wheelbase_m)
    sim_s = (len(q1) - 1) * dt
    q1l, q2l = q1.tolist(), q2.tolist()
    single = min(_single(q1l, q2l, NOMINAL, dt) for _ in range(args.repeat))
    rtf = sim_s / single

    cases = list(paper_grid())
    road_times, batch_times = [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        roads = [temporal_road_inputs(seg, SPEED_MPS, dt, None, 1 + k, c.params.wheelbase_m)
                 for k, c in enumerate(cases)]
        qb1 = np.stack([r[1] for r in roads])
        qb2 = np.stack([r[2] for r in roads])
        t1 = time.perf_counter()
        simulate_batch([c.params for c in cases], qb1, qb2, HybridController(0.8), dt_s=dt)
        t2 = time.perf_counter()
        road_times.append(t1 - t0)
        batch_times.append(t2 - t1)
    batch_s = min(batch_times)
    roads_s = min(road_times)
    ok_single = rtf >= TARGET_SINGLE_RTF
    ok_batch = batch_s + roads_s < TARGET_BATCH_WALL_S

    print(f"plant bench: class C, {SPEED_MPS * 3.6:.0f} km/h, {args.length_m:g} m = {sim_s:.2f} s simulated, "
          f"dt = {dt * 1e3:g} ms, hybrid beta = 0.8, best of {args.repeat}")
    print(f"| figure | measured | target | ok |\n|---|---|---|---|")
    print(f"| one case, scalar stepper + controller | {rtf:.0f}x real time ({single * 1e3:.0f} ms wall, "
          f"{single / (len(q1) - 1) * 1e6:.1f} us/step) | >= {TARGET_SINGLE_RTF:.0f}x | {'yes' if ok_single else 'NO'} |")
    print(f"| 36-case batch (robustness grid), simulate_batch | {batch_s:.2f} s wall + {roads_s:.2f} s roads "
          f"= {36 * sim_s / batch_s:.0f} case-s per wall s | < {TARGET_BATCH_WALL_S:.0f} s | "
          f"{'yes' if ok_batch else 'NO'} |")
    figures = {"sim_time_s": sim_s, "single_wall_s": single, "single_real_time_factor": rtf,
               "batch_cases": len(cases), "batch_wall_s": batch_s, "batch_roads_wall_s": roads_s,
               "batch_case_seconds_per_wall_s": len(cases) * sim_s / batch_s,
               "targets_met": bool(ok_single and ok_batch)}
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    if args.check and not (ok_single and ok_batch):
        return 1
    return 0
