"""Drives for level-tracking studies: roads of several segments, per-segment speeds with ramps,
the ECU's classifier on the plant's sensors, scored by distance (no bus).

A :class:`DriveSpec` is what a scenario of ``cdc-sil run`` describes (segments with a level or
a Gd(n0), a speed per segment, ramps of ``ramp_mps2`` inside the new segment) plus a vehicle
variant; a :class:`DriveCase` is one road of it (``seed`` picks the road and the sensor noise
through the study's root seed). :func:`simulate_drives` runs the cases of one spec in one
vectorised plant batch (:func:`plant.simulate.simulate_batch`; all cases of a spec have the
same duration): the road is generated in space, the front and rear wheel read it at the
front axle's position and one wheelbase behind, the true-state hybrid controller runs at the
beta of the true level under the front axle (as the ECU would once it tracks), and the
front-axle and body centre-of-mass sensors are measured with noise and CAN quantisation.
:func:`classify_drive` feeds them, cycle by cycle with the CAN speed (LSB 2^-8 m/s, updated
every 20 ms as PLANT_VehicleSpeed), to the ECU's classifier (fused by default), and
:func:`drive_tracking` scores its confirmed level against the truth with
:func:`tools.verdicts.tracking.track_levels`, the function ``cdc-sil run`` uses on its bus
log, so a study and a SIL run report the same figures the same way.

What a study run does not have that the SIL run has: the valve lag, the bus's transport delay
and the ECU's own control law (the plant here uses true states), as in the calibration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from tools.studies.pipeline import CYCLE_S, FUSED, PLANT_DT_S, sensor_raw

#: PLANT_VehicleSpeed period in control cycles (20 ms).
SPEED_FRAME_CYCLES = 10
#: Road the plant drives before the classifier starts [m] (the vehicle settles on its road).
DRIVE_SETTLE_M = 20.0


@dataclass(frozen=True, kw_only=True)
class DriveSpec:
    """A road of segments at per-segment speeds.

    Attributes
    ----------
    segments : tuple of (length_m, gd_n0_m3, v_kmh)
        The road in driving order; each segment's true level is ``level_of_gd(gd)``.
    ramp_mps2 : float
        Speed changes between segments happen at this rate, inside the new segment.
    body_mass_pct, tyre_pct : float
        Vehicle variant (body mass and inertia, tyre stiffness) [%].
    vehicle : str
        Base vehicle the variant scales: "default" (with stops) or "no_stops"
        (:func:`tools.studies.pipeline.vehicle_params`).
    """

    segments: tuple[tuple[float, float, float], ...]
    ramp_mps2: float = 2.5
    body_mass_pct: float = 0.0
    tyre_pct: float = 0.0
    vehicle: str = "default"

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a drive needs at least one segment")
        for i, (length, gd, v) in enumerate(self.segments):
            if not (length > 0 and gd > 0 and 20.0 < v <= 200.0):
                raise ValueError(f"segments[{i}] must have length_m > 0, gd_n0_m3 > 0 and v_kmh in (20, 200], "
                                 f"got {(length, gd, v)}")
        if not self.ramp_mps2 > 0:
            raise ValueError(f"ramp_mps2 must be > 0, got {self.ramp_mps2}")

    @property
    def length_m(self) -> float:
        return float(sum(s[0] for s in self.segments))

    def speed_points(self) -> tuple[tuple[float, float], ...]:
        """(t_s, v_mps) knots from the classifier's start (x = 0): ramps inside the new segment."""
        from plant.scenario.speed import segment_speed_points

        return segment_speed_points(tuple(_Seg(s[0], s[2] / 3.6) for s in self.segments), self.ramp_mps2)

    def duration_s(self) -> float:
        return float(self.speed_points()[-1][0])

    def true_levels(self) -> np.ndarray:
        from plant.road import level_of_gd

        return np.array([int(level_of_gd(s[1])) for s in self.segments], dtype=np.int64)

    def level_at(self, x_m: np.ndarray) -> np.ndarray:
        """True level of the segment under the front axle at ``x_m`` (the last one beyond the end)."""
        ends = np.cumsum([s[0] for s in self.segments])
        i = np.minimum(np.searchsorted(ends, np.asarray(x_m, dtype=float), side="right"), len(ends) - 1)
        return self.true_levels()[i]


@dataclass(frozen=True)
class _Seg:
    """The two fields :func:`plant.scenario.speed.segment_speed_points` reads."""

    length_m: float
    v_mps: float


@dataclass(frozen=True)
class DriveCase:
    """One road of a spec: ``key`` names it for the seeds (the line, the road index ...)."""

    spec: DriveSpec
    key: tuple

    @property
    def road_key(self) -> tuple:
        return ("drive-road", *self.key)

    @property
    def noise_key(self) -> tuple:
        return ("drive-noise", *self.key)


