"""Tables 5 and 6 of the paper through the fixed-point ECU classifier (pure compute).

The grid (paper section 3): body mass and pitch inertia 0 / +15 / +30 %, tyre stiffness
0 / +-20 / +-40 %, noise sigma 0.05 / 0.2 m/s^2: 18 cases per sensor, and each "+-X %" case
is run with both signs (so 30 variants per sensor). Class C at 50 km/h, the plant's
true-state hybrid controller at beta 0.8, the classifier's transfer tables calibrated on the
nominal vehicle (the perturbed vehicle is the plant, the ECU does not know it).

One plant run per (vehicle, seed) serves every sensor and both sigmas (the noise is added
after the simulation), so Tables 5 and 6 together cost 15 vehicles x seeds plant runs. The
score of a run is the classifier's **first full window** (the number of Welch segments the
ECU averages at that speed): the road is ``settle_m`` of run-in plus the window's span,
longer than the paper's 100 m because the ECU's window is 180 m (axle) / 360 m (body).
"""

from __future__ import annotations

import math
import statistics
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterable, Sequence

from tools.studies.paper_tables import LEVEL_NAMES, paper_row
from tools.studies.pipeline import (
    DEFAULT_SETTLE_M,
    Run,
    classify_stream,
    sensor_raw,
    simulate_group,
    window_geometry,
)

BODY_MASS_PCT = (30.0, 15.0, 0.0)
TYRE_PCT = (40.0, 20.0, 0.0)
SIGMAS_MPS2 = (0.05, 0.2)
LEVEL_C = 2


def signed_vehicles(body_mass_pct: Sequence[float] = BODY_MASS_PCT,
                    tyre_pct: Sequence[float] = TYRE_PCT) -> list[tuple[float, float]]:
    """(mass %, signed tyre %) of every plant variant, in the paper's row order, + before -."""
    out = []
    for m in body_mass_pct:
        for t in tyre_pct:
            out.extend([(m, t), (m, -t)] if t else [(m, 0.0)])
    return out


@dataclass(frozen=True, kw_only=True)
class RobustnessSpec:
    """What a Table 5/6 run computes (everything a worker needs; picklable).

    Attributes
    ----------
    sensors : tuple of str
        ``("axle",)`` for Table 5, ``("body",)`` for Table 6, both for the benchmark.
    seeds : int
        Road (and noise) seeds per case.
    root_seed : int
        Study seed; with the case keys it fixes every random draw.
    level : int
        True road class (2 = C).
    speed_kmh, beta : float
        Constant speed and hybrid weight of the plant's controller.
    settle_m : float
        Run-in before the classifier starts [m].
    window_m : tuple of (sensor, metres)
        Window overrides; default the ECU's shipped windows.
    tables_mode, tables_path : str, str or None
        Classifier tables (see :func:`tools.studies.pipeline.load_tables`).
    float_ref : bool
        Use the float reference classifier instead of the fixed-point one.
    """

    sensors: tuple[str, ...] = ("axle",)
    seeds: int = 4
    root_seed: int = 0
    level: int = LEVEL_C
    speed_kmh: float = 50.0
    beta: float = 0.8
    settle_m: float = DEFAULT_SETTLE_M
    window_m: tuple[tuple[str, int], ...] = ()
    tables_mode: str = "ecu"
    tables_path: str | None = None
    float_ref: bool = False
    sigmas_mps2: tuple[float, ...] = SIGMAS_MPS2

    def window_of(self, sensor: str) -> int | None:
        return dict(self.window_m).get(sensor)

    def road_m(self) -> float:
        """Scored road after the run-in [m]: the longest first full window of the sensors + 1 m."""
        return max(window_geometry(s, self.speed_kmh, self.window_of(s)).first_window_cycles
                   for s in self.sensors) * 0.002 * self.speed_kmh / 3.6 + 1.0


@dataclass(frozen=True)
class Chunk:
    """A sweep case: some plant variants x all seeds, one vectorised batch."""

    spec: RobustnessSpec
    vehicles: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class RunResult:
    """The first full window of one (vehicle, seed, sensor, sigma)."""

    sensor: str
    body_mass_pct: float
    tyre_pct: float
    sigma_mps2: float
    seed: int
    valid: bool
    level: int
    error: float
    log_gd: float
    n_segments: int
    first_pass_level: int
    window_end_m: float


