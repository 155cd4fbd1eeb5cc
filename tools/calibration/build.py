"""Build the classifier's transfer-function tables from the plant model (``cdc-sil calibrate``).

Build-time tooling, never part of the ECU: it imports :mod:`plant` (so it lives in ``tools/``). For every speed band
centre of the classifier configurations and every level A..H it simulates ``runs`` roads of
that level's ISO geometric-mean Gd(n0) (docs/model.md#roughness-from-the-iso-class) with the plant's
:class:`plant.reference_control.HybridController` at the beta of the level table (A-C 1.0,
D-E 0.6, F-H 0.3), measures the front-axle and the body centre-of-mass accelerometers with
the nominal noise (quantised to their CAN LSBs), and estimates log10 H on the band's bin grid
with the classifier's own front end (:func:`ecu.classifier.calib.estimate_log10_h`: FIR,
decimation, Hann Welch segments; ratio of run-averaged spectra). One
:func:`plant.simulate.simulate_batch` call per speed covers all levels and runs; speeds are
spread over worker processes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ecu.classifier.calib import assemble_tables, estimate_log10_h
from ecu.classifier.config import ClassifierConfig, band_plan, default_config
from ecu.errors import CalibrationError
from tools.studies.seeds import CALIBRATION_BASE_SEED
from ecu.classifier.tables import N_LEVELS, TransferTables

#: Hybrid weight per level used while calibrating (paper 2.5.4; F-H 0.3, docs/model.md#beta-table).
BETA_BY_LEVEL = (1.0, 1.0, 1.0, 0.6, 0.6, 0.3, 0.3, 0.3)
SENSORS = ("axle", "body")


@dataclass(frozen=True, kw_only=True)
class CalibrationSettings:
    """What a calibration simulates (stored in the table file).

    Attributes
    ----------
    runs : int
        Simulated roads per (speed band, level) entry, >= 10 (one raw ratio is too noisy:
        docs/model.md#calibration).
    road_m : float
        Length of each simulated road [m] (plus a lead-in the plant adds).
    noise_sigma_mps2 : float
        Accelerometer noise of the calibration runs [m/s^2] (the nominal 0.05).
    seed : int
        Base seed; run r of level l at band b uses ``seed + 10000 b + 100 l + r``.
    dt_s : float
        Plant integrator step [s]; the ECU cycle (2 ms) is ``control_period_steps`` steps.
    skip_segments : int
        Welch segments dropped at the start of each run (vehicle start-up).
    beta_by_level : tuple of float
        Hybrid weight of the reference controller per level.
    """

    runs: int = 10
    road_m: float = 400.0
    noise_sigma_mps2: float = 0.05
    seed: int = CALIBRATION_BASE_SEED
    dt_s: float = 1e-3
    skip_segments: int = 1
    beta_by_level: tuple[float, ...] = BETA_BY_LEVEL
    sensors: tuple[str, ...] = field(default=SENSORS)

    def __post_init__(self) -> None:
        if not isinstance(self.runs, int) or self.runs < 1:
            raise CalibrationError(f"runs must be an integer >= 1, got {self.runs!r}")
        if not (isinstance(self.road_m, (int, float)) and math.isfinite(self.road_m) and 50.0 <= self.road_m <= 5000.0):
            raise CalibrationError(f"road_m must be in [50, 5000] m, got {self.road_m!r}")
        if len(self.beta_by_level) != N_LEVELS:
            raise CalibrationError(f"beta_by_level must have {N_LEVELS} values, got {len(self.beta_by_level)}")
        if not set(self.sensors) <= set(SENSORS) or not self.sensors:
            raise CalibrationError(f"sensors must be a non-empty subset of {SENSORS}, got {self.sensors!r}")

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form for the table file."""
        d = dataclasses.asdict(self)
        d["beta_by_level"] = list(self.beta_by_level)
        d["sensors"] = list(self.sensors)
        return d


def simulate_cases(speed_kmh: float, cases: list[tuple[float, float, int]], road_m: float,
                   noise_sigma_mps2: float = 0.05, dt_s: float = 1e-3) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Simulate cases at one constant speed with the plant, all in one vectorised batch.

    Parameters
    ----------
    speed_kmh : float
        Constant speed [km/h].
    cases : list of (gd_n0_m3, beta, seed)
        Road roughness [m^3], hybrid weight of the true-state reference controller, seed
        (the road uses ``seed``, the sensor noise ``seed + 7``).
    road_m : float
        Road length [m].
    noise_sigma_mps2 : float
        Accelerometer noise [m/s^2].
    dt_s : float
        Integrator step [s]; the controller runs every 2 ms.

    Returns
    -------
    list of (axle_raw, body_raw, q_front_m)
        Raw CAN integers of the front axle (LSB 2^-6, Q9.6) and body centre-of-mass (LSB
        2^-10, Q5.10) accelerometers and the front road input, sampled every 2 ms (int64, int64, float).
    """
    # the stop-free model: the transfer functions are those of the paper's vehicle, whose
    # suspension never meets a stop (docs/model.md#bump-and-rebound-stops)
    from plant.params import NO_STOPS as NOMINAL
    from plant.reference_control import HybridController
    from plant.road import RoadSegment, temporal_road_inputs
    from plant.sensors import axle_config, body_config, measure, raw_counts
    from plant.simulate import simulate_batch

    v = speed_kmh / 3.6
    q1s, q2s = [], []
    for gd, _beta, seed in cases:
        _t, q1, q2 = temporal_road_inputs(RoadSegment(length_m=road_m, gd_n0_m3=gd), v, dt_s, None,
                                          seed=seed, wheelbase_m=NOMINAL.wheelbase_m)
        q1s.append(q1)
        q2s.append(q2)
    n = min(len(q) for q in q1s)
    q1a = np.array([q[:n] for q in q1s])
    q2a = np.array([q[:n] for q in q2s])
    steps = max(1, int(round(0.002 / dt_s)))
    betas = np.array([c[1] for c in cases], dtype=float)
    res = simulate_batch(NOMINAL, q1a, q2a, HybridController(beta=betas), dt_s=dt_s,
                         control_period_steps=steps)
    axle_cfg = axle_config(noise_sigma_mps2)
    body_cfg = body_config(noise_sigma_mps2)
    out = []
    for c, (_gd, _beta, seed) in enumerate(cases):
        rng = np.random.default_rng(seed + 7)
        a_axle = raw_counts(measure(res.acc_y1_mps2[c, ::steps], axle_cfg, rng), axle_cfg)
        a_body = raw_counts(measure(res.acc_y3_mps2[c, ::steps], body_cfg, rng), body_cfg)
        out.append((a_axle.astype(np.int64), a_body.astype(np.int64), q1a[c, ::steps]))
    return out


def simulate_speed(centre_kmh: int, band_index: int, settings: CalibrationSettings,
                   levels: tuple[int, ...] = tuple(range(N_LEVELS))) -> dict[int, list]:
    """All (level, run) calibration cases of one speed band: ``{level: [(axle, body, q1)]}``.

    Roads at each level's ISO geometric-mean Gd(n0), control at the level's beta.
    """
    from plant.road import iso_gd_n0_m3

    cases, levels_of = [], []
    for lvl in levels:
        for r in range(settings.runs):
            cases.append((iso_gd_n0_m3(lvl), settings.beta_by_level[lvl],
                          settings.seed + 10000 * band_index + 100 * lvl + r))
            levels_of.append(lvl)
    runs = simulate_cases(centre_kmh, cases, settings.road_m, settings.noise_sigma_mps2, settings.dt_s)
    out: dict[int, list] = {lvl: [] for lvl in levels}
    for lvl, run in zip(levels_of, runs):
        out[lvl].append(run)
    return out


def _calibrate_speed(args: tuple) -> dict:
    """Worker: all levels and sensors of one band index (pickles plain arrays back)."""
    band_index, configs, settings = args
    centre = configs[settings.sensors[0]].band_centres_kmh[band_index]
    runs = simulate_speed(centre, band_index, settings)
    result = {}
    for sensor in settings.sensors:
        cfg = configs[sensor]
        band = band_plan(cfg)[band_index]
        col = 0 if sensor == "axle" else 1
        for lvl, rl in runs.items():
            lh, nseg = estimate_log10_h([(r[col], r[2]) for r in rl], cfg, band, settings.skip_segments)
            result[(sensor, band_index, lvl)] = lh
    return result


def calibrate(settings: CalibrationSettings | None = None, configs: dict[str, ClassifierConfig] | None = None,
              jobs: int = 1, progress: Callable[[str], None] | None = None) -> TransferTables:
    """Run the whole calibration and return the tables (not yet written).

    Parameters
    ----------
    settings : CalibrationSettings, optional
    configs : dict sensor -> ClassifierConfig, optional
        Default: :func:`ecu.classifier.config.default_config` of each sensor. All must share
        the band centres.
    jobs : int
        Worker processes (speed bands are distributed over them).
    progress : callable, optional
        Called with a one-line message per finished speed band.
    """
    from plant.params import NOMINAL

    settings = settings or CalibrationSettings()
    configs = configs or {s: default_config(s) for s in settings.sensors}
    centres = {cfg.band_centres_kmh for cfg in configs.values()}
    if len(centres) != 1:
        raise CalibrationError("all classifier configurations must share band_centres_kmh")
    n_bands = len(next(iter(centres)))
    tasks = [(b, configs, settings) for b in range(n_bands)]
    # slowest (lowest) speeds first so the pool stays busy
    results: dict = {}
    if jobs > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(processes=jobs) as pool:
            for i, r in enumerate(pool.imap_unordered(_calibrate_speed, tasks)):
                results.update(r)
                if progress:
                    b = next(iter(r))[1]
                    progress(f"band {b} ({configs[settings.sensors[0]].band_centres_kmh[b]} km/h) done "
                             f"[{i + 1}/{n_bands}]")
    else:
        for i, t in enumerate(tasks):
            results.update(_calibrate_speed(t))
            if progress:
                progress(f"band {t[0]} ({configs[settings.sensors[0]].band_centres_kmh[t[0]]} km/h) done "
                         f"[{i + 1}/{n_bands}]")
    # the stop-free model the runs used; an infinite travel (no stop) is written as null
    model = {k: (None if isinstance(v, float) and math.isinf(v) else v)
             for k, v in dataclasses.asdict(NOMINAL.without_stops()).items()}
    # the raw LSBs matter to the tables through the clipping at the int16 rails (class F)
    calib = settings.as_dict() | {"method": "ratio of run-averaged Hann Welch spectra, sensor / front road input",
                                  "controller": "plant.reference_control.HybridController (true states)",
                                  "sensor_lsb_mps2": {s: configs[s].acc_lsb_mps2 for s in settings.sensors}}
    return assemble_tables({s: configs[s] for s in settings.sensors}, results, model, calib)
