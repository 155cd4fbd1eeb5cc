"""The accuracy benchmark past the paper (pure compute): levels A-F, 30-120 km/h, the
uncertainty grid, both sensors, roads that change class.

Uniform roads
    For every speed, level, plant variant and seed: a road whose Gd(n0) is drawn
    log-uniformly anywhere inside the class (:func:`plant.road.draw_gd_in_class`, keyed by
    level and seed, shared by every variant and speed), driven at constant speed with the
    plant's true-state hybrid controller at the calibration's beta for the true level (the
    roads of a level are stratified across the class, :func:`drawn_gd`). Every
    **full** window of the fixed-point classifier (the number of Welch segments the ECU
    averages at that speed) is scored: its own decision (``raw_level``) against the drawn
    class. Each window also carries the Gd(n0) of the road actually driven under it (a
    Welch fit of the front-wheel input over the window's stretch), so a miss can be split
    into "the classifier read the road wrong" and "this stretch of road is not the class it
    was drawn from" (a finite road scatters by 0.1-0.3 decades, docs/model.md#roughness-from-the-iso-class).
Changing roads
    Two segments (class X then Y, class centres), nominal vehicle: the detection delay is
    the road driven after the boundary until the ECU's *confirmed* level (the anti-chatter
    rule) first shows Y, and until the window's own decision first does.

Sensors
    "axle" and "body": each classifier alone (the ECU with ``classifier_sensor`` "axle" or
    "body"). "fused": the ECU's default classifier, :class:`ecu.classifier.fused.FusedClassifier`
    (both classifiers and the integer fusion rule, fed cycle by cycle as the ECU app feeds
    it, :func:`tools.studies.pipeline.classify_fused_stream`) on the very same raw integers
    as the two single-sensor rows (common random numbers). A fused output is scored once the
    latest axle and body outputs behind it are both full windows; its ``used`` column says
    what the fusion rule took (the mean, or one sensor alone) and its driven-road Gd is the
    mean of the axle's and the body's window stretch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from tools.studies.pipeline import (
    CYCLE_S,
    DEFAULT_SETTLE_M,
    FUSED,
    FUSED_INPUTS,
    Run,
    classify_fused_stream,
    classify_stream,
    road_log_gd,
    sensor_raw,
    simulate_group,
    window_geometry,
)
from tools.studies.robustness import signed_vehicles

LEVELS = (0, 1, 2, 3, 4, 5)
SPEEDS_KMH = (30.0, 50.0, 70.0, 90.0, 120.0)
#: Vehicle sets: the nominal vehicle; the paper's "reasonable" uncertainty (up to +15 % mass,
#: +-20 % tyre); the whole grid of Tables 5/6.
VEHICLE_SETS = {
    "nominal": [(0.0, 0.0)],
    "reasonable": signed_vehicles((15.0, 0.0), (20.0, 0.0)),
    "grid": signed_vehicles(),
}
#: Transitions of the changing-road runs (from, to): one and two classes apart, both ways.
TRANSITIONS = ((2, 4), (4, 2), (0, 2), (2, 0), (1, 2), (2, 3), (3, 2), (2, 1))
#: Bytes the plant batch of one chunk may take (states + outputs, float64).
CHUNK_BYTES = 700e6
_BYTES_PER_CASE_STEP = 8 * (8 + 16)


def beta_for_level(level: int) -> float:
    """The calibration's hybrid weight for a level (the ECU schedules beta by level)."""
    from tools.calibration.build import BETA_BY_LEVEL

    return float(BETA_BY_LEVEL[level])


