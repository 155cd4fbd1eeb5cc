"""The studies' shared pipeline: plant batch -> accelerometer model -> the ECU's classifier.

Pure compute (no file I/O, no clock): the sweep cases of ``study table5/table6/accuracy`` and
``bench study`` are built from these pieces.

1. :func:`simulate_group`: one :func:`plant.simulate.simulate_batch` call for a group of runs
   at one constant speed (vehicles x roads, vectorised over the case axis), with the plant's
   true-state :class:`plant.reference_control.HybridController` every 2 ms (the ECU cycle,
   as in ``tools.calibration.build``).
2. the accelerometer of each sensor sampled every 2 ms (the CAN cycle) through
   :func:`plant.sensors.measure` (noise, quantised to the CAN LSB, saturated) and
   :func:`plant.sensors.raw_counts`: exactly the integers the ECU decodes.
3. :func:`classify_stream`: those integers, one per cycle, through
   :class:`ecu.classifier.classifiers.RoadClassifierQ` (the fixed-point ECU code; the float reference
   :class:`ecu.classifier.classifiers.RoadClassifierFloat` on request) with the raw uq8_8 speed;
   :func:`classify_fused_stream`: both sensors' integers through the ECU's default
   classifier, :class:`ecu.classifier.fused.FusedClassifier` (axle 180 m + body 360 m, the
   integer fusion rule, the body hop deferred in a cycle in which the axle ran one), built
   as ``ecu.app.build_classifier`` builds it.

Random numbers are keyed by the run, never by the worker (:func:`tools.studies.sweep.case_seed`):
the road by ``road_key`` and the noise by ``noise_key`` plus the sensor, so runs that differ
only in the vehicle or in sigma share their road and their noise draws (common random
numbers: a table's rows differ by the uncertainty, not by luck). ``measure`` draws the noise
for every sample also at sigma 0, so two sigmas see scaled copies of one noise sequence.

The plant's elementwise arithmetic does not depend on which other cases share a batch (the
integration tests hold jobs=1 and jobs=2 bit-identical), so chunking is free to follow the
worker count.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Sequence

import numpy as np

#: The ECU's control and CAN cycle [s] and the plant step [s].
CYCLE_S = 0.002
PLANT_DT_S = 0.001
#: Road the vehicle drives before the classifier hears anything [m]: the start at rest
#: on the road is a transient (the body mode is ~1 Hz, damped within ~1.5 s).
DEFAULT_SETTLE_M = 20.0
#: Classifier table modes: the ECU's shipped per-level tables (two-pass), or the paper's
#: single H (the level-C row of every band used for every level).
TABLE_MODES = ("ecu", "paper")
SENSORS = ("axle", "body")
#: The ECU's fused classifier (ECU_Status.SensorUsed 2) and the sensors it reads.
FUSED = "fused"
FUSED_INPUTS = ("axle", "body")


# --------------------------------------------------------------------------- classifier set-up
@lru_cache(maxsize=8)
def load_tables(mode: str = "ecu", path: str | None = None, paper_level: int = 2):
    """The classifier's transfer tables (cached per process).

    Parameters
    ----------
    mode : str
        ``"ecu"``: the tables as calibrated (per speed band and per level, the classifier's
        two passes); ``"paper"``: every level's row replaced by the ``paper_level`` row, so
        both passes use one H, as the paper does ("H depends only on the vehicle model").
    path : str, optional
        A table file; default the packaged ``ecu/data/transfer_tables_v1.json``.
    """
    from ecu.classifier.tables import load_transfer_tables

    if mode not in TABLE_MODES:
        from tools.errors import UsageError

        raise UsageError(f"tables mode must be one of {TABLE_MODES}, got {mode!r}")
    tables = load_transfer_tables(path)
    return tables if mode == "ecu" else single_level_tables(tables, paper_level)


def single_level_tables(tables, level: int = 2):
    """A copy of ``tables`` in which every level of every band carries ``level``'s H."""
    from ecu.classifier.tables import N_LEVELS

    sensors = {}
    for name, st in tables.sensors.items():
        bands = tuple(dataclasses.replace(b, log10_h=np.repeat(b.log10_h[level:level + 1], N_LEVELS, axis=0))
                      for b in st.bands)
        sensors[name] = dataclasses.replace(st, bands=bands)
    calib = dict(tables.calibration) | {"single_level": level}
    return dataclasses.replace(tables, sensors=sensors, calibration=calib)