@dataclass(frozen=True, eq=False)
class DriveSignals:
    """What the ECU would receive on one drive, one entry per 2 ms cycle from its start.

    Attributes
    ----------
    axle_raw, body_raw : int64 arrays
        AccAxleFront (LSB 2^-6 m/s^2) and AccBodyCoM (LSB 2^-10 m/s^2) raw values.
    speed_raw : int64 array
        VehicleSpeed raw (LSB 2^-8 m/s), the latest 20 ms frame.
    x_m : float array
        Front axle position since the classifier's start [m].
    true_level : int64 array
        Level of the segment under the front axle.
    """

    case: DriveCase
    axle_raw: np.ndarray
    body_raw: np.ndarray
    speed_raw: np.ndarray
    x_m: np.ndarray
    true_level: np.ndarray


class ScheduledHybrid:
    """The true-state hybrid controller with a weight per case and control step (a schedule).

    ``beta[case, k]`` applies at the k-th call (one call per control period of the batch).
    """

    def __init__(self, beta: np.ndarray) -> None:
        from plant.reference_control import HybridController

        self._beta = np.asarray(beta, dtype=float)
        self._k = 0
        self._ctrl = HybridController(beta=self._beta[:, 0])

    def currents_a(self, x, cp):
        k = min(self._k, self._beta.shape[1] - 1)
        self._ctrl.beta = self._beta[:, k]
        self._k += 1
        return self._ctrl.currents_a(x, cp)


