"""A verdict (check, measured value, limit, pass or fail, where in the run) and the run's clock.

Every check of the test bench returns :class:`Verdict`s computed from the decoded bus log
(:func:`tools.logs.table.read_bus_log`). Where a check failed is given in simulated time and
distance driven, both from the plant's own frames on the bus (:class:`RunClock`): the time
from PLANT_AccelAxle.CycleCounter (unwrapped, 2 ms a cycle; between two axle frames linear in
the log's stamps), the distance from
PLANT_Truth.Distance, so the position means the same in a lockstep and a realtime log.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

CYCLE_S = 0.002


@dataclass(frozen=True)
class Verdict:
    """One check of one run.

    Attributes
    ----------
    check : str
        The check's name (the expectation key, or a signal check's name).
    measured : float or str
        What the log shows (``inf`` = never).
    limit : str
        The expectation as written (``>= 0.8``, ``<= 50 m``, ``in [0, 3]``).
    passed : bool
    t_s, x_m : float or None
        Where it failed (simulated time [s], distance [m]); None when it passed or the check
        is over the whole run.
    message : str
        One line a person reads: what was expected, what came, where.
    """

    check: str
    measured: Any
    limit: str
    passed: bool
    t_s: float | None = None
    x_m: float | None = None
    message: str = ""

    def as_dict(self) -> dict:
        d = asdict(self)
        if isinstance(d["measured"], float) and not math.isfinite(d["measured"]):
            d["measured"] = str(d["measured"])
        return d

    @property
    def where(self) -> str:
        if self.t_s is None:
            return ""
        return f"at {self.t_s:.3f} s" + (f", {self.x_m:.1f} m" if self.x_m is not None else "")


def verdict(check: str, measured, limit: str, passed: bool, *, t_s=None, x_m=None, what: str = "") -> Verdict:
    """A :class:`Verdict` with its message: ``CHECK: WHAT MEASURED, expected LIMIT[, at T s, X m]``."""
    shown = f"{measured:.4g}" if isinstance(measured, float) and math.isfinite(measured) else str(measured)
    v = Verdict(check, measured, limit, bool(passed), None if passed or t_s is None else round(float(t_s), 4),
                None if passed or x_m is None or not math.isfinite(x_m) else round(float(x_m), 2))
    where = f" ({v.where})" if v.where else ""
    msg = f"{check}: {what + ' ' if what else ''}{shown}, expected {limit}{where}"
    return Verdict(v.check, v.measured, v.limit, v.passed, v.t_s, v.x_m, msg)


class RunClock:
    """Simulated time and distance of log timestamps, from the plant's frames in the log."""

    def __init__(self, log) -> None:
        axle = log["PLANT_AccelAxle"]
        ok = axle.valid
        t = axle.t_s[ok]
        counter = axle.raw("CycleCounter")[ok].astype(np.int64)
        if counter.size:
            steps = np.diff(counter) & 0xFFFF
            steps = np.where(steps < 0x8000, steps, 0)  # an older cycle (a late copy) does not count
            cycles = counter[0] + np.concatenate([[0], np.cumsum(steps)])
            keep = np.concatenate([[True], steps > 0])  # the first frame of each cycle
        else:
            cycles, keep = counter, counter.astype(bool)
        self._t, self._sim = t[keep], cycles[keep] * CYCLE_S
        self._log = log

    def sim_s(self, t_s) -> np.ndarray:
        """Simulated time [s] at log timestamps: linear between the plant's cycles (exact in a
        lockstep log, stamped with simulated time; across a gap without axle frames in a
        realtime log, whose stamps run with the plant's clock), 1:1 past the last one."""
        t_q = np.asarray(t_s, dtype=float)
        if self._t.size == 0:
            return np.full(t_q.shape, np.nan)
        out = np.interp(t_q, self._t, self._sim)
        out = np.where(t_q > self._t[-1], self._sim[-1] + (t_q - self._t[-1]), out)
        return np.round(np.where(t_q < self._t[0], self._sim[0], out), 6)

    def log_t(self, sim_s: float) -> float:
        """The log timestamp of the plant's cycle at simulated time ``sim_s`` (nan past the log)."""
        if self._t.size == 0:
            return math.nan
        i = int(np.searchsorted(self._sim, sim_s - 1e-9))
        return float(self._t[i]) if i < self._t.size else math.nan

    def x_m(self, t_s) -> np.ndarray:
        """Distance driven [m] at log timestamps (from PLANT_Truth.Distance)."""
        return self._log.distance_m(np.asarray(t_s, dtype=float))