def classifier_config(sensor: str, window_m: int | None = None):
    """The shipped classifier configuration of ``sensor``, optionally with another window."""
    from ecu.classifier.config import default_config

    cfg = default_config(sensor)
    return cfg if window_m is None else dataclasses.replace(cfg, window_m=int(window_m))


@lru_cache(maxsize=32)
def _classifier(sensor: str, window_m: int | None, mode: str, path: str | None, float_ref: bool):
    from ecu.classifier.classifiers import RoadClassifierFloat, RoadClassifierQ

    cls = RoadClassifierFloat if float_ref else RoadClassifierQ
    return cls(classifier_config(sensor, window_m), load_tables(mode, path))


@lru_cache(maxsize=16)
def _fused_classifier(axle_window_m: int | None, body_window_m: int | None, mode: str, path: str | None,
                      float_ref: bool):
    """The ECU's fused classifier (default fusion settings, as ``ecu.app.build_classifier``)."""
    from ecu.classifier.classifiers import RoadClassifierFloat, RoadClassifierQ
    from ecu.classifier.fused import FusedClassifier

    cls = RoadClassifierFloat if float_ref else RoadClassifierQ
    tables = load_tables(mode, path)
    return FusedClassifier(cls(classifier_config("axle", axle_window_m), tables),
                           cls(classifier_config("body", body_window_m), tables))


@dataclass(frozen=True)
class WindowGeometry:
    """Where the classifier's windows fall at a constant speed (from the ECU's own rules).

    Attributes
    ----------
    speed_raw : int
        Speed as the ECU sees it (uq8_8, LSB 2^-8 m/s).
    k_target : int
        Welch segments of a full window at this speed.
    first_window_cycles : int
        Cycles (2 ms) from the first sample to the first full window's output.
    hop_cycles : int
        Cycles between two outputs.
    span_m : float
        Road covered by one full window [m].
    hop_m : float
        Road between two outputs [m].
    fit_n_lo_cpm, fit_n_hi_cpm : float
        Fit band at this speed (first and last fitted FFT bin) [cycles/m].
    """

    speed_raw: int
    k_target: int
    first_window_cycles: int
    hop_cycles: int
    span_m: float
    hop_m: float
    fit_n_lo_cpm: float
    fit_n_hi_cpm: float

    @property
    def segment_m(self) -> float:
        """Road of one Welch segment [m] (two hops)."""
        return 2.0 * self.hop_m


def window_geometry(sensor: str, speed_kmh: float, window_m: int | None = None) -> WindowGeometry:
    """Window geometry of the shipped classifier for ``sensor`` at ``speed_kmh``."""
    from ecu.classifier.config import band_plan, kmh_to_raw
    from ecu.classifier.rules import fit_bins, segments_for_window, select_band
    from ecu.classifier.rom import build_rom

    cfg = classifier_config(sensor, window_m)
    bands = band_plan(cfg)
    speed_raw = kmh_to_raw(speed_kmh)
    band = bands[select_band(bands, -1, speed_raw, kmh_to_raw(cfg.band_hysteresis_kmh))]
    k = segments_for_window(cfg, band, speed_raw)
    taps = len(build_rom(cfg).fir_q15[band.decimation])
    hop = cfg.fft_len // 2 * band.decimation
    first = taps + (k + 1) * hop
    v = speed_raw / 256.0
    j_lo, j_hi = fit_bins(cfg, band, speed_raw)
    n_lo, n_hi = (j * band.rate_hz / cfg.fft_len / v for j in (j_lo, j_hi))
    return WindowGeometry(speed_raw=speed_raw, k_target=k, first_window_cycles=first, hop_cycles=hop,
                          span_m=(k + 1) * hop * CYCLE_S * v, hop_m=hop * CYCLE_S * v,
                          fit_n_lo_cpm=n_lo, fit_n_hi_cpm=n_hi)


