"""Road-level tracking scored by distance: is the ECU's confirmed level right while it drives?

A window score (the paper's: one window on a stationary road) leaves out every window that
straddles a change, which is where a classifier is wrong. What the controller, and any other
ECU reading RoadLevel, needs is the right level along the road. This module scores that
(docs/model.md#tracking) from two step functions of the distance driven: the confirmed level
(ECU_Status.RoadLevel, 15 = unknown) and the true level (PLANT_Truth.TrueLevel), plus a
failsafe flag (ECU_Status.FaultBits bit 3):

- ``correct_share``: share of the scored distance (true level known) on which the confirmed
  level equals the true one ("unknown" counts as wrong);
- ``changes``: for each change of the true level, the distance from the change to the first
  confirmed level equal to the new one (``inf`` = never, before the next change or the end);
  ``median_delay_m`` counts "never" as longer than any delay;
- ``false_switches``: changes of the confirmed level (between known levels; a stretch of
  "unknown" in between is skipped) to a level other than the true one, and their rate per km
  of scored distance. On a stationary road every switch away from its level is one; across a
  change, a stop on an intermediate level is one too (the ECU said a level the road never had);
- ``unknown_share``, ``failsafe_share``: shares of the distance with the level unknown and with
  the failsafe active.

Two entry points share one function: :func:`track_levels` takes arrays (distance, estimated
and true level, failsafe flag), which is what the studies pass from their decision streams;
:func:`track_bus_log` builds those arrays from a decoded bus log (:mod:`tools.logs.table`):
the ECU's status frames against the plant's truth frames, distance from PLANT_Truth.Distance,
frames with a wrong length or E2E CRC left out (and counted). :func:`settled_windows` keeps
the window score, labelled as what it is: windows whose whole road was one level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

#: The level value for "unknown" on the bus (RoadLevel, TrueLevel) and in the classifier.
LEVEL_UNKNOWN = 15
#: ECU_Status.FaultBits: failsafe active (dbc.FAULT_FAILSAFE).
FAULT_FAILSAFE_BIT = 1 << 3
#: LogGdEstimate raw value before the first estimate (int16 minimum).
LOG_GD_RAW_NONE = -32768
#: Classifier window [m] that makes a window "settled", by ECU_Status.SensorUsed (the
#: shipped configurations: axle 180 m, body 360 m; a fused estimate follows the axle's
#: 180 m window after a change, the body's joining once it agrees, so the axle's).
SETTLED_WINDOW_M = {0: 180.0, 1: 360.0, 2: 180.0}
LETTERS = "ABCDEFGH"
#: the messages the tracking reads (a few frames a second: a run's end keeps them whole)
TRACKING_MESSAGES = ("PLANT_Truth", "ECU_Status", "PLANT_VehicleSpeed")


def letter(level: int) -> str:
    """A..H for 0..7, "unknown" otherwise."""
    return LETTERS[level] if 0 <= level <= 7 else "unknown"


@dataclass(frozen=True)
class LevelChange:
    """One change of the true level and how long the ECU took to show it.

    Attributes
    ----------
    at_m : float
        Distance of the change [m] (the first truth sample with the new level).
    from_level, to_level : int
        True level before and after (0..7).
    delay_m : float
        Distance from ``at_m`` to the first confirmed level equal to ``to_level`` [m];
        ``inf`` when it never came before the next change (or the end).
    stretch_m : float
        Length of the new level's stretch [m] (what the ECU had to show it).
    """

    at_m: float
    from_level: int
    to_level: int
    delay_m: float
    stretch_m: float

    @property
    def detected(self) -> bool:
        return math.isfinite(self.delay_m)

    def as_dict(self) -> dict:
        return {"at_m": round(self.at_m, 1), "from": letter(self.from_level), "to": letter(self.to_level),
                "delay_m": round(self.delay_m, 1) if self.detected else "never",
                "stretch_m": round(self.stretch_m, 1)}


@dataclass(frozen=True)
class Tracking:
    """Tracking figures of one run, or pooled over runs (:func:`pool`).

    Attributes
    ----------
    distance_m : float
        Distance with a known true level [m] (the scored distance).
    correct_m, unknown_m, failsafe_m : float
        Of it: with the confirmed level right, with the level unknown, with the failsafe on [m].
    changes : tuple of LevelChange
    switches : int
        Changes of the confirmed level between known levels.
    false_switches : int
        Those that went to a level other than the true one.
    runs : int
        Runs pooled (1 for one run).
    """

    distance_m: float
    correct_m: float
    unknown_m: float
    failsafe_m: float
    changes: tuple[LevelChange, ...] = ()
    switches: int = 0
    false_switches: int = 0
    runs: int = 1

    @property
    def correct_share(self) -> float:
        return self.correct_m / self.distance_m if self.distance_m > 0 else math.nan

    @property
    def unknown_share(self) -> float:
        return self.unknown_m / self.distance_m if self.distance_m > 0 else math.nan

    @property
    def failsafe_share(self) -> float:
        return self.failsafe_m / self.distance_m if self.distance_m > 0 else math.nan

    @property
    def false_switches_per_km(self) -> float:
        return 1000.0 * self.false_switches / self.distance_m if self.distance_m > 0 else math.nan

    @property
    def delays_m(self) -> np.ndarray:
        """Delays of the changes [m], ``inf`` for "never"."""
        return np.array([c.delay_m for c in self.changes], dtype=float)

    @property
    def never(self) -> int:
        """Changes never shown."""
        return sum(not c.detected for c in self.changes)

    @property
    def median_delay_m(self) -> float:
        """Median change delay [m], "never" counted as longer than any (``inf`` if it is the
        median); NaN without changes."""
        d = self.delays_m
        if d.size == 0:
            return math.nan
        d = np.sort(d)
        n = d.size
        mid = d[n // 2] if n % 2 else 0.5 * (d[n // 2 - 1] + d[n // 2])
        return float(mid)

    def as_dict(self) -> dict:
        """The figures as summary.json carries them (shares rounded to 1e-4, metres to 0.1)."""
        def r(x: float, nd: int) -> float | str | None:
            if isinstance(x, float) and math.isnan(x):
                return None
            return "never" if isinstance(x, float) and math.isinf(x) else round(x, nd)

        return {"distance_m": round(self.distance_m, 1), "correct_share": r(self.correct_share, 4),
                "unknown_share": r(self.unknown_share, 4), "failsafe_share": r(self.failsafe_share, 4),
                "median_change_delay_m": r(self.median_delay_m, 1), "changes_never_shown": self.never,
                "switches": self.switches, "false_switches": self.false_switches,
                "false_switches_per_km": r(self.false_switches_per_km, 3), "runs": self.runs,
                "changes": [c.as_dict() for c in self.changes]}


def track_levels(distance_m: Sequence[float], estimated_level: Sequence[int], true_level: Sequence[int],
                 failsafe: Sequence[bool] | None = None, *, end_m: float | None = None) -> Tracking:
    """Tracking figures of one run from step functions of the distance (module docstring).

    Parameters
    ----------
    distance_m : array of float, non-decreasing
        Sample positions [m]. Sample ``i`` holds on ``[distance_m[i], distance_m[i+1])``; the
        last one up to ``end_m``.
    estimated_level : array of int
        Confirmed level at each sample (0..7, 15 = unknown).
    true_level : array of int
        True level at each sample (0..7; anything else = not known, not scored).
    failsafe : array of bool, optional
        Failsafe active at each sample.
    end_m : float, optional
        End of the last sample [m] (default: the last sample's position, so it has no length).

    Returns
    -------
    Tracking
    """
    d = np.asarray(distance_m, dtype=float)
    est = np.asarray(estimated_level, dtype=np.int64)
    true = np.asarray(true_level, dtype=np.int64)
    if not (d.shape == est.shape == true.shape) or d.ndim != 1:
        raise ValueError(f"distance, estimated and true level must be 1-D and equally long, got "
                         f"{d.shape}, {est.shape}, {true.shape}")
    fs = np.zeros(d.shape, bool) if failsafe is None else np.asarray(failsafe, dtype=bool)
    if fs.shape != d.shape:
        raise ValueError(f"failsafe must be as long as the distances, got {fs.shape} and {d.shape}")
    if d.size == 0:
        return Tracking(distance_m=0.0, correct_m=0.0, unknown_m=0.0, failsafe_m=0.0)
    if np.any(np.diff(d) < 0) or not np.all(np.isfinite(d)):
        raise ValueError("distance_m must be finite and non-decreasing")
    end = d[-1] if end_m is None else float(end_m)
    if end < d[-1]:
        raise ValueError(f"end_m must be >= the last distance {d[-1]:g}, got {end:g}")
    length = np.diff(np.append(d, end))
    known = (true >= 0) & (true <= 7)
    scored = length * known
    total = float(scored.sum())
    correct = float(scored[est == true].sum())
    unknown = float(scored[(est < 0) | (est > 7)].sum())
    fs_m = float(scored[fs].sum())
    changes = _changes(d, est, true, known, end)
    switches, false_sw = _switches(est, true, known)
    return Tracking(distance_m=total, correct_m=correct, unknown_m=unknown, failsafe_m=fs_m,
                    changes=tuple(changes), switches=switches, false_switches=false_sw)


def _changes(d: np.ndarray, est: np.ndarray, true: np.ndarray, known: np.ndarray, end: float) -> list[LevelChange]:
    """Each change of the known true level and the distance to the first matching confirmed level."""
    idx = np.flatnonzero(known)
    if idx.size == 0:
        return []
    kt = true[idx]
    starts = idx[1:][kt[1:] != kt[:-1]]        # sample index where a new true level begins
    bounds = list(starts) + [d.size]
    out = []
    for k, s in enumerate(starts):
        stop = bounds[k + 1]
        stretch_end = d[stop] if stop < d.size else end
        prev = true[idx[idx < s][-1]]
        hit = np.flatnonzero(est[s:stop] == true[s])
        delay = float(d[s + hit[0]] - d[s]) if hit.size else math.inf
        out.append(LevelChange(at_m=float(d[s]), from_level=int(prev), to_level=int(true[s]), delay_m=delay,
                               stretch_m=float(stretch_end - d[s])))
    return out


def _switches(est: np.ndarray, true: np.ndarray, known: np.ndarray) -> tuple[int, int]:
    """(switches, false switches) of the confirmed level between known levels (unknown skipped)."""
    ok = (est >= 0) & (est <= 7)
    idx = np.flatnonzero(ok)
    if idx.size < 2:
        return 0, 0
    e = est[idx]
    at = idx[1:][e[1:] != e[:-1]]
    false = int(np.count_nonzero(known[at] & (est[at] != true[at])))
    return int(at.size), false


def pool(runs: Iterable[Tracking]) -> Tracking:
    """Figures pooled over runs: distances summed, changes and switches collected."""
    rs = list(runs)
    return Tracking(distance_m=sum(r.distance_m for r in rs), correct_m=sum(r.correct_m for r in rs),
                    unknown_m=sum(r.unknown_m for r in rs), failsafe_m=sum(r.failsafe_m for r in rs),
                    changes=tuple(c for r in rs for c in r.changes), switches=sum(r.switches for r in rs),
                    false_switches=sum(r.false_switches for r in rs), runs=sum(r.runs for r in rs))


def steps_on_grid(x_grid: Sequence[float], x: Sequence[float], values: Sequence, before=LEVEL_UNKNOWN) -> np.ndarray:
    """The step function ``values`` (value ``i`` from ``x[i]`` on) read at ``x_grid``.

    ``before`` where ``x_grid`` lies before ``x[0]``. For merging a decision stream and a
    truth profile onto one grid for :func:`track_levels`.
    """
    x = np.asarray(x, dtype=float)
    v = np.asarray(values)
    i = np.searchsorted(x, np.asarray(x_grid, dtype=float), side="right") - 1
    out = np.where(i >= 0, v[np.maximum(i, 0)] if v.size else before, before)
    return out


# --------------------------------------------------------------------------- from a bus log
@dataclass(frozen=True)
class BusTrack:
    """The step functions a bus log gives, on one grid (every truth and status frame).

    Attributes
    ----------
    t_s, distance_m : arrays
        Time of each grid point (as logged) and the distance driven there [m].
    estimated_level, true_level : int arrays
        Latest valid ECU_Status.RoadLevel (15 before the first) and PLANT_Truth.TrueLevel
        (15 before the first) at each point.
    failsafe : bool array
        ECU_Status.FaultBits bit 3 of the latest valid status.
    speed_mps : float array
        Latest valid PLANT_VehicleSpeed (NaN before the first).
    end_m : float
        Distance of the log's last truth frame.
    skipped : dict
        Frames left out for a wrong length or E2E CRC, per message.
    """

    t_s: np.ndarray
    distance_m: np.ndarray
    estimated_level: np.ndarray
    true_level: np.ndarray
    failsafe: np.ndarray
    speed_mps: np.ndarray
    end_m: float
    skipped: dict = field(default_factory=dict)

    def tracking(self) -> Tracking:
        return track_levels(self.distance_m, self.estimated_level, self.true_level, self.failsafe,
                            end_m=max(self.end_m, float(self.distance_m[-1])) if self.distance_m.size else None)


def bus_track(log) -> BusTrack:
    """The tracking step functions of a decoded log (:func:`tools.logs.table.read_bus_log`).

    The grid is every valid truth and status frame, in time order; at a point, each signal
    holds the value of its latest valid frame at or before it (a status and a truth frame
    with the same timestamp: both apply). The distance comes from PLANT_Truth.Distance
    (interpolated in time between truth frames).
    """
    truth, status, speed = log["PLANT_Truth"], log["ECU_Status"], log["PLANT_VehicleSpeed"]
    skipped = {m.name: int(len(m) - np.count_nonzero(m.valid)) for m in (truth, status, speed)}
    tv, sv, vv = truth.valid, status.valid, speed.valid
    t_truth, t_status = truth.t_s[tv], status.t_s[sv]
    if t_truth.size == 0:
        z = np.zeros(0)
        return BusTrack(t_s=z, distance_m=z, estimated_level=z.astype(np.int64), true_level=z.astype(np.int64),
                        failsafe=z.astype(bool), speed_mps=z, end_m=0.0, skipped=skipped)
    t = np.union1d(t_truth, t_status)
    true = steps_on_grid(t, t_truth, truth.raw("TrueLevel")[tv])
    est = steps_on_grid(t, t_status, status.raw("RoadLevel")[sv])
    faults = steps_on_grid(t, t_status, status.raw("FaultBits")[sv], before=0)
    speed_mps = steps_on_grid(t, speed.t_s[vv], speed["VehicleSpeed"][vv], before=np.nan).astype(float)
    dist = log.distance_m(t)
    return BusTrack(t_s=t, distance_m=np.maximum.accumulate(dist), estimated_level=est.astype(np.int64),
                    true_level=true.astype(np.int64), failsafe=(faults.astype(np.int64) & FAULT_FAILSAFE_BIT) != 0,
                    speed_mps=speed_mps, end_m=float(truth["Distance"][tv][-1]), skipped=skipped)


def track_bus_log(log) -> Tracking:
    """:func:`track_levels` of a decoded bus log (the ECU's status frames against the truth)."""
    bt = bus_track(log)
    if bt.distance_m.size == 0:
        return Tracking(distance_m=0.0, correct_m=0.0, unknown_m=0.0, failsafe_m=0.0)
    return bt.tracking()


@dataclass(frozen=True)
class SettledWindows:
    """The window score: classifier windows whose whole road was one level.

    A window ends at an ECU_Status frame that carries a new estimate (ClassifierError or
    LogGdEstimate changed); it is ``window_m`` long; it is *settled* when the true level was
    the same over all of it. ``accuracy`` is the share of settled windows whose confirmed
    level (RoadLevel) was right. Windows across a change are counted but not scored.
    """

    window_m: float
    windows: int
    settled: int
    correct: int

    @property
    def accuracy(self) -> float:
        return self.correct / self.settled if self.settled else math.nan

    def as_dict(self) -> dict:
        return {"window_m": self.window_m, "windows": self.windows, "settled": self.settled,
                "correct": self.correct, "accuracy": None if not self.settled else round(self.accuracy, 4)}


def settled_windows(log, window_m: float | None = None) -> SettledWindows:
    """:class:`SettledWindows` of a decoded bus log.

    ``window_m`` default: by the ECU's SensorUsed of the first valid status
    (:data:`SETTLED_WINDOW_M`).
    """
    truth, status = log["PLANT_Truth"], log["ECU_Status"]
    tv, sv = truth.valid, status.valid
    if not np.any(sv) or not np.any(tv):
        return SettledWindows(window_m=float(window_m or 0.0), windows=0, settled=0, correct=0)
    if window_m is None:
        window_m = SETTLED_WINDOW_M.get(int(status.raw("SensorUsed")[sv][0]), 180.0)
    err, lg = status.raw("ClassifierError")[sv], status.raw("LogGdEstimate")[sv]
    level = status.raw("RoadLevel")[sv]
    new = np.ones(err.shape, bool)
    new[1:] = (err[1:] != err[:-1]) | (lg[1:] != lg[:-1])
    new &= lg != LOG_GD_RAW_NONE
    x_end = log.distance_m(status.t_s[sv])[new]
    t_lv = truth.raw("TrueLevel")[tv]
    x_truth = truth["Distance"][tv]
    settled = correct = 0
    for xe, est in zip(x_end, level[new]):
        if xe - window_m < x_truth[0]:
            continue
        inside = (x_truth >= xe - window_m) & (x_truth <= xe)
        first = steps_on_grid([xe - window_m], x_truth, t_lv)[0]
        lv = np.unique(np.append(t_lv[inside], first))
        if lv.size == 1 and 0 <= lv[0] <= 7:
            settled += 1
            correct += int(est == lv[0])
    return SettledWindows(window_m=float(window_m), windows=int(new.sum()), settled=settled, correct=correct)
