"""Back-to-back: the integer kernels of the road classifier against the float kernels, on the plant.

One module fixture simulates, with the plant and the true-state hybrid controller at each
level's beta, a test set of A-F roads (Gd(n0) drawn anywhere inside the class, so boundary
cases occur) at 30-120 km/h, plus class-centre roads at 50 km/h, on the front-axle and the
body centre-of-mass sensors (noise sigma 0.05 m/s^2), all in one plant batch; the
classifier runs are spread over two processes.
On that data it

- holds each integer kernel to its float twin on the same input (FIR decimation, segment
  spectrum, Welch window, fit and costs, fusion), with the limits below;
- runs the one pipeline end to end with each kernel set (``RoadClassifierQ`` and
  ``RoadClassifierFloat``, fused as the ECU runs them) and compares the decisions window by
  window: the fused outputs, and those of the axle and body classifiers inside the fused
  run (the same windows a single-sensor run gives: the body's deferred hop runs on the
  state of the cycle it completed in, so only its output comes one cycle later).

``pytest -s`` prints the figures.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import time

import numpy as np
import pytest

from ecu.classifier.classifiers import RoadClassifierFloat, RoadClassifierQ
from ecu.classifier.config import band_plan, default_config, kmh_to_raw, spectrum_bins
from ecu.classifier.fused import FusedClassifier
from ecu.classifier.kernels_float import FloatKernels, WindowF
from ecu.classifier.kernels_q import IntegerKernels
from ecu.classifier.psd_q import DEC_FRAC_BITS
from ecu.classifier.rules import fit_bins, segments_for_window, select_band
from ecu.classifier.tables import load_transfer_tables
from ecu.classifier.types import LEVEL_UNKNOWN, ClassifierOutputF
from tools.calibration.build import BETA_BY_LEVEL

pytestmark = pytest.mark.slow  # every test here reads the one fixture: the plant on ~100 roads

# --------------------------------------------------------------------------- kernel limits
#: FIR decimator: integer output (8 extra fraction bits) against the float filter of the
#: same taps [LSB of the integer output]: the one final rounding.
FIR_MAX_ERR_LSB = 0.5 + 1e-6
#: One segment's power spectrum over the fit bins: SNR of the integer PSD against the float
#: PSD [dB] (block floating point Q31 FFT, uint32 mantissas; measured 93-96 dB) ...
SPECTRUM_MIN_SNR_DB = 80.0
#: ... and the largest error of a bin [dB] (docs/design.md#fixed-point: 0.00-0.02 dB for a Q31 FFT with
#: 64-bit accumulation; measured <= 0.001 dB).
SPECTRUM_MAX_ERR_DB = 0.02
#: Welch window (K segments, exponent alignment, log2 by table, bias correction) against
#: the float mean in log10 [dB] per bin.
WELCH_MAX_ERR_DB = 0.02
#: One pass on the same window (the integer log2 PSD, dequantised, given to both fits):
#: slope, log10 Gd(n0) [LSB 2^-10 of the output] and costs [LSB 2^-6 of the output, plus
#: a relative part: the integer cost is the closed form, the float one the 101-point sum].
FIT_MAX_SLOPE_ERR = 1e-3
FIT_MAX_LOG_GD_ERR_LSB = 1
FIT_MAX_COST_ERR_LSB = 2
FIT_MAX_COST_ERR_REL = 1e-3
#: Fusion of the same two estimates: the fused log10 Gd(n0) [LSB 2^-10]; the levels agree
#: unless the estimate lies within this many LSB of a boundary between two class lines.
FUSE_MAX_LOG_GD_ERR_LSB = 1

# --------------------------------------------------------------------------- pipeline limits
#: Integer and float confirmed level agree on at least this fraction of windows. The raw
#: levels agree on 0.9993 of the windows (a window within a LSB of a class boundary); since
#: the confirmation rule also confirms after one hop while the window refills (provisional)
#: and after four hops by any margin (persistence), such a raw difference reaches the
#: confirmed level more often: measured 0.9983 (8 of 4644 windows) with change detection.
LEVEL_AGREEMENT_MIN = 0.998
#: |log10 Gd(n0) integer - float| limit [decades].
LOG_GD_MAX_DELTA_DEC = 0.02
#: Mean classifier error (min ISO cost), class C, 50 km/h, sigma 0.05, 5 seeds, within these
#: bands. Paper: axle 0.45, body 1.36; a reconstruction with the paper's single 100 m
#: periodogram gives 0.46 and 1.23-1.57. Our 180 m (axle) / 360 m (body) Welch windows
#: average the slope noise, so both figures come out lower (axle ~0.19-0.27, body ~0.8-1.3
#: depending on the seeds); the bands are the paper's figures within a factor of 3-4.5, and
#: the body must stay the clearly worse sensor (the paper's ratio is 3).
NOMINAL_ERROR_BAND = {"axle": (0.1, 1.35), "body": (0.45, 2.7)}
BODY_OVER_AXLE_ERROR_MIN = 2.0
#: Confirmed level equal to the true class on the drawn-anywhere test set (boundary cases
#: included): at least this fraction of windows.
ACCURACY_MIN = {"axle": 0.90, "body": 0.80}

#: The fused classifier (axle + body, ecu.classifier.fused) is at least this accurate on the
#: test set, and never less accurate than the axle alone by more than FUSED_VS_AXLE_MAX_LOSS.
ACCURACY_MIN["fused"] = 0.90
FUSED_VS_AXLE_MAX_LOSS = 0.01

SPEEDS_KMH = (30, 50, 70, 90, 120)
#: Class-centre F roads at these speeds must read F on the axle sensor: the former Q7.8
#: axle signal (+-128 m/s^2) clipped ~60 % of their samples and read them as E.
ROUGH_SPEEDS_KMH = (90, 120)
ROUGH_CORRECT_MIN = 0.9
LEVELS = range(6)
SEEDS_PER_ENTRY = 2
ROAD_M = 600.0
#: ... but at most this long [s] (600 m at 50 km/h): the plant batch costs its number of
#: steps, and the slowest speed would double them; 30 km/h drives 360 m (the body's 341 m
#: window fills, the axle's 171 m one hops 9 times).
DRIVE_MAX_S = ROAD_M / (50 / 3.6)
SIGMA_MPS2 = 0.05
_LOG10_2 = math.log10(2.0)
_KERNEL_STATS = ("fir_lsb", "spectrum_snr_db", "spectrum_db", "welch_db", "slope", "log_gd_lsb", "cost_excess_lsb",
                 "fuse_log_gd_lsb", "fuse_level_differs_lsb")
#: Boundaries between adjacent ISO class lines, log10 Gd(n0) [decades].
_CLASS_BOUNDARIES = tuple(math.log10(16e-6) + (k + 0.5) * math.log10(4.0) for k in range(7))


def _cases_for_speed(kmh: int) -> list[tuple[str, int, float, float, int]]:
    """(kind, true level, Gd, beta, seed) for one speed."""
    from plant.road import draw_gd_in_class, iso_gd_n0_m3

    rng = np.random.default_rng(7000 + kmh)
    out = []
    for lvl in LEVELS:
        for s in range(SEEDS_PER_ENTRY):
            out.append(("set", lvl, draw_gd_in_class(lvl, rng), BETA_BY_LEVEL[lvl], 100000 + 100 * kmh + 10 * lvl + s))
    if kmh == 50:
        out += [("nominal", 2, iso_gd_n0_m3(2), BETA_BY_LEVEL[2], 200000 + s) for s in range(5)]
        out += [("centre", lvl, iso_gd_n0_m3(lvl), BETA_BY_LEVEL[lvl], 300000 + lvl) for lvl in LEVELS]
    if kmh in ROUGH_SPEEDS_KMH:
        out.append(("rough", 5, iso_gd_n0_m3(5), BETA_BY_LEVEL[5], 400000 + kmh))
    return out


# --------------------------------------------------------------------------- kernel by kernel
def _log10_psd_of(wq) -> np.ndarray:
    """The integer window's log2 PSD (Q16.16) in log10."""
    return wq.log2_psd_q16 / 65536.0 * _LOG10_2


