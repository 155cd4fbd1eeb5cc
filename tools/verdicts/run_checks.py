"""Checks on the whole run: deadline misses (from the bus log), comfort and deflection (the plant's physics).

Deadline misses are counted from the log by :func:`tools.verdicts.integrity.commands_check`
(plant cycles against the commands that answered them), never from the plant's counter.
Comfort and suspension deflection are not on the bus: they are the plant's physical truth
(its per-cycle trace, ``trace.npz``, and the passive reference run of the same road in
``summary.json``), the same source the paper's figures use; no node's view of itself.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from tools.verdicts.verdict import RunClock, Verdict, verdict


def deadline_misses(log, clock: RunClock, mode: str, maximum: int) -> Verdict:
    """Plant cycles not answered in time (lockstep: before the next cycle), at most ``maximum``."""
    from tools.verdicts.integrity import commands_check

    c = commands_check(log, mode=mode)
    n = int(c["deadline_misses"])
    t_log = c["first_missing_t_s"]
    t = None if t_log is None else float(clock.sim_s(t_log))
    x = None if t_log is None else float(clock.x_m(t_log))
    return verdict("deadline_misses_max", n, f"<= {maximum}", n <= maximum, t_s=t, x_m=x,
                   what=f"cycles without their command in time (of {c['plant_cycles']})")


def comfort_gain(summary: Mapping, minimum_pct: float) -> Verdict:
    """Jacc gain over the passive run [%] (``summary.json`` comfort.jacc_gain_pct), at least ``minimum_pct``."""
    gain = (summary.get("comfort") or {}).get("jacc_gain_pct")
    if gain is None:
        return verdict("comfort_gain_min_pct", "not measured (no passive reference run)", f">= {minimum_pct:g} %",
                       False, what="Jacc gain over passive:")
    return verdict("comfort_gain_min_pct", float(gain), f">= {minimum_pct:g} %", gain >= minimum_pct,
                   what="Jacc gain over passive [%]")


def largest_deflection(trace: Mapping[str, np.ndarray] | None, maximum_m: float) -> Verdict:
    """Largest |suspension deflection| front or rear (trace d1_m, d2_m), at most ``maximum_m``."""
    if not trace or "d1_m" not in trace:
        return verdict("deflection_max_m", "no plant trace", f"<= {maximum_m:g} m", False,
                       what="largest deflection:")
    d = np.maximum(np.abs(np.asarray(trace["d1_m"])), np.abs(np.asarray(trace["d2_m"])))
    if d.size == 0:
        return verdict("deflection_max_m", "empty plant trace", f"<= {maximum_m:g} m", False,
                       what="largest deflection:")
    i = int(np.argmax(d))
    top = float(d[i])
    return verdict("deflection_max_m", top, f"<= {maximum_m:g} m", top <= maximum_m and math.isfinite(top),
                   t_s=float(trace["t_s"][i]), x_m=float(trace["x_m"][i]), what="largest deflection [m]")
