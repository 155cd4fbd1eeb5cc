"""Back to back, exact: the compiled integer kernels of the road classifier
(:mod:`ecu.classifier.kernels_compiled`) against the pure integer kernels
(:mod:`ecu.classifier.kernels_q`), bit for bit: kernel by kernel on random inputs (the FIR
decimator, a segment's spectrum, the Welch window, the fit, including the fit's fall-back
where its int64 range is not proven), and the whole pipeline (axle, body, fused) on random
signals and on plant signals of three roads.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.app import classifier_config_for
from ecu.classifier.classifiers import RoadClassifierQ
from ecu.classifier.config import band_plan, kmh_to_raw
from ecu.classifier.fused import FusedClassifier
from ecu.classifier.kernels_q import IntegerKernels, WindowQ
from ecu.classifier.tables import load_transfer_tables

pytest.importorskip("numba")
from ecu.classifier import kernels_nb  # noqa: E402
from ecu.classifier.kernels_compiled import CompiledIntegerKernels  # noqa: E402

TABLES = load_transfer_tables()
CFG = {s: classifier_config_for(TABLES, s) for s in ("axle", "body")}
KP = {s: IntegerKernels(CFG[s], TABLES) for s in CFG}
KC = {s: CompiledIntegerKernels(CFG[s], TABLES) for s in CFG}
I16 = st.integers(-(1 << 15), (1 << 15) - 1)
SENSOR = st.sampled_from(["axle", "body"])


@settings(max_examples=40, deadline=None)
@given(SENSOR, st.data())
def test_fir_decimators_are_identical(sensor: str, data) -> None:
    d = data.draw(st.sampled_from(sorted(KP[sensor]._rom.fir_q15)))
    p, c = KP[sensor].decimator(d), KC[sensor].decimator(d)
    xs = data.draw(st.lists(st.one_of(I16, st.sampled_from([-(1 << 15), (1 << 15) - 1])), min_size=1,
                            max_size=4 * p.taps))
    assert [p.push(x) for x in xs] == [c.push(x) for x in xs]


def _segment(rng, n: int, kind: int) -> list[int]:
    if kind == 0:
        return [0] * n
    if kind == 1:  # full-scale FIR outputs (int16 << 8) of either sign
        return [int(v) for v in rng.choice([-(1 << 23), (1 << 23) - 1], n)]
    scale = [1, 3, 200, 1 << 12, 1 << 20, 1 << 30][kind % 6]
    return [int(v) for v in np.clip(rng.standard_normal(n) * scale, -(1 << 31), (1 << 31) - 1)]


@settings(max_examples=40, deadline=None)
@given(SENSOR, st.integers(0, 11), st.booleans(), st.integers(0, 2**32 - 1))
def test_segment_spectra_are_identical(sensor: str, kind: int, half: bool, seed: int) -> None:
    n = CFG[sensor].fft_len // (2 if half else 1)
    seg = _segment(np.random.default_rng(seed), n, kind)
    p, c = KP[sensor], KC[sensor]
    band = band_plan(CFG[sensor])[0]
    p.store_spectrum(1, seg, band)
    c.store_spectrum(1, seg, band)
    assert np.array_equal(p._ring[1], c._ring[1]) and p._ring_exp[1] == c._ring_exp[1]


def _random_ring(k: KP, rng, zero_bin: bool) -> None:
    k._ring[:] = rng.integers(0, 1 << 32, k._ring.shape)
    if zero_bin:
        k._ring[:, rng.integers(0, k._ring.shape[1])] = 0
    k._ring_exp[:] = [int(e) for e in rng.integers(-70, 10, len(k._ring_exp))]


@settings(max_examples=60, deadline=None)
@given(SENSOR, st.integers(0, 2**32 - 1), st.booleans())
def test_windows_and_fits_are_identical(sensor: str, seed: int, zero_bin: bool) -> None:
    rng = np.random.default_rng(seed)
    p, c = KP[sensor], KC[sensor]
    _random_ring(p, rng, zero_bin and rng.random() < 0.5)
    c._ring[:] = p._ring
    c._ring_exp[:] = p._ring_exp
    k_max = CFG[sensor].k_max
    k = int(rng.integers(1, k_max + 1))
    slots = [int(s) for s in rng.permutation(k_max)[:k]]
    nb = p._ring.shape[1]
    a = int(rng.integers(0, nb - 1))
    z = int(rng.integers(a + 1, nb + 1))
    band = band_plan(CFG[sensor])[int(rng.integers(0, len(band_plan(CFG[sensor]))))]
    v_raw = int(rng.integers(kmh_to_raw(20), kmh_to_raw(150)))
    wp, wc = p.window(slots, band, a, z, v_raw), c.window(slots, band, a, z, v_raw)
    assert (wp is None) == (wc is None)
    if wp is None:
        return
    assert np.array_equal(wp.log2_psd_q16, wc.log2_psd_q16) and np.array_equal(wp.u_q12, wc.u_q12)
    assert (wp.band, wp.a, wp.z, wp.log2_speed_q16, wp.v_raw, wp.n_segments) == \
        (wc.band, wc.a, wc.z, wc.log2_speed_q16, wc.v_raw, wc.n_segments)
    for level in range(8):
        assert p.fit(wp, level) == c.fit(wc, level)


@settings(max_examples=60, deadline=None)
@given(SENSOR, st.integers(0, 2**32 - 1), st.sampled_from([1, 1 << 16, 1 << 22, 1 << 30, 1 << 40]))
def test_fits_at_the_extremes_and_beyond_the_proven_range(sensor: str, seed: int, scale: int) -> None:
    """Abscissae and PSDs of any size: the compiled fit agrees, on its own where its int64
    range is proven and through the pure fit where it is not (both happen here)."""
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 300))
    u = np.sort(rng.integers(0, 1 << 16, m)).astype(np.int64)
    if rng.random() < 0.2:
        u[:] = u[0]  # degenerate: one abscissa
    y = rng.integers(-scale, scale + 1, m).astype(np.int64)
    w = WindowQ(band=0, a=0, z=m, log2_psd_q16=y, u_q12=u, log2_speed_q16=int(rng.integers(-(1 << 20), 1 << 22)),
                v_raw=1000, n_segments=1)
    p, c = KP[sensor], KC[sensor]
    h = p._h_q16[0]
    if h.shape[1] < m:
        return
    level = int(rng.integers(0, 8))
    assert p.fit(w, level) == c.fit(w, level)


def test_the_fit_falls_back_where_it_is_not_proven() -> None:
    """A steep line: the compiled fit reports its range as unproven (and the kernel set then
    runs the pure fit, which the test above holds equal)."""
    m = 64
    u = np.arange(m, dtype=np.int64) * 1000
    y = np.arange(m, dtype=np.int64) * (1 << 22)
    out = np.zeros(kernels_nb.FIT_WORDS, dtype=np.int64)
    zero = np.zeros(m, dtype=np.int64)
    assert kernels_nb.fit_iso(u, y, zero, 0, 0, 0, 0, 0, 0, 0, out) == kernels_nb.FIT_UNPROVEN
    assert kernels_nb.fit_iso(u, y // (1 << 12), zero, 0, 0, 0, 0, 0, 0, 0, out) == kernels_nb.FIT_OK


def _pipelines(sensor: str):
    if sensor == "fused":
        return (FusedClassifier(RoadClassifierQ(CFG["axle"], TABLES), RoadClassifierQ(CFG["body"], TABLES)),
                FusedClassifier(RoadClassifierQ(CFG["axle"], TABLES, kernels="compiled"),
                                RoadClassifierQ(CFG["body"], TABLES, kernels="compiled")))
    return RoadClassifierQ(CFG[sensor], TABLES), RoadClassifierQ(CFG[sensor], TABLES, kernels="compiled")


def _same_outputs(sensor: str, axle, body, speed) -> int:
    p, c = _pipelines(sensor)
    n_valid = 0
    for k in range(len(speed)):
        ax = None if axle[k] is None else int(axle[k])
        bd = None if body[k] is None else int(body[k])
        s = None if speed[k] is None else int(speed[k])
        if sensor == "fused":
            op, oc = p.push_samples(ax, bd, s), c.push_samples(ax, bd, s)
        else:
            x = ax if sensor == "axle" else bd
            op, oc = p.push_sample(x, s), c.push_sample(x, s)
        assert op == oc, (k, op, oc)
        n_valid += op is not None and op.valid
    return n_valid


@pytest.mark.parametrize("sensor", ["axle", "body", "fused"])
def test_pipelines_are_identical_on_random_signals(sensor: str) -> None:
    rng = np.random.default_rng(11)
    n = 40_000
    axle = list(np.clip(np.convolve(rng.standard_normal(n) * 400, np.ones(4) / 4, "same"), -32768, 32767).astype(int))
    body = list(np.clip(np.cumsum(rng.standard_normal(n)) * 20 % 20000 - 10000, -32768, 32767).astype(int))
    speed = [kmh_to_raw(40 + 50 * (k // 10_000 % 2)) + int(rng.integers(-20, 20)) for k in range(n)]
    for k in range(n):  # gaps, rails, a stale speed: the pipeline's decisions on bad input too
        if k % 997 == 5:
            axle[k] = None
        if k % 1499 == 9:
            body[k] = None
        if 17_000 <= k < 17_040:
            speed[k] = None
        if k % 3001 == 0:
            axle[k] = 32767
    assert _same_outputs(sensor, axle, body, speed) > 3


@pytest.fixture(scope="module")
def plant_signals():
    """Raw axle and body integers of the plant on three roads (B 50, D 80, F 100 km/h), 40 s each."""
    from plant.params import NO_STOPS
    from plant.reference_control import HybridController
    from plant.road import RoadSegment, temporal_road_inputs
    from plant.sensors import axle_config, body_config, measure, raw_counts
    from plant.simulate import simulate_batch

    cases = [(1, 50.0), (3, 80.0), (5, 100.0)]
    dt_s, duration_s = 1e-3, 40.0
    q1s, q2s = [], []
    for level, kmh in cases:
        v = kmh / 3.6
        _t, q1, q2 = temporal_road_inputs(RoadSegment(length_m=v * duration_s + 1.0, level=level), v, dt_s,
                                          duration_s, seed=level + 3, wheelbase_m=NO_STOPS.wheelbase_m)
        q1s.append(q1)
        q2s.append(q2)
    n = min(len(q) for q in q1s)
    res = simulate_batch(NO_STOPS, np.array([q[:n] for q in q1s]), np.array([q[:n] for q in q2s]),
                         HybridController(beta=np.full(len(cases), 0.6)), dt_s=dt_s, control_period_steps=2)
    out = []
    for c, (_level, kmh) in enumerate(cases):
        rng = np.random.default_rng(c)
        ax, bd = axle_config(0.05), body_config(0.05)
        a = raw_counts(measure(res.acc_y1_mps2[c, ::2], ax, rng), ax)
        b = raw_counts(measure(res.acc_y3_mps2[c, ::2], bd, rng), bd)
        out.append((list(a), list(b), [kmh_to_raw(kmh)] * len(a)))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["axle", "body", "fused"])
def test_pipelines_are_identical_on_plant_signals(plant_signals, sensor: str) -> None:
    valid = sum(_same_outputs(sensor, a, b, s) for a, b, s in plant_signals)
    assert valid >= 9  # the windows filled and gave estimates on every road