def _fit_errors(kq: IntegerKernels, kf: FloatKernels, wq, wf: WindowF, stats: dict) -> None:
    """Both fits of every level's table on the same points: the integer window's log PSD."""
    same = dataclasses.replace(wf, log10_psd=_log10_psd_of(wq))
    for level in range(8):
        fq, ff = kq.fit(wq, level), kf.fit(same, level)
        cost_f_lsb = np.minimum(np.asarray(ff.costs) * 64.0, 65535.0)
        excess = np.abs(np.asarray(fq.costs_q6) - cost_f_lsb) - FIT_MAX_COST_ERR_REL * cost_f_lsb
        stats["slope"].append(abs(fq.slope_q16 / 65536.0 - ff.slope))
        stats["log_gd_lsb"].append(abs(fq.log_gd_q10 - ff.log_gd_q10))
        stats["cost_excess_lsb"].append(float(np.max(excess)))


def _kernel_errors(cfg, tables, raw: np.ndarray, speed_raw: int, stats: dict) -> None:
    """Each integer kernel against its float twin on one run (the same input to both)."""
    kq, kf = IntegerKernels(cfg, tables), FloatKernels(cfg, tables)
    bands = band_plan(cfg)
    band = bands[select_band(bands, -1, speed_raw, kmh_to_raw(cfg.band_hysteresis_kmh))]
    dq, df = kq.decimator(band.decimation), kf.decimator(band.decimation)
    y_q8, y_f = [], []
    for x in raw:
        a, b = dq.push(int(x)), df.push(int(x))
        assert (a is None) == (b is None)
        if a is not None:
            y_q8.append(a)
            y_f.append(b)
    stats["fir_lsb"].append(float(np.max(np.abs(np.asarray(y_q8) - np.asarray(y_f) * 2 ** DEC_FRAC_BITS))))
    # segments of the integer stream; the float kernels get the same samples in raw units
    n, k = cfg.fft_len, segments_for_window(cfg, band, speed_raw)
    bin0 = spectrum_bins(cfg)[0]
    j_lo, j_hi = fit_bins(cfg, band, speed_raw)
    a, z = j_lo - bin0, j_hi - bin0 + 1
    for i, start in enumerate(range(0, len(y_q8) - n + 1, n // 2)):
        seg = y_q8[start:start + n]
        slot = i % cfg.k_max
        kq.store_spectrum(slot, seg, band)
        kf.store_spectrum(slot, [v / 2 ** DEC_FRAC_BITS for v in seg], band)
        wq, wf = kq.window([slot], band, a, z, speed_raw), kf.window([slot], band, a, z, speed_raw)
        pq, pf = 10.0 ** _log10_psd_of(wq), 10.0 ** wf.log10_psd
        stats["spectrum_snr_db"].append(float(10 * np.log10(np.sum(pf ** 2) / np.sum((pq - pf) ** 2))))
        stats["spectrum_db"].append(float(np.max(np.abs(10 * (_log10_psd_of(wq) - wf.log10_psd)))))
        if i + 1 >= k:
            slots = [(slot - j) % cfg.k_max for j in range(k)]
            wq, wf = kq.window(slots, band, a, z, speed_raw), kf.window(slots, band, a, z, speed_raw)
            stats["welch_db"].append(float(np.max(np.abs(10 * (_log10_psd_of(wq) - wf.log10_psd)))))
            _fit_errors(kq, kf, wq, wf, stats)


def _fusion_errors(axle_outs: list, body_outs: list, stats: dict) -> None:
    """Both fusion rules on the same pairs of valid integer estimates."""
    for oa, ob in zip(axle_outs, body_outs):
        if not (oa.valid and ob.valid):
            continue
        src = (oa, ob)
        same_f = [ClassifierOutputF(**{**o.__dict__, "log_gd_f": o.log_gd_q10 / 1024.0}) for o in src]
        fq, ff = IntegerKernels.fuse(src), FloatKernels.fuse(same_f)
        stats["fuse_log_gd_lsb"].append(abs(fq.log_gd_q10 - ff.log_gd_q10))
        if fq.level != ff.level:    # how close to a class boundary the estimate was [LSB]
            lg = ff.output_extras()["log_gd_f"]
            stats["fuse_level_differs_lsb"].append(min(abs(lg - x) for x in _CLASS_BOUNDARIES) * 1024.0)


# --------------------------------------------------------------------------- end to end
class _KeepsOutputs:
    """Mixin: a classifier that keeps every output it returns (since its last reset)."""

    def reset(self) -> None:
        super().reset()
        self.outputs: list = []

    def push_sample(self, *args, **kwargs):
        out = super().push_sample(*args, **kwargs)
        if out is not None:
            self.outputs.append(out)
        return out


class _RecordingQ(_KeepsOutputs, RoadClassifierQ):
    pass


class _RecordingFloat(_KeepsOutputs, RoadClassifierFloat):
    pass


def _fused_pair(tables):
    return (FusedClassifier(_RecordingQ(default_config("axle"), tables),
                            _RecordingQ(default_config("body"), tables)),
            FusedClassifier(_RecordingFloat(default_config("axle"), tables),
                            _RecordingFloat(default_config("body"), tables)))


def _run_fused(clf, axle, body, speed_raw) -> tuple[list, int, int]:
    """Outputs of one fused run, cycles with two hops (must be 0) and deferred body hops."""
    out, both, deferred = [], 0, 0
    for a, b in zip(axle, body):
        o = clf.push_samples(a, b, speed_raw)
        both += clf.axle.hop_ran and clf.body.hop_ran
        deferred += clf.body.hop_pending
        if o is not None:
            out.append(o)
    return out, both, deferred


def _simulate_all(cases: list[tuple[int, float, float, int]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Raw axle and body integers of every (speed, Gd, beta, seed) case, ROAD_M or DRIVE_MAX_S.

    As :func:`tools.calibration.build.simulate_cases` does for one speed (roads in space at
    the case's speed, the true-state hybrid controller every 2 ms, the sensors' noise from
    ``seed + 7`` and CAN quantisation), but all speeds in one plant batch: its cost is the
    number of steps, nearly whatever the number of cases. Every case drives DRIVE_MAX_S (or
    as long as the slowest needs for ROAD_M, if less); the faster ones are cut at ROAD_M.
    """
    # the vehicle the transfer tables are calibrated on (tools.calibration.build): the paper's
    # stop-free model; the default vehicle's stops are a range the classifier does not model,
    # and the accuracy study and the run report say so where a drive meets them
    from plant.params import NO_STOPS as NOMINAL
    from plant.reference_control import HybridController
    from plant.road import RoadSegment, temporal_road_inputs
    from plant.sensors import axle_config, body_config, measure, raw_counts
    from plant.simulate import simulate_batch

    dt_s, steps = 1e-3, 2
    duration_s = min(DRIVE_MAX_S, ROAD_M / (min(kmh for kmh, *_x in cases) / 3.6))
    q1s, q2s = [], []
    for kmh, gd, _beta, seed in cases:
        v = kmh / 3.6
        _t, q1, q2 = temporal_road_inputs(RoadSegment(length_m=v * duration_s + 1.0, gd_n0_m3=gd), v, dt_s,
                                          duration_s, seed=seed, wheelbase_m=NOMINAL.wheelbase_m)
        q1s.append(q1)
        q2s.append(q2)
    n = min(len(q) for q in q1s)
    res = simulate_batch(NOMINAL, np.array([q[:n] for q in q1s]), np.array([q[:n] for q in q2s]),
                         HybridController(beta=np.array([c[2] for c in cases], dtype=float)), dt_s=dt_s,
                         control_period_steps=steps)
    axle_cfg, body_cfg = axle_config(SIGMA_MPS2), body_config(SIGMA_MPS2)
    out = []
    for c, (kmh, _gd, _beta, seed) in enumerate(cases):
        keep = int(min(ROAD_M / (kmh / 3.6), duration_s) / dt_s) + 1
        rng = np.random.default_rng(seed + 7)
        a_axle = raw_counts(measure(res.acc_y1_mps2[c, :keep:steps], axle_cfg, rng), axle_cfg)
        a_body = raw_counts(measure(res.acc_y3_mps2[c, :keep:steps], body_cfg, rng), body_cfg)
        out.append((a_axle.astype(np.int64), a_body.astype(np.int64)))
    return out


def _classify_case(task: tuple) -> dict:
    """Kernel comparisons, and the fused pipeline with each kernel set, on one simulated case."""
    (kind, lvl, gd, _b, _s), kmh, first_of_speed, axle, body = task
    tables = load_transfer_tables()
    speed_raw = kmh_to_raw(kmh)
    stats: dict[str, list] = {s: [] for s in _KERNEL_STATS}
    for sensor, raw in (("axle", axle), ("body", body)):
        _kernel_errors(default_config(sensor), tables, raw, speed_raw, stats)
    fq, ff = _fused_pair(tables)
    ax_i, bd_i = [int(x) for x in axle], [int(x) for x in body]
    t1 = time.perf_counter()
    oq, both_q, defer_q = _run_fused(fq, ax_i, bd_i, speed_raw)
    t_q = time.perf_counter() - t1
    of, both_f, defer_f = _run_fused(ff, ax_i, bd_i, speed_raw)
    assert both_q == both_f == 0 and defer_q == defer_f
    # the single sensors: the axle and body classifiers inside the fused runs
    rows = [(kind, sensor, kmh, lvl, float(np.log10(gd)), getattr(fq, sensor).outputs, getattr(ff, sensor).outputs)
            for sensor in ("axle", "body")]
    _fusion_errors(fq.axle.outputs, fq.body.outputs, stats)
    rows.append((kind, "fused", kmh, lvl, float(np.log10(gd)), oq, of))
    alone = []
    if first_of_speed:  # the body alone, as classifier_sensor="body" runs it, gives the same windows
        solo = RoadClassifierQ(default_config("body"), tables)
        alone.append((kmh, [o for x in bd_i if (o := solo.push_sample(x, speed_raw)) is not None], fq.body.outputs))
    return {"rows": rows, "t_q": t_q, "deferred": defer_q, "kernels": stats, "alone": alone}


@pytest.fixture(scope="module")
def results():
    cases = [(c, kmh, i == 0) for kmh in sorted(SPEEDS_KMH) for i, c in enumerate(_cases_for_speed(kmh))]
    t0 = time.perf_counter()
    raws = _simulate_all([(kmh, gd, beta, seed) for (_k, _l, gd, beta, seed), kmh, _f in cases])
    t_sim = time.perf_counter() - t0
    # longest runs first, so the two workers finish together
    tasks = sorted(((c, kmh, first, a, b) for (c, kmh, first), (a, b) in zip(cases, raws)), key=lambda t: -len(t[3]))
    del raws
    try:
        ctx = mp.get_context("fork")
    except ValueError:  # pragma: no cover - no fork on this platform
        ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        parts = pool.map(_classify_case, tasks, chunksize=1)
    return {"rows": [r for p in parts for r in p["rows"]], "t_sim": t_sim,
            "t_q": sum(p["t_q"] for p in parts), "deferred": sum(p["deferred"] for p in parts),
            "alone": [a for p in parts for a in p["alone"]],
            "kernels": {s: [v for p in parts for v in p["kernels"][s]] for s in _KERNEL_STATS}}


# --------------------------------------------------------------------------- kernel tests
def test_fir_decimators_agree(results) -> None:
    err = results["kernels"]["fir_lsb"]
    print(f"\nkernel b2b: FIR decimation max |error| {max(err):.4f} LSB (Q{DEC_FRAC_BITS} output) over {len(err)} runs")
    assert max(err) <= FIR_MAX_ERR_LSB


def test_segment_spectra_agree(results) -> None:
    snr, err = results["kernels"]["spectrum_snr_db"], results["kernels"]["spectrum_db"]
    print(f"\nkernel b2b: segment spectrum over {len(snr)} segments: SNR min {min(snr):.1f} dB "
          f"(median {np.median(snr):.1f}), max bin error {max(err):.5f} dB")
    assert min(snr) >= SPECTRUM_MIN_SNR_DB
    assert max(err) <= SPECTRUM_MAX_ERR_DB


def test_welch_windows_agree(results) -> None:
    err = results["kernels"]["welch_db"]
    print(f"\nkernel b2b: Welch window over {len(err)} windows: max bin error {max(err):.5f} dB")
    assert len(err) >= 500 and max(err) <= WELCH_MAX_ERR_DB


def test_fits_and_costs_agree_on_the_same_points(results) -> None:
    k = results["kernels"]
    print(f"\nkernel b2b: fit over {len(k['slope'])} passes: |d slope| max {max(k['slope']):.2e}, "
          f"|d log Gd| max {max(k['log_gd_lsb'])} LSB (Q10), cost error beyond {FIT_MAX_COST_ERR_REL:g} relative "
          f"max {max(k['cost_excess_lsb']):.2f} LSB (Q6)")
    assert max(k["slope"]) <= FIT_MAX_SLOPE_ERR
    assert max(k["log_gd_lsb"]) <= FIT_MAX_LOG_GD_ERR_LSB
    assert max(k["cost_excess_lsb"]) <= FIT_MAX_COST_ERR_LSB


def test_fusions_agree_on_the_same_estimates(results) -> None:
    k = results["kernels"]
    differ = k["fuse_level_differs_lsb"]
    print(f"\nkernel b2b: fusion of {len(k['fuse_log_gd_lsb'])} estimate pairs: |d log Gd| max "
          f"{max(k['fuse_log_gd_lsb'])} LSB (Q10), levels differ {len(differ)} times, "
          f"{max(differ, default=0.0):.2f} LSB or less from a class boundary")
    assert len(k["fuse_log_gd_lsb"]) >= 500
    assert max(k["fuse_log_gd_lsb"]) <= FUSE_MAX_LOG_GD_ERR_LSB
    assert max(differ, default=0.0) <= FUSE_MAX_LOG_GD_ERR_LSB


# --------------------------------------------------------------------------- end-to-end tests
def _windows(results, kind=None, sensor=None):
    for k, s, kmh, lvl, lg, oq, of in results["rows"]:
        if (kind is None or k == kind) and (sensor is None or s == sensor):
            assert len(oq) == len(of)
            for a, b in zip(oq, of):
                yield k, s, kmh, lvl, lg, a, b


def test_integer_and_float_agree_window_by_window(results) -> None:
    pairs = [(a, b) for *_x, a, b in _windows(results)]
    assert len(pairs) >= 1000, len(pairs)
    same_level = np.mean([a.level == b.level for a, b in pairs])
    same_valid = all(a.valid == b.valid and a.fault_bits == b.fault_bits for a, b in pairs)
    valid = [(a, b) for a, b in pairs if a.valid]
    d_log = np.array([abs(a.log_gd - b.log_gd_f) for a, b in valid])
    same_raw = np.mean([a.raw_level == b.raw_level for a, b in valid])
    d_err = np.array([abs(a.error - b.error_f) for a, b in valid])
    n_q = sum(1 for *_x, a, _b in _windows(results) if a is not None)
    print(f"\nb2b: {len(pairs)} windows ({len(valid)} valid): confirmed level agreement "
          f"{same_level:.5f}, raw level agreement {same_raw:.5f}, |d log Gd| max {d_log.max():.5f} "
          f"mean {d_log.mean():.5f} decades, |d error| max {d_err.max():.4f}; integer pipeline in Python "
          f"{results['t_q'] / n_q * 1e3:.2f} ms per window (incl. its ~256*D cycles), plant simulation "
          f"{results['t_sim']:.1f} s")
    assert same_valid
    assert same_level >= LEVEL_AGREEMENT_MIN
    assert d_log.max() <= LOG_GD_MAX_DELTA_DEC


def test_body_alone_gives_the_windows_of_the_fused_runs_body(results) -> None:
    # the single-sensor rows are the classifiers inside the fused run: a deferred hop only
    # comes out one cycle later, on the same state, so a body-only run has the same windows
    for kmh, solo, inside in results["alone"]:
        assert len(solo) == len(inside) > 0, kmh
        assert all(a == b for a, b in zip(solo, inside)), kmh
    assert sorted(k for k, *_x in results["alone"]) == sorted(SPEEDS_KMH)


def test_nominal_classifier_errors_are_the_papers(results) -> None:
    mean_err = {}
    for sensor in ("axle", "body"):
        errs = [a.error for *_x, a, _b in _windows(results, "nominal", sensor) if a.valid]
        assert len(errs) >= 20
        mean_err[sensor] = float(np.mean(errs))
        lo, hi = NOMINAL_ERROR_BAND[sensor]
        print(f"\nnominal (C, 50 km/h, sigma 0.05, 5 seeds) {sensor}: mean error {mean_err[sensor]:.3f} "
              f"(median {np.median(errs):.3f}, n {len(errs)}), band {lo}-{hi}")
        assert lo <= mean_err[sensor] <= hi
    assert mean_err["body"] >= BODY_OVER_AXLE_ERROR_MIN * mean_err["axle"]


@pytest.mark.parametrize("sensor", ["axle", "body", "fused"])
def test_all_classes_a_to_f_correct_at_50_kmh(results, sensor) -> None:
    seen = set()
    for _k, _s, _kmh, lvl, _lg, a, b in _windows(results, "centre", sensor):
        # provisional outputs (the first half segment and windows below k_min segments after
        # a restart) are not the paper's score; the body's, from a half segment with ~20 fit
        # bins, can miss a class-centre road (measured: D read as C once)
        if a.valid and not a.provisional:
            assert a.level == lvl and b.level == lvl, (sensor, lvl, a)
            seen.add(lvl)
    assert seen == set(LEVELS)


@pytest.mark.parametrize("sensor", ["axle", "fused"])
def test_class_f_reads_f_at_high_speed_on_the_axle(results, sensor) -> None:
    for kmh in ROUGH_SPEEDS_KMH:
        levels = [a.level for _k, _s, v, _l, _lg, a, _b in _windows(results, "rough", sensor)
                  if v == kmh and a.valid and a.level != LEVEL_UNKNOWN]
        print(f"\nclass-centre F at {kmh} km/h, {sensor}: confirmed levels {levels}")
        assert len(levels) >= 3 and np.mean([lv == 5 for lv in levels]) >= ROUGH_CORRECT_MIN, (kmh, levels)


@pytest.mark.parametrize("sensor", ["axle", "body", "fused"])
def test_accuracy_and_errors_per_class_on_the_test_set(results, sensor) -> None:
    per = {}
    hits = []
    for _k, _s, kmh, lvl, lg, a, _b in _windows(results, "set", sensor):
        if a.valid and a.level != LEVEL_UNKNOWN:
            hits.append(a.level == lvl)
            per.setdefault(lvl, []).append((a.error, a.log_gd - lg, a.level == lvl))
    acc = float(np.mean(hits))
    by_speed = {}
    for _k, _s, kmh, lvl, _lg, a, _b in _windows(results, "set", sensor):
        if a.valid and a.level != LEVEL_UNKNOWN:
            by_speed.setdefault(kmh, []).append(a.level == lvl)
    lines = [f"  {'ABCDEF'[lvl]}: error {np.mean([e for e, _d, _h in v]):.2f}, log Gd bias "
             f"{np.mean([d for _e, d, _h in v]):+.3f} sd {np.std([d for _e, d, _h in v]):.3f}, "
             f"correct {np.mean([h for _e, _d, h in v]):.3f} (n {len(v)})" for lvl, v in sorted(per.items())]
    print(f"\ntest set {sensor} (A-F drawn in class, 30-120 km/h): accuracy {acc:.3f} over {len(hits)} "
          "windows; by speed " + ", ".join(f"{k} km/h {np.mean(v):.3f}" for k, v in sorted(by_speed.items()))
          + "\n" + "\n".join(lines))
    assert acc >= ACCURACY_MIN[sensor]


def _accuracy(results, sensor) -> tuple[float, int]:
    hits = [a.level == lvl for _k, _s, _kmh, lvl, _lg, a, _b in _windows(results, "set", sensor)
            if a.valid and a.level != LEVEL_UNKNOWN]
    return float(np.mean(hits)), len(hits)


def test_fused_is_at_least_as_accurate_as_the_axle(results) -> None:
    acc = {s: _accuracy(results, s) for s in ("axle", "body", "fused")}
    used = [a.sensor for _k, s, *_x, a, _b in _windows(results, "set", "fused") if a.valid]
    print("\nnominal vehicle test set accuracy: " + ", ".join(f"{s} {v:.3f} ({n} windows)" for s, (v, n) in acc.items())
          + f"; fused estimates from both {used.count(2)}, axle only {used.count(0)}, body only {used.count(1)}; "
          f"body hops deferred (staggering) {results['deferred']}")
    assert acc["fused"][0] >= acc["axle"][0] - FUSED_VS_AXLE_MAX_LOSS
    assert used.count(2) > used.count(0) + used.count(1)
