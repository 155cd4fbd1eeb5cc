"""Checks on any DBC signal over a time or distance span, and on ECU_FaultCounters, from the bus log.

A signal's values are its valid frames (right length, and right E2E CRC for a protected
message) in the decoded log, at simulated time and distance from :class:`RunClock`. Copies
an injector put on the bus are frames on the bus too: a check of a sensor message sees them.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from tools.verdicts.verdict import RunClock, Verdict, verdict

#: physical values closer than this (relative) are equal: the DBC's scaling is exact in float
EQUAL_RTOL = 1e-9


def _values(log, clock: RunClock, message: str, signal: str):
    rows = log[message]
    ok = rows.valid
    t = rows.t_s[ok]
    return clock.sim_s(t), clock.x_m(t), np.asarray(rows[signal][ok], dtype=float)


def signal_check(log, clock: RunClock, exp) -> Verdict:
    """One :class:`tools.testbench.expectations.SignalExpectation` on the log."""
    sim, x, v = _values(log, clock, exp.message, exp.signal)
    pos = sim if exp.span == "s" else x
    unit = exp.span
    inside = (pos >= exp.lo) & (pos <= exp.hi)
    span = f"{exp.lo:g}..{'end' if math.isinf(exp.hi) else f'{exp.hi:g}'} {unit}"
    if not inside.any():
        return verdict(exp.name, "no frames", f"{exp.message}.{exp.signal} in {span}", False,
                       what=f"{exp.message} frames in {span}:")
    idx = np.flatnonzero(inside)
    vals = v[idx]
    if exp.condition in ("equals", "between"):
        if exp.condition == "equals":
            tol = EQUAL_RTOL * max(1.0, abs(exp.limit))
            bad = np.abs(vals - exp.limit) > tol
            limit = f"== {exp.limit:g} over {span}"
        else:
            lo, hi = exp.limit
            bad = (vals < lo) | (vals > hi)
            limit = f"in [{lo:g}, {hi:g}] over {span}"
        if not bad.any():
            measured = float(vals[0]) if exp.condition == "equals" else f"[{vals.min():g}, {vals.max():g}]"
            return verdict(exp.name, measured, limit, True, what=f"{exp.signal}")
        j = idx[int(np.argmax(bad))]
        return verdict(exp.name, float(v[j]), limit, False, t_s=sim[j], x_m=x[j], what=f"{exp.signal} was")
    # changes within: the first value different from the one at the span's start
    first = vals[0]
    changed = np.flatnonzero(vals != first)
    start = pos[idx[0]]
    after = (pos[idx[changed[0]]] - start) if changed.size else math.inf
    limit = f"a change within {exp.limit:g} {unit} of {start:g} {unit}"
    passed = after <= exp.limit
    j = idx[0]
    return verdict(exp.name, after, limit, passed, t_s=sim[j], x_m=x[j],
                   what=f"{exp.signal} first changed after [{unit}]")


def fault_counters(log, clock: RunClock, minimum: Mapping[str, int], maximum: Mapping[str, int]) -> list[Verdict]:
    """ECU_FaultCounters: each counter's largest value in the log at least / at most its limit.

    A failure of a maximum points at the first frame over it; of a minimum, at the log's end.
    """
    rows = log["ECU_FaultCounters"]
    ok = rows.valid
    t = rows.t_s[ok]
    sim, x = clock.sim_s(t), clock.x_m(t)
    out = []
    for name, lim in minimum.items():
        vals = rows.raw(name)[ok]
        top = int(vals.max()) if vals.size else -1
        passed = top >= lim
        out.append(verdict(f"fault_counters_min.{name}", top if vals.size else "no frames", f">= {lim}", passed,
                           t_s=sim[-1] if sim.size else None, x_m=x[-1] if x.size else None,
                           what=f"ECU_FaultCounters.{name} reached"))
    for name, lim in maximum.items():
        vals = rows.raw(name)[ok]
        over = np.flatnonzero(vals > lim)
        top = int(vals.max()) if vals.size else 0
        j = int(over[0]) if over.size else None
        out.append(verdict(f"fault_counters_max.{name}", top if vals.size else "no frames", f"<= {lim}",
                           vals.size > 0 and over.size == 0,
                           t_s=None if j is None else sim[j], x_m=None if j is None else x[j],
                           what=f"ECU_FaultCounters.{name} reached"))
    return out