@dataclass(frozen=True, kw_only=True)
class AccuracySpec:
    """Everything the accuracy workers need (picklable)."""

    levels: tuple[int, ...] = LEVELS
    speeds_kmh: tuple[float, ...] = SPEEDS_KMH
    vehicles: tuple[tuple[float, float], ...] = tuple(VEHICLE_SETS["grid"])
    seeds: int = 3
    sigma_mps2: float = 0.05
    sensors: tuple[str, ...] = ("axle", "body", FUSED)
    root_seed: int = 0
    settle_m: float = DEFAULT_SETTLE_M
    extra_hops: int = 3
    tables_mode: str = "ecu"
    tables_path: str | None = None
    transitions: tuple[tuple[int, int], ...] = TRANSITIONS
    transition_speeds_kmh: tuple[float, ...] = (50.0, 100.0)
    transition_seeds: int = 2
    transition_tail_m: float = 500.0
    transition_sensors: tuple[str, ...] | None = None
    window_m: tuple[tuple[str, int], ...] = ()
    vehicle: str = "default"

    def window_of(self, sensor: str) -> int | None:
        """Classifier window override of ``sensor`` [m], None for the ECU's default."""
        return dict(self.window_m).get(sensor)

    @property
    def change_sensors(self) -> tuple[str, ...]:
        """Sensors scored on the changing roads (default: all of ``sensors``)."""
        return self.transition_sensors or self.sensors

    def road_m(self, speed_kmh: float) -> float:
        """Scored road of a uniform run: the slowest sensor's first full window + extra hops."""
        need = 0.0
        for s in inputs_of(self.sensors):
            g = window_geometry(s, speed_kmh, self.window_of(s))
            need = max(need, (g.first_window_cycles + self.extra_hops * g.hop_cycles) * CYCLE_S * speed_kmh / 3.6)
        return math.ceil(need) + 1.0

    def lead_m(self, speed_kmh: float) -> float:
        """First segment of a changing road: the slowest sensor's first full window + 2 hops."""
        need = max((window_geometry(s, speed_kmh, self.window_of(s)).first_window_cycles
                    + 2 * window_geometry(s, speed_kmh, self.window_of(s)).hop_cycles)
                   * CYCLE_S * speed_kmh / 3.6 for s in inputs_of(self.change_sensors))
        return math.ceil(need)


def inputs_of(sensors: Sequence[str]) -> tuple[str, ...]:
    """The physical sensors behind ``sensors`` ("fused" reads the axle and the body), in order."""
    out: list[str] = []
    for s in sensors:
        for x in (FUSED_INPUTS if s == FUSED else (s,)):
            if x not in out:
                out.append(x)
    return tuple(out)


def classify_runs(spec: "AccuracySpec", sensors: Sequence[str], raws: dict, speed_kmh: float) -> dict:
    """Windows of each of ``sensors`` for one run: {sensor: (windows, full)}; ``full(w)`` tells
    whether an output stands on full windows. ``raws``: raw integers per physical sensor."""
    out = {}
    for sensor in sensors:
        if sensor == FUSED:
            ga, gb = (window_geometry(s, speed_kmh, spec.window_of(s)) for s in FUSED_INPUTS)
            wins = classify_fused_stream(raws["axle"], raws["body"], ga.speed_raw, window_m=dict(spec.window_m),
                                         tables_mode=spec.tables_mode, tables_path=spec.tables_path)
            out[sensor] = (wins, lambda w, ka=ga.k_target, kb=gb.k_target:
                           w.axle_segments >= ka and w.body_segments >= kb)
        else:
            geo = window_geometry(sensor, speed_kmh, spec.window_of(sensor))
            wins = classify_stream(raws[sensor], geo.speed_raw, sensor, window_m=spec.window_of(sensor),
                                   tables_mode=spec.tables_mode, tables_path=spec.tables_path)
            out[sensor] = (wins, lambda w, k=geo.k_target: w.n_segments >= k)
    return out


@dataclass(frozen=True)
class UniformCase:
    """One run: (level, vehicle, seed); the Gd draw is keyed by level and seed only."""

    level: int
    body_mass_pct: float
    tyre_pct: float
    seed: int


@dataclass(frozen=True)
class UniformChunk:
    spec: AccuracySpec
    speed_kmh: float
    cases: tuple[UniformCase, ...]


@dataclass(frozen=True)
class WindowRecord:
    """One full window of a uniform run."""

    sensor: str
    speed_kmh: float
    level: int
    log_gd_true: float
    body_mass_pct: float
    tyre_pct: float
    seed: int
    x_end_m: float
    raw_level: int
    confirmed_level: int
    error: float
    log_gd_est: float
    log_gd_road: float
    clipped: bool
    used: str = ""


