"""The lines ``cdc-sil study accuracy`` adds to the uniform roads, each scored on its own.

Drives of :mod:`tools.studies.drives` (the plant on a generated road, the ECU's fused
classifier fed cycle by cycle), scored by distance with the function ``cdc-sil run`` uses
(:func:`tools.studies.tracking.run_line`, :func:`tools.studies.tracking.summarise`: means
over roads with 95 % Student-t intervals):

- ``near-boundary-BC``, ``near-boundary-DE``: one 700 m road 0.05-0.10 decades inside the
  B/C (60 km/h) or D/E (50 km/h) boundary, drawn uniformly in that band, on the upper side
  for even road indices and the lower side for odd ones (where the estimate's spread, about
  0.05 decades on the long window, sets the ceiling);
- ``short-E-in-C``: 80 m of E (shorter than a window) between 400 m stretches of C at 50 km/h;
- ``ramp-B-D``: B at 100 km/h into D at 40 km/h, braking at 1 m/s^2 across the change.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

from tools.studies import tracking

#: How far inside the class the near-boundary roads lie [decades].
NEAR_BOUNDARY_DEC = (0.05, 0.10)
NEAR_BOUNDARY_M = 700.0


def _near_boundary(lower: int, v_kmh: float) -> Callable[[int, int], object]:
    def spec(s: int, root: int):
        from tools.studies.drives import DriveSpec
        from tools.studies.sweep import case_rng

        edge = tracking._class_log_bounds(lower)[1]
        lo, hi = NEAR_BOUNDARY_DEC
        off = lo + case_rng("accuracy-near-boundary", lower, s, root_seed=root).uniform() * (hi - lo)
        side = 1.0 if s % 2 == 0 else -1.0
        return DriveSpec(segments=((NEAR_BOUNDARY_M, 10.0 ** (edge + side * off), v_kmh),))
    return spec


def _on_vehicle(spec: Callable[[int, int], object], vehicle: str) -> Callable[[int, int], object]:
    def on(s: int, root: int):
        return dataclasses.replace(spec(s, root), vehicle=vehicle)
    return on


def lines(vehicle: str = "default") -> tuple[tracking.Line, ...]:
    """The extra lines on the base vehicle ``vehicle``."""
    lo, hi = NEAR_BOUNDARY_DEC
    base = (tracking.Line("near-boundary-BC", f"B or C {lo:g}-{hi:g} dec inside the B/C boundary, "
                          f"{NEAR_BOUNDARY_M:g} m at 60 km/h", _near_boundary(1, 60.0)),
            tracking.Line("near-boundary-DE", f"D or E {lo:g}-{hi:g} dec inside the D/E boundary, "
                          f"{NEAR_BOUNDARY_M:g} m at 50 km/h", _near_boundary(3, 50.0)),
            tracking.Line("short-E-in-C", "C 400 m, E 80 m, C 400 m at 50 km/h", tracking._short),
            tracking.Line("ramp-B-D", "B at 100 km/h into D at 40 km/h, 1 m/s^2 across the change", tracking._ramp))
    return tuple(dataclasses.replace(ln, spec=_on_vehicle(ln.spec, vehicle)) for ln in base)


def run_lines(n_seeds: int, root_seed: int, vehicle: str = "default", progress=None) -> list[dict]:
    """Every extra line's :func:`tools.studies.tracking.summarise` row."""
    rows = []
    for line in lines(vehicle):
        rows.append(tracking.summarise(line, tracking.run_line(line, n_seeds, root_seed)))
        if progress is not None:
            progress(f"{line.name}: done")
    return rows


def lines_md(rows: Sequence[dict]) -> str:
    """One table row per extra line: the tracking figures with their intervals."""
    out = ["| line | road | roads | correct share | median delay | never | false switches / km | "
           "settled windows right |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['line']} | {r['what']} | {r['seeds']} | {tracking._pct(r['correct_share'])} | "
                   f"{tracking._m(r['median_delay_m'])} | {r['never']}/{r['changes']} | "
                   f"{tracking._num(r['false_switches_per_km'], 2)} | {tracking._pct(r['settled_accuracy'])} "
                   f"({r['settled_windows'][1]}/{r['settled_windows'][0]}) |")
    return "\n".join(out)
