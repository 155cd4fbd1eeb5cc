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


def largest_deflection(trace, maximum_m: float) -> Verdict:
    """Largest |suspension deflection| front or rear (trace d1_m, d2_m), at most ``maximum_m``.

    ``trace``: a mapping of arrays or a :class:`plant.app.trace_file.TraceFile`, read a block
    of cycles at a time (:mod:`tools.sil.trace_view`)."""
    from tools.sil.trace_view import largest_abs, values_at

    if not trace or "d1_m" not in trace:
        return verdict("deflection_max_m", "no plant trace", f"<= {maximum_m:g} m", False,
                       what="largest deflection:")
    found = largest_abs(trace, "d1_m", "d2_m")
    if found is None:
        return verdict("deflection_max_m", "empty plant trace", f"<= {maximum_m:g} m", False,
                       what="largest deflection:")
    i, top = found
    return verdict("deflection_max_m", top, f"<= {maximum_m:g} m", top <= maximum_m and math.isfinite(top),
                   t_s=float(values_at(trace, "t_s", [i])[0]), x_m=float(values_at(trace, "x_m", [i])[0]),
                   what="largest deflection [m]")