def drawn_gd(level: int, seed: int, root_seed: int, n_seeds: int = 1) -> float:
    """The Gd(n0) [m^3] of (level, seed): inside the class, the same for every variant and speed.

    Log-uniform over the class as :func:`plant.road.draw_gd_in_class`, but stratified over the
    ``n_seeds`` roads of a level: road ``s`` falls in the ``s``-th of ``n_seeds`` equal slices
    of the class (a uniform draw inside the slice), so a few roads already cover the class
    from boundary to boundary instead of clustering by chance.
    """
    from plant.road import class_bounds_gd_n0_m3
    from tools.studies.sweep import case_rng

    lower, upper = class_bounds_gd_n0_m3(level)
    u = (seed + case_rng("accuracy-gd", level, seed, n_seeds, root_seed=root_seed).uniform()) / n_seeds
    return min(lower * 4.0 ** u, float(np.nextafter(upper, 0.0)))


def run_uniform_chunk(chunk: UniformChunk) -> list[WindowRecord]:
    """Sweep worker: one plant batch at one speed, every full window of every sensor."""
    from ecu.classifier.types import FAULT_ACC_CLIPPED

    spec, v_kmh = chunk.spec, chunk.speed_kmh
    length = spec.road_m(v_kmh)
    runs = [Run(body_mass_pct=c.body_mass_pct, tyre_pct=c.tyre_pct,
                segments=((length, drawn_gd(c.level, c.seed, spec.root_seed, spec.seeds)),),
                road_key=("accuracy-road", c.level, c.seed), noise_key=("accuracy-noise", c.level, c.seed, v_kmh),
                beta=beta_for_level(c.level)) for c in chunk.cases]
    res = simulate_group(runs, v_kmh, spec.settle_m, spec.root_seed, spec.vehicle)
    v = v_kmh / 3.6
    start = int(round(spec.settle_m / v / CYCLE_S))
    steps = int(round(CYCLE_S / res.dt_s))
    ds = v * res.dt_s
    out = []
    for i, (c, r) in enumerate(zip(chunk.cases, runs)):
        lg_true = math.log10(r.segments[0][1])
        raws = {s: sensor_raw(res, i, s, spec.sigma_mps2, r.noise_key, spec.root_seed, start_cycle=start)
                for s in inputs_of(spec.sensors)}
        for sensor, (wins, full) in classify_runs(spec, spec.sensors, raws, v_kmh).items():
            geos = [window_geometry(s, v_kmh, spec.window_of(s)) for s in inputs_of((sensor,))]
            for w in wins:
                if not full(w):
                    continue
                end = (start + w.cycle + 1) * steps
                road = [road_log_gd(res.q_front_m[i, max(0, end - int(round(g.span_m / ds))):end], ds, g)
                        for g in geos]
                out.append(WindowRecord(
                    sensor=sensor, speed_kmh=v_kmh, level=c.level, log_gd_true=lg_true,
                    body_mass_pct=c.body_mass_pct, tyre_pct=c.tyre_pct, seed=c.seed,
                    x_end_m=(w.cycle + 1) * CYCLE_S * v, raw_level=w.raw_level, confirmed_level=w.level,
                    error=w.error, log_gd_est=w.log_gd,
                    log_gd_road=float(np.mean(road)),
                    clipped=bool(w.fault_bits & FAULT_ACC_CLIPPED), used=getattr(w, "used", "")))
    return out


@dataclass(frozen=True)
class TransitionChunk:
    spec: AccuracySpec
    speed_kmh: float
    cases: tuple[tuple[int, int, int], ...]  # (from_level, to_level, seed)


@dataclass(frozen=True)
class TransitionRecord:
    """Detection of one class change by one sensor."""

    sensor: str
    speed_kmh: float
    from_level: int
    to_level: int
    seed: int
    boundary_m: float
    settled_before: bool
    delay_confirmed_m: float
    delay_raw_m: float
    span_m: float


