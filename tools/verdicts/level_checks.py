"""Checks on the ECU's confirmed level and failsafe, from the bus log (docs/testbench.md).

The step functions come from :func:`tools.verdicts.tracking.bus_track`: ECU_Status.RoadLevel
and FaultBits (failsafe bit) against PLANT_Truth.TrueLevel on the grid of every valid status
and truth frame. Nothing here reads a node's stats.
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from tools.verdicts.tracking import LEVEL_UNKNOWN, BusTrack
from tools.verdicts.verdict import RunClock, Verdict, verdict


def _longest(mask: np.ndarray, x: np.ndarray) -> int | None:
    """Index where the longest (by distance) stretch of ``mask`` starts; None without one."""
    if not mask.any():
        return None
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    starts, ends = edges[::2], edges[1::2] - 1
    ends_x = np.minimum(ends + 1, x.size - 1)
    return int(starts[np.argmax(x[ends_x] - x[starts])])


def correct_level_share(bt: BusTrack, clock: RunClock, minimum: float) -> Verdict:
    """Share of the scored distance with the confirmed level right, at least ``minimum``;
    a failure points at the start of the longest wrong stretch."""
    share = bt.tracking().correct_share if bt.distance_m.size else math.nan
    passed = math.isfinite(share) and share >= minimum
    at = None
    if not passed and bt.distance_m.size:
        known = bt.true_level != LEVEL_UNKNOWN
        at = _longest(known & (bt.estimated_level != bt.true_level), bt.distance_m)
    return verdict("correct_level_share_min", share, f">= {minimum:g}", passed,
                   t_s=None if at is None else float(clock.sim_s(bt.t_s[at])), x_m=None if at is None else bt.distance_m[at],
                   what="share of the distance on the correct level")


def change_delay(bt: BusTrack, clock: RunClock, maximum_m: float) -> Verdict:
    """Largest distance from a change of the true level to the ECU showing it, at most ``maximum_m``."""
    changes = bt.tracking().changes if bt.distance_m.size else ()
    if not changes:
        return verdict("change_delay_max_m", "no level change in the run", f"<= {maximum_m:g} m", False,
                       what="largest change delay:")
    worst = max(changes, key=lambda c: c.delay_m)
    passed = worst.delay_m <= maximum_m
    i = int(np.searchsorted(bt.distance_m, worst.at_m))
    t = float(clock.sim_s(bt.t_s[min(i, bt.t_s.size - 1)]))
    return verdict("change_delay_max_m", worst.delay_m, f"<= {maximum_m:g} m", passed, t_s=t, x_m=worst.at_m,
                   what="largest change delay [m]")


def no_failsafe(bt: BusTrack, clock: RunClock) -> Verdict:
    """The failsafe bit of ECU_Status never set; a failure points at its first onset."""
    on = np.flatnonzero(bt.failsafe)
    if on.size == 0:
        return verdict("no_failsafe", 0, "no failsafe", True, what="status frames with failsafe:")
    i = int(on[0])
    return verdict("no_failsafe", int(on.size), "no failsafe", False, t_s=float(clock.sim_s(bt.t_s[i])),
                   x_m=bt.distance_m[i], what="grid points with failsafe:")


def _sim_grid(bt: BusTrack, clock: RunClock) -> np.ndarray:
    return clock.sim_s(bt.t_s) if bt.t_s.size else np.zeros(0)


def _worst(check: str, what: str, clock: RunClock, delays: list, within_ms: float, edge: str) -> Verdict:
    """The verdict of the worst ``(delay_ms, fault)`` pair, placed at the fault's ``edge`` (start_s or end_s)."""
    worst, fault = max(delays, key=lambda d: d[0]) if delays else (math.inf, None)
    t = None if fault is None else getattr(fault, edge)
    x = None if t is None else float(clock.x_m(clock.log_t(t)))
    return verdict(check, worst, f"<= {within_ms:g} ms", worst <= within_ms, t_s=t, x_m=x,
                   what=f"{what} {fault.label if fault else 'the fault'} [ms]")


def _ms(sim: np.ndarray, i: np.ndarray, since_s: float) -> float:
    """Milliseconds from ``since_s`` to the first grid point of ``i`` (inf without one)."""
    return round(float(sim[i[0]] - since_s) * 1e3, 3) if i.size else math.inf


def failsafe_within(bt: BusTrack, clock: RunClock, faults: Iterable, within_ms: float) -> Verdict:
    """After each fault's start, the failsafe bit set within ``within_ms`` (the worst fault counts)."""
    sim = _sim_grid(bt, clock)
    delays = [(_ms(sim, np.flatnonzero((sim >= f.start_s) & bt.failsafe), f.start_s), f) for f in faults]
    return _worst("failsafe_within_ms", "failsafe after", clock, delays, within_ms, "start_s")


def recovery_within(bt: BusTrack, clock: RunClock, faults: Iterable, within_ms: float) -> Verdict:
    """After each fault's end, the failsafe bit clear within ``within_ms`` and clear from then
    to the next fault or the end of the log (the worst fault counts)."""
    sim = _sim_grid(bt, clock)
    faults = sorted(faults, key=lambda f: f.start_s)
    delays = []
    for n, f in enumerate(faults):
        upto = faults[n + 1].start_s if n + 1 < len(faults) else math.inf
        span = (sim >= f.end_s) & (sim < upto)
        on = np.flatnonzero(span & bt.failsafe)
        if not np.any(span):
            delay_ms = math.inf
        elif on.size == 0:
            delay_ms = 0.0
        else:
            delay_ms = _ms(sim, np.flatnonzero(span & ~bt.failsafe & (np.arange(sim.size) > on[-1])), f.end_s)
        delays.append((delay_ms, f))
    return _worst("recovery_within_ms", "recovery after", clock, delays, within_ms, "end_s")