def road_log_gd(q_m: np.ndarray, ds_m: float, geo: WindowGeometry) -> float:
    """log10 Gd(n0) of a stretch of the true road, read the way the classifier reads its estimate.

    Hann Welch PSD with the classifier's segment length and 50 % overlap, the classifier's
    log bias correction for that many segments, ordinary least squares over the
    classifier's fit band, and the ISO-slope line that best matches the fitted line, read at
    n0 = 0.1 cycles/m. It is what a perfect vehicle model (H exact, no noise) would give,
    so the classifier's error splits into "read the road wrong" (estimate - this) and "this
    stretch is not its class" (this - drawn). NaN if the stretch is too short.
    """
    import scipy.signal

    from ecu.classifier.rom import welch_log10_bias

    nseg = int(round(geo.segment_m / ds_m))
    q = np.asarray(q_m, dtype=float)
    if nseg < 16 or q.size < nseg:
        return math.nan
    n, psd = scipy.signal.welch(q, fs=1.0 / ds_m, window="hann", nperseg=nseg, noverlap=nseg // 2)
    k = 1 + (q.size - nseg) // (nseg // 2)
    band = (n >= geo.fit_n_lo_cpm * (1 - 1e-9)) & (n <= geo.fit_n_hi_cpm * (1 + 1e-9)) & (psd > 0)
    if np.count_nonzero(band) < 3:
        return math.nan
    x = np.log10(n[band])
    y = np.log10(psd[band]) - welch_log10_bias(k)
    a, b = np.polyfit(x, y, 1)
    xc = 0.5 * (x[0] + x[-1])
    return float((a + 2.0) * xc + b - 2.0 * math.log10(0.1))


# --------------------------------------------------------------------------- plant
@dataclass(frozen=True)
class Run:
    """One simulated run of a group: a vehicle on a road.

    Attributes
    ----------
    body_mass_pct, tyre_pct : float
        Uncertainty of the plant vehicle (body mass and inertia, tyre stiffness) [%].
    segments : tuple of (length_m, gd_n0_m3)
        The road from x = 0 (after the settle stretch, which continues the first segment).
    road_key : tuple
        Identity of the road's random draws (with the study's root seed).
    noise_key : tuple
        Identity of the sensor noise draws (the sensor name is appended).
    beta : float
        Weight of the true-state hybrid controller.
    """

    body_mass_pct: float
    tyre_pct: float
    segments: tuple[tuple[float, float], ...]
    road_key: tuple
    noise_key: tuple
    beta: float = 0.8


#: The base vehicles a study may run (``--vehicle``): the default vehicle (with bump and
#: rebound stops) and the paper's stop-free model the transfer tables are calibrated on.
VEHICLES = ("default", "no_stops")


def vehicle_params(vehicle: str = "default"):
    """The base :class:`plant.params.VehicleParams` of ``vehicle`` (one of :data:`VEHICLES`)."""
    from plant.params import NO_STOPS, NOMINAL

    if vehicle not in VEHICLES:
        raise ValueError(f"vehicle must be one of {VEHICLES}, got {vehicle!r}")
    return NOMINAL if vehicle == "default" else NO_STOPS


def simulate_group(runs: Sequence[Run], speed_kmh: float, settle_m: float, root_seed: int,
                   vehicle: str = "default"):
    """All runs of a group in one vectorised plant batch; returns the BatchResult.

    The road of each run is ``settle_m`` of its first segment followed by its segments;
    every run has the same length (they share the time axis). ``vehicle``: the base vehicle
    the runs' variants scale (:func:`vehicle_params`).
    """
    from plant.reference_control import HybridController
    from plant.road import RoadSegment, temporal_road_inputs
    from plant.simulate import simulate_batch
    from plant.uncertainty import scaled_params
    from tools.studies.sweep import case_seed

    base = vehicle_params(vehicle)
    lengths = {round(sum(s[0] for s in r.segments), 6) for r in runs}
    if len(lengths) != 1:
        raise ValueError(f"runs of a group must have one road length, got {sorted(lengths)}")
    v = speed_kmh / 3.6
    total_m = settle_m + lengths.pop()
    duration_s = math.floor(total_m / v / CYCLE_S) * CYCLE_S
    q1s, q2s = [], []
    for r in runs:
        segs = [RoadSegment(length_m=settle_m + r.segments[0][0], gd_n0_m3=r.segments[0][1])]
        segs += [RoadSegment(length_m=L, gd_n0_m3=gd) for L, gd in r.segments[1:]]
        _t, q1, q2 = temporal_road_inputs(segs, v, PLANT_DT_S, duration_s,
                                          case_seed(*r.road_key, root_seed=root_seed), base.wheelbase_m)
        q1s.append(q1)
        q2s.append(q2)
    params = [scaled_params(r.body_mass_pct, r.tyre_pct, base) for r in runs]
    betas = np.array([r.beta for r in runs], dtype=float)
    steps = int(round(CYCLE_S / PLANT_DT_S))
    return simulate_batch(params, np.array(q1s), np.array(q2s), HybridController(beta=betas), dt_s=PLANT_DT_S,
                          control_period_steps=steps)


def sensor_raw(result, case: int, sensor: str, sigma_mps2: float, noise_key: tuple, root_seed: int,
               start_cycle: int = 0) -> np.ndarray:
    """Raw CAN integers of one sensor of one case, every 2 ms from ``start_cycle``.

    ``axle``: front axle ``y1''`` (LSB 2^-8 m/s^2); ``body``: body centre of mass ``y3''``
    (LSB 2^-10 m/s^2), the paper's P1.
    """
    from plant.sensors import axle_config, body_config, measure, raw_counts
    from tools.studies.sweep import case_rng

    steps = int(round(CYCLE_S / result.dt_s))
    if sensor == "axle":
        acc, cfg = result.acc_y1_mps2[case, start_cycle * steps::steps], axle_config(sigma_mps2)
    elif sensor == "body":
        acc, cfg = result.acc_y3_mps2[case, start_cycle * steps::steps], body_config(sigma_mps2)
    else:
        raise ValueError(f"sensor must be one of {SENSORS}, got {sensor!r}")
    # The plant's CAN scaling and the ECU's reading of it must agree, or every estimate is
    # off by 20*log10 of the ratio (a factor 4 in LSB reads 1.2 decades low): refuse.
    ecu_lsb = classifier_config(sensor).acc_lsb_mps2
    if cfg.lsb_mps2 != ecu_lsb:
        raise ValueError(f"{sensor} sensor scaling mismatch: the plant sends LSB {cfg.lsb_mps2:g} m/s^2, "
                         f"the ECU classifier reads LSB {ecu_lsb:g} m/s^2")
    rng = case_rng(*noise_key, sensor, root_seed=root_seed)
    return raw_counts(measure(acc, cfg, rng), cfg).astype(np.int64)


# --------------------------------------------------------------------------- classifier
@dataclass(frozen=True)
class Window:
    """One classifier output with a valid estimate.

    Attributes
    ----------
    cycle : int
        Index of the input sample (2 ms cycles from the classifier's first sample) at which
        the output came.
    level, raw_level, first_pass_level : int
        Confirmed level (anti-chatter rule), the window's own argmin, the first pass's.
    error : float
        Classifier error (min ISO cost of the second pass, Eq. 15).
    log_gd : float
        Estimated log10 Gd(n0) [log10 m^3].
    n_segments : int
        Welch segments averaged.
    fault_bits : int
    slope : float
        Fitted log-log slope (float reference only, else NaN).
    """

    cycle: int
    level: int
    raw_level: int
    first_pass_level: int
    error: float
    log_gd: float
    n_segments: int
    fault_bits: int
    slope: float = float("nan")


def classify_stream(raw: np.ndarray, speed_raw: int, sensor: str, *, window_m: int | None = None,
                    tables_mode: str = "ecu", tables_path: str | None = None,
                    float_ref: bool = False, stop_at_segments: int | None = None) -> list[Window]:
    """Feed one run's raw sensor integers (one per 2 ms cycle) to the ECU's classifier.

    Returns the outputs that carry an estimate, in order. The classifier instance is cached
    per process and reset before the run, so each run starts from power-on. With
    ``stop_at_segments`` the feed stops at the first estimate averaging that many Welch
    segments (a caller that scores only the first full window saves the rest of the road).
    """
    clf = _classifier(sensor, window_m, tables_mode, tables_path, float_ref)
    clf.reset()
    push = clf.push_sample
    out: list[Window] = []
    for i, a in enumerate(raw.tolist()):
        o = push(a, speed_raw)
        if o is not None and o.valid:
            out.append(Window(cycle=i, level=o.level, raw_level=o.raw_level, first_pass_level=o.first_pass_level,
                              error=o.error, log_gd=o.log_gd, n_segments=o.n_segments, fault_bits=o.fault_bits,
                              slope=float(getattr(o, "slope_f", float("nan")))))
            if stop_at_segments is not None and o.n_segments >= stop_at_segments:
                break
    return out


@dataclass(frozen=True)
class FusedWindow(Window):
    """One output of the fused classifier with a valid estimate.

    Attributes (besides :class:`Window`'s)
    ----------
    used : str
        What the fusion rule used: "both" (the mean), "axle" or "body" alone.
    axle_segments, body_segments : int
        Welch segments of the latest axle and body outputs behind it (0 if none yet).
    """

    used: str = ""
    axle_segments: int = 0
    body_segments: int = 0


def classify_fused_stream(raw_axle: np.ndarray, raw_body: np.ndarray, speed_raw: int, *,
                          window_m: dict[str, int] | None = None, tables_mode: str = "ecu",
                          tables_path: str | None = None, float_ref: bool = False) -> list[FusedWindow]:
    """Feed one run's axle and body integers (one pair per 2 ms cycle) to the ECU's fused classifier.

    The same cycle loop as the ECU app's (``FusedClassifier.push_samples`` once per cycle:
    bounded work, the body hop deferred when the axle ran one). Returns the outputs that
    carry an estimate, in order, with the fusion rule's choice; the instance is cached per
    process and reset before the run.
    """
    w = window_m or {}
    clf = _fused_classifier(w.get("axle"), w.get("body"), tables_mode, tables_path, float_ref)
    clf.reset()
    push = clf.push_samples
    out: list[FusedWindow] = []
    if len(raw_axle) != len(raw_body):
        raise ValueError(f"axle and body streams must be equally long, got {len(raw_axle)} and {len(raw_body)}")
    for i, (a, b) in enumerate(zip(raw_axle.tolist(), raw_body.tolist())):
        o = push(a, b, speed_raw)
        if o is not None and o.valid:
            # the fusion keeps its inputs' latest outputs; their segment counts tell whether
            # both windows behind this output are full (read only, for scoring)
            la, lb = clf._last_axle, clf._last_body
            out.append(FusedWindow(cycle=i, level=o.level, raw_level=o.raw_level,
                                   first_pass_level=o.first_pass_level, error=o.error, log_gd=o.log_gd,
                                   n_segments=o.n_segments, fault_bits=o.fault_bits,
                                   slope=float(getattr(o, "slope_f", float("nan"))), used=clf.last_used or "",
                                   axle_segments=la.n_segments if la is not None else 0,
                                   body_segments=lb.n_segments if lb is not None else 0))
    return out


def describe_tables(mode: str, path: str | None) -> dict[str, Any]:
    """Provenance of the tables a study used (for its report)."""
    t = load_tables(mode, path)
    calib = dict(t.calibration)
    return {"mode": mode, "path": path or "packaged ecu/data/transfer_tables_v1.json",
            "calibration_runs": calib.get("runs"), "calibration_road_m": calib.get("road_m"),
            "calibration_beta_by_level": calib.get("beta_by_level"),
            "calibration_noise_sigma_mps2": calib.get("noise_sigma_mps2")}