def run_transition_chunk(chunk: TransitionChunk) -> list[TransitionRecord]:
    """Sweep worker: the changing roads of one speed in one batch."""
    from plant.road import iso_gd_n0_m3

    spec, v_kmh = chunk.spec, chunk.speed_kmh
    lead = spec.lead_m(v_kmh)
    runs = [Run(body_mass_pct=0.0, tyre_pct=0.0,
                segments=((lead, iso_gd_n0_m3(a)), (spec.transition_tail_m, iso_gd_n0_m3(b))),
                road_key=("accuracy-change", a, b, s), noise_key=("accuracy-change-noise", a, b, s, v_kmh),
                beta=beta_for_level(a)) for a, b, s in chunk.cases]
    res = simulate_group(runs, v_kmh, spec.settle_m, spec.root_seed, spec.vehicle)
    v = v_kmh / 3.6
    start = int(round(spec.settle_m / v / CYCLE_S))
    out = []
    for i, ((a, b, s), r) in enumerate(zip(chunk.cases, runs)):
        raws = {s: sensor_raw(res, i, s, spec.sigma_mps2, r.noise_key, spec.root_seed, start_cycle=start)
                for s in inputs_of(spec.change_sensors)}
        for sensor, (wins, _full) in classify_runs(spec, spec.change_sensors, raws, v_kmh).items():
            span = max(window_geometry(s, v_kmh, spec.window_of(s)).span_m for s in inputs_of((sensor,)))
            xs = [(w.cycle + 1) * CYCLE_S * v for w in wins]
            before = [w for w, x in zip(wins, xs) if x <= lead]
            settled = bool(before) and before[-1].level == a
            after = [(w, x) for w, x in zip(wins, xs) if x > lead]
            conf = next((x - lead for w, x in after if w.level == b), math.nan)
            rawd = next((x - lead for w, x in after if w.raw_level == b), math.nan)
            out.append(TransitionRecord(sensor=sensor, speed_kmh=v_kmh, from_level=a, to_level=b, seed=s,
                                        boundary_m=lead, settled_before=settled, delay_confirmed_m=conf,
                                        delay_raw_m=rawd, span_m=span))
    return out


