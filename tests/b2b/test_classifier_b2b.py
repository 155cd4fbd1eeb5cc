"""Back-to-back: the integer road classifier against its float reference, on the plant.

One module fixture simulates, with the plant and the true-state hybrid controller at each
level's beta, a test set of A-F roads (Gd(n0) drawn anywhere inside the class, so boundary
cases occur) at 30-120 km/h, plus class-centre roads at 50 km/h, and runs both classifiers
on the front-axle and the body centre-of-mass sensors (noise sigma 0.05 m/s^2). Speeds are
spread over two processes. ``pytest -s`` prints the figures.
"""

from __future__ import annotations

import multiprocessing as mp
import time

import numpy as np
import pytest

from tools.calibration.build import BETA_BY_LEVEL, simulate_cases
from ecu.classifier.config import default_config, kmh_to_raw
from ecu.classifier.classifiers import RoadClassifierFloat, RoadClassifierQ
from ecu.classifier.types import LEVEL_UNKNOWN
from ecu.classifier.tables import load_transfer_tables

#: Integer and float confirmed level agree on at least this fraction of windows.
LEVEL_AGREEMENT_MIN = 0.999
#: |log10 Gd(n0) integer - float| limit [decades].
LOG_GD_MAX_DELTA_DEC = 0.02
#: Mean classifier error (min ISO cost), class C, 50 km/h, sigma 0.05, 5 seeds, within these
#: bands. Paper: axle 0.45, body 1.36; PHYSICS.md's reconstruction 0.46 and 1.23-1.57 with
#: the paper's single 100 m periodogram. Our 180 m (axle) / 360 m (body) Welch windows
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
SIGMA_MPS2 = 0.05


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


def _fused_pair(tables):
    from ecu.classifier.fused import FusedClassifier

    return (FusedClassifier(RoadClassifierQ(default_config("axle"), tables), RoadClassifierQ(default_config("body"), tables)),
            FusedClassifier(RoadClassifierFloat(default_config("axle"), tables),
                            RoadClassifierFloat(default_config("body"), tables)))


def _run_fused(clf, axle, body, speed_raw) -> tuple[list, int, int]:
    """Outputs of one fused run, cycles with two hops (must be 0) and deferred body hops."""
    out, both, deferred = [], 0, 0
    for a, b in zip(axle, body):
        o = clf.push_samples(a, b, speed_raw)
        both += clf.axle.hop_ran and clf.body.hop_ran
        deferred += clf.body._deferred is not None
        if o is not None:
            out.append(o)
    return out, both, deferred


def _run_speed(kmh: int) -> tuple[list, float, float, int]:
    """Simulate one speed and run both classifiers on both sensors, and fused."""
    t0 = time.perf_counter()
    cases = _cases_for_speed(kmh)
    runs = simulate_cases(kmh, [(gd, beta, seed) for _k, _l, gd, beta, seed in cases], ROAD_M, SIGMA_MPS2)
    t_sim = time.perf_counter() - t0
    tables = load_transfer_tables()
    speed_raw = kmh_to_raw(kmh)
    rows = []
    t_q = 0.0
    deferred = 0
    for (kind, lvl, gd, _b, _s), (axle, body, _q) in zip(cases, runs):
        for sensor, raw in (("axle", axle), ("body", body)):
            cfg = default_config(sensor)
            cq, cf = RoadClassifierQ(cfg, tables), RoadClassifierFloat(cfg, tables)
            samples = [int(x) for x in raw]
            t1 = time.perf_counter()
            oq = [o for x in samples if (o := cq.push_sample(x, speed_raw)) is not None]
            t_q += time.perf_counter() - t1
            of = [o for x in samples if (o := cf.push_sample(x, speed_raw)) is not None]
            rows.append((kind, sensor, kmh, lvl, float(np.log10(gd)), oq, of))
        fq, ff = _fused_pair(tables)
        ax_i, bd_i = [int(x) for x in axle], [int(x) for x in body]
        oq, both_q, defer_q = _run_fused(fq, ax_i, bd_i, speed_raw)
        of, both_f, defer_f = _run_fused(ff, ax_i, bd_i, speed_raw)
        assert both_q == both_f == 0 and defer_q == defer_f
        deferred += defer_q
        rows.append((kind, "fused", kmh, lvl, float(np.log10(gd)), oq, of))
    return rows, t_sim, t_q, deferred


@pytest.fixture(scope="module")
def results():
    try:
        ctx = mp.get_context("fork")
    except ValueError:  # pragma: no cover - no fork on this platform
        ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        parts = pool.map(_run_speed, sorted(SPEEDS_KMH))
    rows = [r for p in parts for r in p[0]]
    return {"rows": rows, "t_sim": sum(p[1] for p in parts), "t_q": sum(p[2] for p in parts),
            "deferred": sum(p[3] for p in parts)}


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
    print(f"\nb2b: {len(pairs)} windows ({len(valid)} valid): confirmed level agreement "
          f"{same_level:.5f}, raw level agreement {same_raw:.5f}, |d log Gd| max {d_log.max():.5f} "
          f"mean {d_log.mean():.5f} decades, |d error| max {d_err.max():.4f}")
    assert same_valid
    assert same_level >= LEVEL_AGREEMENT_MIN
    assert d_log.max() <= LOG_GD_MAX_DELTA_DEC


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
        if a.valid:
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


def test_python_time_per_window(results) -> None:
    n = sum(1 for *_x, a, _b in _windows(results) if a is not None)
    per_window_ms = results["t_q"] / n * 1e3
    print(f"\ninteger classifier in Python: {per_window_ms:.2f} ms per window (incl. its ~256*D cycles), "
          f"plant simulation {results['t_sim']:.1f} s")
    assert per_window_ms < 1000.0