def _runs(spec: RobustnessSpec, vehicles: Iterable[tuple[float, float]]) -> list[Run]:
    from plant.road import iso_gd_n0_m3

    gd = iso_gd_n0_m3(spec.level)
    length = spec.road_m()
    return [Run(body_mass_pct=m, tyre_pct=t, segments=((length, gd),),
                road_key=("robustness-road", spec.level, spec.speed_kmh, s),
                noise_key=("robustness-noise", spec.level, spec.speed_kmh, s), beta=spec.beta)
            for m, t in vehicles for s in range(spec.seeds)]


@dataclass(frozen=True)
class SensorRun:
    """Stage-2 work item: one (vehicle, seed, sensor, sigma) with its raw CAN integers."""

    spec: RobustnessSpec
    body_mass_pct: float
    tyre_pct: float
    seed: int
    sensor: str
    sigma_mps2: float
    raw: object  # numpy int32 array, one sample per 2 ms cycle from the end of the run-in


def simulate_chunk(chunk: Chunk) -> tuple[list[SensorRun], dict[str, float]]:
    """Stage 1: the chunk's plant runs in one batch, measured by every sensor at every sigma."""
    import time

    import numpy as np

    spec = chunk.spec
    t0 = time.perf_counter()
    runs = _runs(spec, chunk.vehicles)
    res = simulate_group(runs, spec.speed_kmh, spec.settle_m, spec.root_seed)
    t1 = time.perf_counter()
    start = int(round(spec.settle_m / (spec.speed_kmh / 3.6) / 0.002))
    items = []
    for c, r in enumerate(runs):
        for sensor in spec.sensors:
            for sigma in spec.sigmas_mps2:
                raw = sensor_raw(res, c, sensor, sigma, r.noise_key, spec.root_seed, start_cycle=start)
                items.append(SensorRun(spec, r.body_mass_pct, r.tyre_pct, r.road_key[-1], sensor, sigma,
                                       raw.astype(np.int32)))
    return items, {"plant_s": t1 - t0, "sensor_s": time.perf_counter() - t1, "plant_cases": len(runs),
                   "plant_steps": res.n_steps}


def classify_items(items: Sequence[SensorRun]) -> tuple[list[RunResult], dict[str, float]]:
    """Stage 2: the first full window of each item through the classifier."""
    import time

    t0 = time.perf_counter()
    out, cycles = [], 0
    for it in items:
        spec = it.spec
        v = spec.speed_kmh / 3.6
        geo = window_geometry(it.sensor, spec.speed_kmh, spec.window_of(it.sensor))
        wins = classify_stream(it.raw, geo.speed_raw, it.sensor, window_m=spec.window_of(it.sensor),
                               tables_mode=spec.tables_mode, tables_path=spec.tables_path,
                               float_ref=spec.float_ref, stop_at_segments=geo.k_target)
        cycles += wins[-1].cycle + 1 if wins else len(it.raw)
        full = [w for w in wins if w.n_segments >= geo.k_target]
        if full:
            w = full[0]
            out.append(RunResult(it.sensor, it.body_mass_pct, it.tyre_pct, it.sigma_mps2, it.seed, True,
                                 w.raw_level, w.error, w.log_gd, w.n_segments, w.first_pass_level,
                                 (w.cycle + 1) * 0.002 * v))
        else:
            out.append(RunResult(it.sensor, it.body_mass_pct, it.tyre_pct, it.sigma_mps2, it.seed, False, 15,
                                 math.nan, math.nan, 0, 15, math.nan))
    return out, {"classifier_s": time.perf_counter() - t0, "classifier_runs": len(items),
                 "classifier_cycles": cycles}


def run_chunk(chunk: Chunk) -> list[RunResult]:
    """Both stages of a chunk in this process (serial reference of :func:`run_robustness`)."""
    items, _tm = simulate_chunk(chunk)
    return classify_items(items)[0]