def uniform_chunks(spec: AccuracySpec) -> list[UniformChunk]:
    """Per speed, the runs split so that a chunk's plant batch stays within :data:`CHUNK_BYTES`;
    slow speeds (long runs) first, so two workers finish together."""
    out = []
    for v in sorted(spec.speeds_kmh):
        steps = (spec.settle_m + spec.road_m(v)) / (v / 3.6) / 1e-3
        cap = max(1, int(CHUNK_BYTES // (steps * _BYTES_PER_CASE_STEP)))
        cases = [UniformCase(lv, m, t, s) for lv in spec.levels for (m, t) in spec.vehicles for s in range(spec.seeds)]
        n = -(-len(cases) // cap)
        size = -(-len(cases) // n)
        out.extend(UniformChunk(spec, v, tuple(cases[k:k + size])) for k in range(0, len(cases), size))
    return out


def transition_chunks(spec: AccuracySpec) -> list[TransitionChunk]:
    cases = tuple((a, b, s) for a, b in spec.transitions for s in range(spec.transition_seeds))
    return [TransitionChunk(spec, v, cases) for v in sorted(spec.transition_speeds_kmh)] if cases else []


def run_accuracy(spec: AccuracySpec, options=None) -> tuple[list[WindowRecord], list[TransitionRecord]]:
    """Both parts on the sweep engine."""
    from tools.studies.sweep import run_cases

    uni = run_cases(run_uniform_chunk, uniform_chunks(spec), options, label="accuracy uniform")
    tra = run_cases(run_transition_chunk, transition_chunks(spec), options, label="accuracy changing roads")
    return [r for p in uni for r in p], [r for p in tra for r in p]


# --------------------------------------------------------------------------- metrics
def in_set(r: WindowRecord, vehicles: Sequence[tuple[float, float]]) -> bool:
    return (r.body_mass_pct, r.tyre_pct) in set(vehicles)


def confusion(records: Sequence[WindowRecord], n_levels: int = 8) -> np.ndarray:
    """Counts ``[true, estimated]`` of the windows' own decisions."""
    m = np.zeros((n_levels, n_levels), dtype=int)
    for r in records:
        if r.raw_level < n_levels:
            m[r.level, r.raw_level] += 1
    return m


def accuracy(records: Sequence[WindowRecord], realised: bool = False) -> float:
    """Fraction of windows whose decision equals the drawn class (or the class of the road
    actually driven under the window, with ``realised``)."""
    from plant.road import level_of_gd

    if not records:
        return math.nan
    if realised:
        ok = [r.raw_level == level_of_gd(10.0 ** r.log_gd_road) for r in records if math.isfinite(r.log_gd_road)]
        return sum(ok) / len(ok) if ok else math.nan
    return sum(r.raw_level == r.level for r in records) / len(records)


def accuracy_by(records: Sequence[WindowRecord], key) -> dict:
    """Accuracy per value of ``key(record)``, keys sorted."""
    groups: dict = {}
    for r in records:
        groups.setdefault(key(r), []).append(r)
    return {k: (accuracy(v), len(v)) for k, v in sorted(groups.items())}


def log_gd_errors(records: Sequence[WindowRecord]) -> dict[str, float]:
    """Bias and spread [decades] of the estimate against the drawn and the driven road."""
    est = np.array([r.log_gd_est for r in records])
    true = np.array([r.log_gd_true for r in records])
    road = np.array([r.log_gd_road for r in records])
    ok = np.isfinite(road)
    d = est - true
    med = float(np.median(d)) if len(d) else math.nan
    return {"bias_vs_drawn": float(np.mean(d)) if len(est) else math.nan,
            "median_vs_drawn": med,
            "robust_sd_vs_drawn": float(1.4826 * np.median(np.abs(d - med))) if len(d) else math.nan,
            "sd_vs_drawn": float(np.std(est - true)) if len(est) else math.nan,
            "bias_vs_road": float(np.mean(est[ok] - road[ok])) if ok.any() else math.nan,
            "sd_vs_road": float(np.std(est[ok] - road[ok])) if ok.any() else math.nan,
            "sd_road_vs_drawn": float(np.std(road[ok] - true[ok])) if ok.any() else math.nan}


#: log10 width of an ISO class (a factor 4 in Gd).
CLASS_WIDTH_DEC = math.log10(4.0)
#: Edges [decades] of the "distance from the nearest class boundary" bins.
BOUNDARY_BINS_DEC = (0.0, 0.05, 0.1, 0.2, CLASS_WIDTH_DEC / 2 + 1e-9)


def boundary_distance_dec(log_gd: float) -> float:
    """Distance of log10 Gd(n0) from the nearest ISO class boundary [decades] (0..0.301)."""
    lo = math.log10(16e-6 / 2.0)
    frac = ((log_gd - lo) / CLASS_WIDTH_DEC) % 1.0
    return min(frac, 1.0 - frac) * CLASS_WIDTH_DEC


def accuracy_by_boundary_distance(records: Sequence[WindowRecord]) -> list[tuple[float, float, float, int]]:
    """(lo, hi, accuracy, windows) per bin of the drawn road's distance from a class boundary."""
    out = []
    for lo, hi in zip(BOUNDARY_BINS_DEC, BOUNDARY_BINS_DEC[1:]):
        sel = [r for r in records if lo <= boundary_distance_dec(r.log_gd_true) < hi]
        out.append((lo, hi, accuracy(sel), len(sel)))
    return out


def expected_accuracy(bias_dec: float, sd_dec: float, width_dec: float = CLASS_WIDTH_DEC) -> float:
    """Share of correct windows for roads drawn uniformly inside a class when the estimate is
    off by a Gaussian error (bias, sd) [decades]: what a spread of that size alone costs.

    ``(1/w) * integral_0^w P(0 <= x + e < w) dx`` with ``e ~ N(bias, sd^2)``.
    """
    from scipy.stats import norm

    if sd_dec <= 0:
        return max(0.0, 1.0 - abs(bias_dec) / width_dec)
    x = np.linspace(0.0, width_dec, 401)
    p = norm.cdf((width_dec - x - bias_dec) / sd_dec) - norm.cdf((-x - bias_dec) / sd_dec)
    return float(np.trapezoid(p, x) / width_dec) if hasattr(np, "trapezoid") else float(np.trapz(p, x) / width_dec)