def simulate_drives(cases: Sequence[DriveCase], *, root_seed: int, sigma_mps2: float = 0.05,
                    settle_m: float = DRIVE_SETTLE_M) -> list[DriveSignals]:
    """The sensors of every case of one spec, in one plant batch (module docstring)."""
    from plant.road import RoadSegment, generate_road_profile
    from plant.road.inputs import axle_inputs
    from plant.simulate import simulate_batch
    from plant.speed_profile import PiecewiseLinearSpeed
    from plant.uncertainty import scaled_params
    from tools.calibration.build import BETA_BY_LEVEL
    from tools.studies.sweep import case_seed

    specs = {c.spec for c in cases}
    if len(specs) != 1:
        raise ValueError(f"the cases of one batch must share one spec, got {len(specs)}")
    spec = specs.pop()
    from tools.studies.pipeline import vehicle_params

    base = vehicle_params(spec.vehicle)
    pts = spec.speed_points()
    v0 = pts[0][1]
    t_settle = settle_m / v0
    # the plant's time axis starts settle_m before the classifier: shift the knots
    speed = PiecewiseLinearSpeed(((0.0, v0),) + tuple((t + t_settle, v) for t, v in pts))
    duration = math.floor((t_settle + spec.duration_s()) / CYCLE_S) * CYCLE_S
    n_steps = int(round(duration / PLANT_DT_S))
    t = np.arange(n_steps + 1) * PLANT_DT_S
    x = speed.positions_m(t) - settle_m          # front axle position from the classifier's start
    segs = [RoadSegment(length_m=settle_m + spec.segments[0][0], gd_n0_m3=spec.segments[0][1])]
    segs += [RoadSegment(length_m=s[0], gd_n0_m3=s[1]) for s in spec.segments[1:]]
    q1s, q2s = [], []
    for c in cases:
        prof = generate_road_profile(segs, case_seed(*c.road_key, root_seed=root_seed),
                                     lead_in_m=base.wheelbase_m + 10.0)
        q1, q2 = axle_inputs(prof, np.minimum(x + settle_m, prof.x_end_m), base.wheelbase_m)
        q1s.append(q1)
        q2s.append(q2)
    steps = int(round(CYCLE_S / PLANT_DT_S))
    x_ctrl = x[::steps]
    beta_by_level = np.array([BETA_BY_LEVEL[k] for k in range(8)], dtype=float)
    beta = np.tile(beta_by_level[spec.level_at(np.maximum(x_ctrl, 0.0))], (len(cases), 1))
    params = [scaled_params(spec.body_mass_pct, spec.tyre_pct, base) for _ in cases]
    res = simulate_batch(params, np.array(q1s), np.array(q2s), ScheduledHybrid(beta), dt_s=PLANT_DT_S,
                         control_period_steps=steps)
    start = int(round(t_settle / CYCLE_S))
    x_cyc = x[start * steps::steps]
    n = x_cyc.size
    v_cyc = speed.speed_mps(t[start * steps::steps])
    # PLANT_VehicleSpeed every 20 ms, held in between (the ECU uses the latest frame)
    held = v_cyc[(np.arange(n) // SPEED_FRAME_CYCLES) * SPEED_FRAME_CYCLES]
    speed_raw = np.floor(held * 256.0 + 0.5).astype(np.int64)
    true = spec.level_at(np.maximum(x_cyc, 0.0))
    out = []
    for i, c in enumerate(cases):
        raws = {s: sensor_raw(res, i, s, sigma_mps2, c.noise_key, root_seed, start_cycle=start)[:n]
                for s in ("axle", "body")}
        out.append(DriveSignals(case=c, axle_raw=raws["axle"], body_raw=raws["body"], speed_raw=speed_raw,
                                x_m=x_cyc, true_level=true))
    return out


@dataclass(frozen=True)
class Decision:
    """One classifier output: the cycle it came in and what it said."""

    cycle: int
    level: int
    raw_level: int
    valid: bool
    log_gd: float
    fault_bits: int
    used: str = ""


@dataclass(frozen=True, eq=False)
class DriveResult:
    """A drive's decisions and tracking figures (picklable, small)."""

    key: tuple
    decisions: tuple[Decision, ...]
    tracking: object
    settled: tuple[int, int] = field(default=(0, 0))  # (settled windows, correct)


def classify_drive(sig: DriveSignals, sensor: str = FUSED, *, tables_mode: str = "ecu",
                   tables_path: str | None = None, float_ref: bool = False,
                   classifier=None) -> list[Decision]:
    """Feed one drive to the ECU's classifier (``sensor`` "fused", "axle" or "body"), cycle
    by cycle as the ECU app does; every output, in order."""
    from tools.studies.pipeline import _classifier, _fused_classifier

    if classifier is None:
        classifier = (_fused_classifier(None, None, tables_mode, tables_path, float_ref) if sensor == FUSED
                      else _classifier(sensor, None, tables_mode, tables_path, float_ref))
    classifier.reset()
    out: list[Decision] = []
    speeds = sig.speed_raw.tolist()
    if sensor == FUSED:
        push = classifier.push_samples
        for i, (a, b, v) in enumerate(zip(sig.axle_raw.tolist(), sig.body_raw.tolist(), speeds)):
            o = push(a, b, v)
            if o is not None:
                out.append(Decision(cycle=i, level=o.level, raw_level=o.raw_level, valid=o.valid, log_gd=o.log_gd,
                                    fault_bits=o.fault_bits, used=classifier.last_used or ""))
    else:
        raw = sig.axle_raw if sensor == "axle" else sig.body_raw
        push = classifier.push_sample
        for i, (a, v) in enumerate(zip(raw.tolist(), speeds)):
            o = push(a, v)
            if o is not None:
                out.append(Decision(cycle=i, level=o.level, raw_level=o.raw_level, valid=o.valid, log_gd=o.log_gd,
                                    fault_bits=o.fault_bits))
    return out


def confirmed_by_cycle(n_cycles: int, decisions: Sequence[Decision]) -> np.ndarray:
    """The confirmed level at every cycle (unknown before the first output), as the ECU holds it."""
    from tools.verdicts.tracking import LEVEL_UNKNOWN

    est = np.full(n_cycles, LEVEL_UNKNOWN, dtype=np.int64)
    for d in decisions:
        est[d.cycle:] = d.level
    return est


def drive_tracking(sig: DriveSignals, decisions: Sequence[Decision]):
    """:func:`tools.verdicts.tracking.track_levels` of a drive's confirmed level against its truth."""
    from tools.verdicts.tracking import track_levels

    est = confirmed_by_cycle(sig.x_m.size, decisions)
    change = np.ones(est.size, bool)
    change[1:] = (est[1:] != est[:-1]) | (sig.true_level[1:] != sig.true_level[:-1])
    idx = np.flatnonzero(change)
    return track_levels(sig.x_m[idx], est[idx], sig.true_level[idx], end_m=float(sig.x_m[-1]))


def settled_window_score(sig: DriveSignals, decisions: Sequence[Decision], window_m: float) -> tuple[int, int]:
    """(settled, correct): valid outputs whose last ``window_m`` of road was one level, and of
    them those whose confirmed level was that level (the window score, labelled as such)."""
    settled = correct = 0
    for d in decisions:
        if not d.valid:
            continue
        x = sig.x_m[d.cycle]
        if x < window_m:
            continue
        lo = np.searchsorted(sig.x_m, x - window_m)
        lv = np.unique(sig.true_level[lo:d.cycle + 1])
        if lv.size == 1:
            settled += 1
            correct += int(d.level == lv[0])
    return settled, correct