def chunks_for(spec: RobustnessSpec, n_chunks: int) -> list[Chunk]:
    """The plant variants split into ``n_chunks`` contiguous groups (about equal)."""
    veh = signed_vehicles()
    n = max(1, min(n_chunks, len(veh)))
    size = -(-len(veh) // n)
    return [Chunk(spec, tuple(veh[i:i + size])) for i in range(0, len(veh), size)]


def run_robustness(spec: RobustnessSpec, options=None, plant_chunks: int = 1,
                   timings: dict | None = None) -> list[RunResult]:
    """All runs of the grid on the sweep engine, in two stages; results in grid order.

    Stage 1 simulates the plant in ``plant_chunks`` batches (default one: a batch's cost is
    mostly numpy's per-step overhead, so 60 cases cost about what 30 do, and one batch of
    all variants beats two batches on two cores); stage 2 spreads the classifier runs over
    the workers. With a ``timings`` dict, the busy seconds per phase are added to it.
    """
    from tools.studies.sweep import SweepOptions, run_cases

    opts = options or SweepOptions()
    label = "robustness " + "+".join(spec.sensors)
    sims = run_cases(simulate_chunk, chunks_for(spec, plant_chunks), opts, label=label + " plant")
    items = [it for part, _tm in sims for it in part]
    n_work = opts.resolved_jobs() if opts.engine != "dask" else 16
    size = max(1, -(-len(items) // (2 * n_work)))
    groups = [items[i:i + size] for i in range(0, len(items), size)]
    parts = run_cases(classify_items, groups, opts, label=label + " classifier")
    if timings is not None:
        for _part, tm in sims + parts:
            for k, v in tm.items():
                timings[k] = timings.get(k, 0) + v
    return [r for part, _tm in parts for r in part]


# --------------------------------------------------------------------------- summary
@dataclass(frozen=True)
class TableRow:
    """One variant of a table, summarised over seeds, beside the paper's row."""

    sensor: str
    case: int
    body_mass_pct: float
    tyre_pct: float
    sigma_mps2: float
    n_seeds: int
    levels: tuple[int, ...]
    mode_level: int
    n_correct: int
    error_mean: float
    error_sd: float
    log_gd_mean: float
    paper_level: str
    paper_error: float
    window_m: float

    @property
    def correct(self) -> bool:
        """Most frequent estimate equals the true level (C)."""
        return self.mode_level == LEVEL_C

    @property
    def levels_text(self) -> str:
        c = Counter(self.levels)
        return " ".join(f"{LEVEL_NAMES[k] if k < 8 else '?'}x{n}" for k, n in sorted(c.items()))


def summarise(results: Sequence[RunResult], sensor: str, true_level: int = LEVEL_C) -> list[TableRow]:
    """Per-variant rows of one sensor in the paper's order (+ before - for +-X cases)."""
    groups: dict[tuple[float, float, float], list[RunResult]] = {}
    for r in results:
        if r.sensor == sensor:
            groups.setdefault((r.body_mass_pct, r.tyre_pct, r.sigma_mps2), []).append(r)
    rows = []
    for m, t in signed_vehicles():
        for sigma in SIGMAS_MPS2:
            g = sorted(groups.get((m, t, sigma), []), key=lambda r: r.seed)
            if not g:
                continue
            p = paper_row(sensor, m, t, sigma)
            levels = tuple(r.level for r in g)
            cnt = Counter(levels)
            # ties go to the true level only if it is among the most frequent (honest mode)
            top = max(cnt.values())
            mode = true_level if cnt.get(true_level, 0) == top else min(k for k, n in cnt.items() if n == top)
            errs = [r.error for r in g if r.valid]
            lgs = [r.log_gd for r in g if r.valid]
            ends = [r.window_end_m for r in g if r.valid]
            rows.append(TableRow(
                sensor=sensor, case=p.case, body_mass_pct=m, tyre_pct=t, sigma_mps2=sigma, n_seeds=len(g),
                levels=levels, mode_level=mode, n_correct=sum(1 for k in levels if k == true_level),
                error_mean=statistics.fmean(errs) if errs else math.nan,
                error_sd=statistics.stdev(errs) if len(errs) > 1 else 0.0,
                log_gd_mean=statistics.fmean(lgs) if lgs else math.nan,
                paper_level=p.level, paper_error=p.error,
                window_m=statistics.fmean(ends) if ends else math.nan))
    return rows


@dataclass(frozen=True)
class Score:
    """How many of the paper's 18 cases the reproduction gets right."""

    cases_correct: int
    cases_total: int
    variants_correct: int
    variants_total: int
    windows_correct: int
    windows_total: int
    paper_cases_correct: int
    failed_cases: tuple[int, ...] = field(default=())


def score(rows: Sequence[TableRow]) -> Score:
    """A "+-X" case counts as correct only when both signs are (strict)."""
    by_case: dict[int, list[TableRow]] = {}
    for r in rows:
        by_case.setdefault(r.case, []).append(r)
    ok_cases = [c for c, rs in by_case.items() if all(r.correct for r in rs)]
    paper_ok = sum(1 for rs in by_case.values() if rs[0].paper_level == "C")
    return Score(cases_correct=len(ok_cases), cases_total=len(by_case),
                 variants_correct=sum(r.correct for r in rows), variants_total=len(rows),
                 windows_correct=sum(r.n_correct for r in rows), windows_total=sum(r.n_seeds for r in rows),
                 paper_cases_correct=paper_ok,
                 failed_cases=tuple(sorted(set(by_case) - set(ok_cases))))


def markdown_table(rows: Sequence[TableRow]) -> str:
    """The table beside the paper's columns, as Markdown."""
    head = ("| case | body mass/inertia | tyre stiffness | sigma (m/s^2) | paper level | paper error "
            "| level (mode) | seeds correct | levels per seed | error mean +- sd | log10 Gd(n0) |")
    sep = "|" + "---|" * 11
    lines = [head, sep]
    for r in rows:
        lvl = LEVEL_NAMES[r.mode_level] if r.mode_level < 8 else "?"
        mark = "" if r.correct else " (failed)"
        pmark = "" if r.paper_level == "C" else " (failed)"
        lines.append(
            f"| {r.case} | {r.body_mass_pct:+.0f} % | {r.tyre_pct:+.0f} % | {r.sigma_mps2:g} | "
            f"{r.paper_level}{pmark} | {r.paper_error:g} | {lvl}{mark} | {r.n_correct}/{r.n_seeds} | "
            f"{r.levels_text} | {r.error_mean:.2f} +- {r.error_sd:.2f} | {r.log_gd_mean:.3f} |")
    return "\n".join(lines)


CSV_FIELDS = ("sensor", "case", "body_mass_pct", "tyre_pct", "sigma_mps2", "n_seeds", "mode_level",
              "n_correct", "levels", "error_mean", "error_sd", "log_gd_mean", "paper_level", "paper_error",
              "window_end_m")


def csv_rows(rows: Sequence[TableRow]) -> list[dict[str, object]]:
    """Plain dicts for a CSV writer (levels as letters)."""
    return [{"sensor": r.sensor, "case": r.case, "body_mass_pct": r.body_mass_pct, "tyre_pct": r.tyre_pct,
             "sigma_mps2": r.sigma_mps2, "n_seeds": r.n_seeds,
             "mode_level": LEVEL_NAMES[r.mode_level] if r.mode_level < 8 else "?", "n_correct": r.n_correct,
             "levels": "".join(LEVEL_NAMES[k] if k < 8 else "?" for k in r.levels),
             "error_mean": round(r.error_mean, 4), "error_sd": round(r.error_sd, 4),
             "log_gd_mean": round(r.log_gd_mean, 4), "paper_level": r.paper_level, "paper_error": r.paper_error,
             "window_end_m": round(r.window_m, 1)} for r in rows]


# --------------------------------------------------------------------------- Figures 11-14
@dataclass(frozen=True)
class FigureData:
    """One panel pair of the paper's Figures 11-14: a window of one sensor on one set.

    Attributes
    ----------
    set_name : str
        ``"Un1"`` .. ``"Un4"``.
    sensor : str
    road_n_cpm, road_psd_m3 : numpy.ndarray
        Welch PSD of the true front-wheel road over the window's stretch (the paper's
        "PSD of the real road").
    est_n_cpm, est_log10_psd_m3 : numpy.ndarray or None
        The classifier's per-bin road estimate PSD_acc / H (Eq. 14), when the ECU exposes it.
    fit_n_lo_cpm, fit_n_hi_cpm : float
        Fit band of the window.
    slope, intercept : float
        Fitted line ``log10 G = slope*log10 n + intercept`` (float reference classifier).
    level_q, error_q, log_gd_q : int, float, float
        The fixed-point classifier's result for the same window.
    level_f, error_f : int, float
        The float reference's.
    paper_error : float
    """

    set_name: str
    sensor: str
    body_mass_pct: float
    tyre_pct: float
    sigma_mps2: float
    road_n_cpm: object
    road_psd_m3: object
    est_n_cpm: object
    est_log10_psd_m3: object
    fit_n_lo_cpm: float
    fit_n_hi_cpm: float
    slope: float
    intercept: float
    level_q: int
    error_q: float
    log_gd_q: float
    level_f: int
    error_f: float
    paper_error: float


def _last_window_detail(sensor: str, spec: RobustnessSpec):
    """The classifier's per-bin estimate of its last window, if it offers ``last_window``."""
    from tools.studies.pipeline import _classifier

    clf = _classifier(sensor, spec.window_of(sensor), spec.tables_mode, spec.tables_path, True)
    getter = getattr(clf, "last_window", None)
    return getter() if callable(getter) else None


def figure_data(spec: RobustnessSpec, seed: int = 0) -> list[FigureData]:
    """Figures 11-14: the four uncertainty sets, each sensor of ``spec``, one seed."""
    import numpy as np
    import scipy.signal

    from tools.studies.paper_tables import UNCERTAINTY_SETS

    sets = list(UNCERTAINTY_SETS.items())
    length = spec.road_m()
    from plant.road import iso_gd_n0_m3

    runs = [Run(body_mass_pct=m, tyre_pct=t, segments=((length, iso_gd_n0_m3(spec.level)),),
                road_key=("robustness-road", spec.level, spec.speed_kmh, seed),
                noise_key=("robustness-noise", spec.level, spec.speed_kmh, seed), beta=spec.beta)
            for _name, ((m, t, _s), _e) in sets]
    res = simulate_group(runs, spec.speed_kmh, spec.settle_m, spec.root_seed)
    v = spec.speed_kmh / 3.6
    start = int(round(spec.settle_m / v / 0.002))
    out = []
    for c, (name, ((m, t, sigma), paper_err)) in enumerate(sets):
        for sensor in spec.sensors:
            geo = window_geometry(sensor, spec.speed_kmh, spec.window_of(sensor))
            raw = sensor_raw(res, c, sensor, sigma, runs[c].noise_key, spec.root_seed, start_cycle=start)
            kw = dict(window_m=spec.window_of(sensor), tables_mode=spec.tables_mode, tables_path=spec.tables_path,
                      stop_at_segments=geo.k_target)
            wq = classify_stream(raw, geo.speed_raw, sensor, **kw)
            wf = classify_stream(raw, geo.speed_raw, sensor, float_ref=True, **kw)
            detail = _last_window_detail(sensor, spec)
            if not wq or not wf:
                continue
            q, f = wq[-1], wf[-1]
            n_lo, n_hi = geo.fit_n_lo_cpm, geo.fit_n_hi_cpm
            xc = 0.5 * (math.log10(n_lo) + math.log10(n_hi))
            c_iso = f.log_gd + 2.0 * math.log10(0.1)
            intercept = c_iso - (f.slope + 2.0) * xc
            # the true road under the front wheel over the window's stretch
            steps = int(round(0.002 / res.dt_s))
            end = (start + f.cycle + 1) * steps
            begin = max(0, end - geo.first_window_cycles * steps)
            q_win = np.asarray(res.q_front_m[c, begin:end])
            ds = v * res.dt_s
            nseg = min(len(q_win), int(round(geo.segment_m / ds)))
            n_road, p_road = scipy.signal.welch(q_win, fs=1.0 / ds, window="hann", nperseg=nseg)
            keep = (n_road > 0) & (n_road <= 3.0)
            est_n = est_y = None
            if detail is not None:
                est_n = np.asarray(getattr(detail, "n_cpm"))
                est_y = np.asarray(getattr(detail, "log10_road_psd"))
            out.append(FigureData(
                set_name=name, sensor=sensor, body_mass_pct=m, tyre_pct=t, sigma_mps2=sigma,
                road_n_cpm=n_road[keep], road_psd_m3=p_road[keep], est_n_cpm=est_n, est_log10_psd_m3=est_y,
                fit_n_lo_cpm=n_lo, fit_n_hi_cpm=n_hi, slope=f.slope, intercept=intercept,
                level_q=q.raw_level, error_q=q.error, log_gd_q=q.log_gd, level_f=f.raw_level, error_f=f.error,
                paper_error=paper_err[0 if sensor == "axle" else 1]))
    return out
