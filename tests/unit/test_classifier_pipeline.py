"""The classifier pipeline on synthetic roads, with both kernel sets: levels, window filling,
restarts, the gap hold, bad input, hop deferral and the window view."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ecu.classifier.classifiers import RoadClassifierFloat, RoadClassifierQ
from ecu.classifier.config import ClassifierConfig, band_plan, kmh_to_raw
from ecu.classifier.synthetic import synthetic_run
from ecu.classifier.types import (
    ERROR_Q6_NONE,
    FAULT_ACC_CLIPPED,
    FAULT_ACC_RANGE,
    FAULT_FILLING,
    FAULT_HELD,
    FAULT_SPEED_RANGE,
    FAULT_STALE,
    LEVEL_UNKNOWN,
    LOG_GD_Q10_NONE,
)
from ecu.errors import CalibrationError

CFG = ClassifierConfig()
#: No provisional estimates: a restarted window gives none before k_min full segments.
CFG_FILL = dataclasses.replace(CFG, restart_half_segment=False, provisional_k_min=CFG.k_min)
GD_C = 256e-6


def _feed(clf, raw, speed_raw):
    return [o for x in raw if (o := clf.push_sample(int(x), speed_raw)) is not None]


@pytest.mark.parametrize("level,kmh", [(0, 80), (1, 120), (2, 50), (3, 100), (4, 60), (5, 30)])
def test_synthetic_roads_are_classified_and_both_kernel_sets_agree(synth_tables, level, kmh) -> None:
    gd = 16e-6 * 4 ** level
    raw, _q = synthetic_run(gd, kmh / 3.6, 45, seed=50 + level)
    sr = kmh_to_raw(kmh)
    oq = _feed(RoadClassifierQ(CFG, synth_tables), raw, sr)
    of = _feed(RoadClassifierFloat(CFG, synth_tables), raw, sr)
    assert len(oq) == len(of) > 0
    valid = [(a, b) for a, b in zip(oq, of) if a.valid]
    assert len(valid) >= 5
    for a, b in valid:
        assert a.level == level and b.level == level
        assert abs(a.log_gd - b.log_gd_f) < 0.002
        assert abs(a.error - b.error_f) < 0.05
        assert a.sensor == 0 and a.first_pass_level == level
    assert abs(np.mean([a.log_gd for a, _ in valid]) - math.log10(gd)) < 0.1


def test_window_fills_before_the_first_estimate(synth_tables) -> None:
    raw, _q = synthetic_run(GD_C, 50 / 3.6, 30, seed=3)
    out = _feed(RoadClassifierQ(CFG_FILL, synth_tables), raw, kmh_to_raw(50))
    first_valid = next(i for i, o in enumerate(out) if o.valid)
    assert first_valid == CFG.k_min - 1
    for o in out[:first_valid]:
        assert o.level == LEVEL_UNKNOWN and o.fault_bits & FAULT_FILLING and o.error_q6 == ERROR_Q6_NONE
        assert o.log_gd_q10 == LOG_GD_Q10_NONE


def test_reset_gives_identical_results(synth_tables) -> None:
    raw, _q = synthetic_run(GD_C, 70 / 3.6, 25, seed=4)
    c = RoadClassifierQ(CFG, synth_tables)
    a = _feed(c, raw, kmh_to_raw(70))
    c.reset()
    assert _feed(c, raw, kmh_to_raw(70)) == a


@pytest.mark.parametrize("cfg", [CFG_FILL, CFG])
def test_decimation_change_restarts_window_but_keeps_level(synth_tables, cfg) -> None:
    c = RoadClassifierQ(cfg, synth_tables)
    raw, _q = synthetic_run(GD_C, 40 / 3.6, 40, seed=5)
    out = _feed(c, raw, kmh_to_raw(40))
    assert out[-1].valid and out[-1].level == 2
    raw2, _q = synthetic_run(GD_C, 90 / 3.6, 10, seed=6)
    out2 = _feed(c, raw2, kmh_to_raw(90))
    if cfg is CFG_FILL:
        assert out2[0].fault_bits & FAULT_FILLING and not out2[0].valid
    else:   # the first half segment on the new band: a provisional estimate
        assert out2[0].valid and out2[0].provisional and out2[0].n_segments == 1
    assert out2[0].level == 2 and out2[0].band == band_plan(CFG)[6].index


def _assert_invalid(o, bit):
    assert o is not None and not o.valid and o.level == LEVEL_UNKNOWN and o.fault_bits & bit
    assert o.error_q6 == ERROR_Q6_NONE and o.log_gd_q10 == LOG_GD_Q10_NONE


@pytest.mark.parametrize("cls", [RoadClassifierQ, RoadClassifierFloat])
@pytest.mark.parametrize("acc,speed,bit", [
    (0, 0, FAULT_SPEED_RANGE), (0, 65535, FAULT_SPEED_RANGE), (0, -5, FAULT_SPEED_RANGE),
    (0, 1.5, FAULT_SPEED_RANGE), (0, None, FAULT_STALE), (None, 3556, FAULT_STALE),
    (40000, 3556, FAULT_ACC_RANGE), (-40000, 3556, FAULT_ACC_RANGE), (1.5, 3556, FAULT_ACC_RANGE),
    (True, 3556, FAULT_ACC_RANGE), ("7", 3556, FAULT_ACC_RANGE),
])
def test_bad_inputs_give_unknown_and_a_fault_bit(synth_tables, cls, acc, speed, bit) -> None:
    # no gap tolerance here: one missing sample must halt (the hold is tested below)
    c = cls(dataclasses.replace(CFG_FILL, hold_max_cycles=0), synth_tables)
    raw, _q = synthetic_run(GD_C, 50 / 3.6, 30, seed=8)
    out = _feed(c, raw, kmh_to_raw(50))
    assert out[-1].valid and out[-1].level == 2
    _assert_invalid(c.push_sample(acc, speed), bit)
    # while halted an invalid output every stall_cycles, then recovery from a fresh window
    outs = [c.push_sample(acc, speed) for _ in range(CFG.stall_cycles)]
    assert sum(o is not None for o in outs) == 1
    after = _feed(c, raw, kmh_to_raw(50))
    assert after[0].level == LEVEL_UNKNOWN and after[-1].valid and after[-1].level == 2


def _feed_with_gaps(clf, raw, speed_raw, missing):
    return [o for i, x in enumerate(raw)
            if (o := clf.push_sample(None if missing[i] else int(x), speed_raw)) is not None]


@pytest.mark.parametrize("cls", [RoadClassifierQ, RoadClassifierFloat])
def test_short_gaps_are_held_and_counted_not_restarts(synth_tables, cls) -> None:
    """Single missing cycles (a loaded realtime host) must not restart the window."""
    raw, _q = synthetic_run(GD_C, 50 / 3.6, 30, seed=8)
    missing = np.zeros(len(raw), dtype=bool)
    missing[500::97] = True                      # ~1 % of the cycles, isolated
    missing[3000:3000 + CFG.hold_max_cycles] = True   # one gap of exactly the limit
    ref = _feed(cls(CFG, synth_tables), raw, kmh_to_raw(50))
    c = cls(CFG, synth_tables)
    out = _feed_with_gaps(c, raw, kmh_to_raw(50), missing)
    assert len(out) == len(ref) and c.hold.outages == 0
    assert c.hold.held_total == int(missing.sum())
    assert not any(o.fault_bits & FAULT_STALE for o in out)
    valid = [o for o in out if o.valid]
    assert valid and valid[-1].level == 2 and all(0 < o.held_permille <= 20 for o in valid)
    assert not any(o.fault_bits & FAULT_HELD for o in valid)        # 1 % < held_max_pct 5 %
    assert abs(valid[-1].log_gd - ref[-1].log_gd) < 0.05


@pytest.mark.parametrize("cls", [RoadClassifierQ, RoadClassifierFloat])
def test_a_gap_longer_than_the_hold_restarts_the_window(synth_tables, cls) -> None:
    raw, _q = synthetic_run(GD_C, 50 / 3.6, 30, seed=8)
    c = cls(CFG_FILL, synth_tables)
    out = _feed(c, raw, kmh_to_raw(50))
    assert out[-1].valid
    for _ in range(CFG.hold_max_cycles):
        assert c.push_sample(None, kmh_to_raw(50)) is None      # held
    _assert_invalid(c.push_sample(None, kmh_to_raw(50)), FAULT_STALE)
    assert c.hold.outages == 1
    # the held sample is forgotten: a single valid sample then a gap is not bridged by it
    after = _feed(c, raw, kmh_to_raw(50))
    assert after[0].level == LEVEL_UNKNOWN and after[0].fault_bits & FAULT_FILLING and after[-1].valid


@pytest.mark.parametrize("cls", [RoadClassifierQ, RoadClassifierFloat])
def test_a_window_with_many_held_samples_is_flagged(synth_tables, cls) -> None:
    raw, _q = synthetic_run(GD_C, 50 / 3.6, 30, seed=8)
    missing = np.zeros(len(raw), dtype=bool)
    missing[::10] = True                         # 10 % held > held_max_pct = 5
    out = [o for o in _feed_with_gaps(cls(CFG, synth_tables), raw, kmh_to_raw(50), missing) if o.valid]
    assert out and all(o.fault_bits & FAULT_HELD for o in out)
    # the first (half) segment also counts the cycles that filled the FIR (~7 % of its span)
    assert 95 <= out[0].held_permille <= 110 and out[0].n_segments == 1
    assert all(95 <= o.held_permille <= 105 for o in out[1:])


def test_nothing_to_hold_after_reset_is_an_outage(synth_tables) -> None:
    c = RoadClassifierQ(CFG, synth_tables)
    _assert_invalid(c.push_sample(None, kmh_to_raw(50)), FAULT_STALE)


def test_saturated_samples_are_used_and_flagged(synth_tables) -> None:
    raw, _q = synthetic_run(GD_C, 50 / 3.6, 30, seed=9)
    raw = raw.copy()
    raw[::997] = 32767
    out = _feed(RoadClassifierQ(CFG, synth_tables), raw, kmh_to_raw(50))
    assert out[-1].valid and out[-1].fault_bits & FAULT_ACC_CLIPPED
    assert 0 < out[-1].clipped_permille <= 2     # 1 in 997 input cycles


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.one_of(st.none(), st.integers(-70000, 70000), st.floats(), st.booleans()),
                          st.one_of(st.none(), st.integers(-10, 70000), st.floats())), min_size=1, max_size=300))
def test_garbage_never_raises(synth_tables, seq) -> None:
    c = RoadClassifierQ(CFG, synth_tables)
    for acc, sp in seq:
        o = c.push_sample(acc, sp)
        if o is not None:
            assert 0 <= o.level <= 7 or o.level == LEVEL_UNKNOWN
            assert 0 <= o.error_q6 <= 65535 and -32768 <= o.log_gd_q10 <= 32767


def test_tables_must_match_the_configuration(synth_tables) -> None:
    with pytest.raises(CalibrationError, match="front end"):
        RoadClassifierQ(dataclasses.replace(CFG, fir_taps_per_decimation=12), synth_tables)
    with pytest.raises(CalibrationError, match="sensor 'body'"):
        RoadClassifierFloat(ClassifierConfig(sensor="body"), synth_tables)
    with pytest.raises(CalibrationError, match="band"):
        RoadClassifierQ(dataclasses.replace(CFG, band_centres_kmh=(30, 50, 70, 90, 110)), synth_tables)


# ----------------------------------------------------------------------------- window view
def test_last_window_of_both_kernel_sets_agrees_and_matches_the_output(synth_tables) -> None:
    raw, _q = synthetic_run(GD_C, 60 / 3.6, 30, seed=21)
    cq, cf = RoadClassifierQ(CFG, synth_tables), RoadClassifierFloat(CFG, synth_tables)
    assert cq.last_window() is None and cf.last_window() is None
    oq, of = _feed(cq, raw, kmh_to_raw(60)), _feed(cf, raw, kmh_to_raw(60))
    wq, wf = cq.last_window(), cf.last_window()
    assert oq[-1].valid and of[-1].valid
    for w, o in ((wq, oq[-1]), (wf, of[-1])):
        assert w.table_level == o.first_pass_level and int(np.argmin(w.costs)) == o.raw_level
        assert w.n_segments == o.n_segments and len(w.costs) == 8
        assert abs(w.log_gd - o.log_gd) < 1e-3
        assert w.n_cpm.shape == w.log10_road_psd.shape and np.all(np.diff(w.n_cpm) > 0)
        # the line is the least-squares line through the per-bin points
        a, b = np.polyfit(np.log10(w.n_cpm), w.log10_road_psd, 1)
        assert abs(a - w.slope) < 2e-3 and abs(b - w.intercept) < 5e-3
        # class C road: the points scatter around the ISO C line
        iso_c = math.log10(GD_C) - 2 * (np.log10(w.n_cpm) + 1.0)     # n0 = 0.1 cycles/m
        assert abs(float(np.mean(w.log10_road_psd - iso_c))) < 0.3
    np.testing.assert_allclose(wq.n_cpm, wf.n_cpm, rtol=1e-3)   # log2 j in Q4.12, log2 v in Q16
    assert float(np.max(np.abs(wq.log10_road_psd - wf.log10_road_psd))) < 0.01
    assert abs(wq.slope - wf.slope) < 0.01 and abs(wq.intercept - wf.intercept) < 0.02
    assert max(abs(x - y) for x, y in zip(wq.costs, wf.costs)) < 0.5
    c = cq
    c.reset()
    assert c.last_window() is None


# ----------------------------------------------------------------------------- hop deferral
@pytest.mark.parametrize("cls", [RoadClassifierQ, RoadClassifierFloat])
def test_a_deferred_hop_gives_the_same_output_one_call_later(synth_tables, cls) -> None:
    raw, _q = synthetic_run(GD_C, 50 / 3.6, 25, seed=12)
    sr = kmh_to_raw(50)
    now, later = cls(CFG, synth_tables), cls(CFG, synth_tables)
    ref = [(i, o) for i, x in enumerate(raw) if (o := now.push_sample(int(x), sr)) is not None]
    got, pending = [], []
    for i, x in enumerate(raw):
        o = later.push_sample(int(x), sr, defer_hop=True)
        if later.hop_pending:
            pending.append(i)
            assert o is None and not later.hop_ran
        if o is not None:
            assert later.hop_ran          # the deferred hop ran at the start of this call
            got.append((i, o))
    assert len(ref) > 5 and [o for _i, o in got] == [o for _i, o in ref]
    assert [i for i, _o in got] == [i + 1 for i, _o in ref] and pending == [i for i, _o in ref]
