"""Road-change detection: the CUSUM state machine, and the pipeline on synthetic roads with a
change (both kernel sets): the window restarts on the new road, provisional estimates while it
refills, and a stationary road keeps its long window."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ecu.classifier.change import ChangeDetector
from ecu.classifier.classifiers import RoadClassifierFloat, RoadClassifierQ
from ecu.classifier.config import ClassifierConfig, kmh_to_raw
from ecu.classifier.synthetic import synthetic_run
from ecu.errors import ConfigError

CFG = ClassifierConfig()
GD_C, GD_E = 256e-6, 4096e-6


def test_cusum_fires_on_a_sustained_shift_not_on_spread_within_the_drift() -> None:
    d = ChangeDetector(drift_q10=150, threshold_q10=250)
    assert not any(d.step(x) for x in (140, -140, 100, -150, 0) * 20)     # within the drift
    assert not d.step(300) and d.pos_q10 == 150                           # evidence builds up ...
    assert d.step(300) and d.fired == 1 and d.pos_q10 == d.neg_q10 == 0   # ... fires and resets
    assert not d.step(-350) and d.step(-350) and d.fired == 2             # the other side
    d.step(-390)
    d.reset()
    assert d.neg_q10 == 0 and d.fired == 2


def _road(parts, kmh: float) -> np.ndarray:
    """Synthetic raw axle samples of consecutive roads ``(gd, metres, seed)`` at one speed."""
    v = kmh / 3.6
    return np.concatenate([synthetic_run(gd, v, m / v, seed=s)[0] for gd, m, s in parts])


def _feed(clf, raw, speed_raw):
    return [o for x in raw if (o := clf.push_sample(int(x), speed_raw)) is not None]


@pytest.mark.parametrize("cls", [RoadClassifierQ, RoadClassifierFloat])
def test_a_change_restarts_the_window_on_the_new_road(synth_tables, cls) -> None:
    kmh = 50
    raw = _road([(GD_C, 500.0, 31), (GD_E, 400.0, 32)], kmh)
    c = cls(CFG, synth_tables)
    out = _feed(c, raw, kmh_to_raw(kmh))
    hop_m = CFG.fft_len // 2 * 4 / 500 * kmh / 3.6             # D = 4 at 50 km/h
    x = [(i + 1) * hop_m for i in range(len(out))]
    before = [o for o, xm in zip(out, x) if xm < 480]
    assert all(o.level == 2 and not o.road_change for o in before[3:])    # C, long window kept
    assert max(o.n_segments for o in before) == 5
    fired = [i for i, o in enumerate(out) if o.road_change]
    assert len(fired) == 1 and 500 < x[fired[0]] < 500 + 2.5 * hop_m + 60
    after = out[fired[0]:]
    assert after[0].provisional and after[0].n_segments == CFG.change_keep_segments
    # one hop by the margin: E within two hops of the detection; the long window takes over
    assert next(i for i, o in enumerate(after) if o.level == 4) <= 1
    assert all(o.level == 4 for o in after[2:])
    full = next(i for i, o in enumerate(after) if not o.provisional)
    assert after[full].n_segments == CFG.k_min and all(o.provisional for o in after[:full])


@pytest.mark.parametrize("kmh", [40, 90])
def test_a_stationary_road_keeps_its_long_window(synth_tables, kmh) -> None:
    raw = _road([(GD_C, 1200.0, 40 + kmh)], kmh)
    c = RoadClassifierQ(CFG, synth_tables)
    out = _feed(c, raw, kmh_to_raw(kmh))
    assert c.detector.fired == 0 and not any(o.road_change for o in out)
    assert all(o.level == 2 for o in out) and out[-1].n_segments >= 5


def test_without_detection_the_old_road_stays_a_window_long(synth_tables) -> None:
    kmh = 50
    raw = _road([(GD_C, 500.0, 31), (GD_E, 400.0, 32)], kmh)
    on = _feed(RoadClassifierQ(CFG, synth_tables), raw, kmh_to_raw(kmh))
    off = _feed(RoadClassifierQ(dataclasses.replace(CFG, change_detect=False), synth_tables), raw, kmh_to_raw(kmh))
    first_e = [next(i for i, o in enumerate(out) if o.level == 4) for out in (on, off)]
    assert first_e[0] < first_e[1]
    assert not any(o.road_change for o in off)


def test_the_first_half_segment_gives_a_provisional_estimate(synth_tables) -> None:
    raw = _road([(GD_C, 300.0, 5)], 50)
    out = _feed(RoadClassifierQ(CFG, synth_tables), raw, kmh_to_raw(50))
    assert out[0].valid and out[0].provisional and out[0].n_segments == 1 and out[0].level == 2
    # the first full segment (which contains the half) replaces it: from then on the windows
    # are those of a run without the half segment, one output later
    assert out[1].n_segments == 1 and out[CFG.k_min].n_segments == CFG.k_min and not out[CFG.k_min].provisional
    plain = dataclasses.replace(CFG, restart_half_segment=False)
    out2 = _feed(RoadClassifierQ(plain, synth_tables), raw, kmh_to_raw(50))
    assert len(out2) == len(out) - 1 and out2[0].n_segments == 1 and out2[0].provisional
    assert [o.log_gd_q10 for o in out2] == [o.log_gd_q10 for o in out[1:]]
    assert [o.n_segments for o in out2] == [o.n_segments for o in out[1:]]


def test_change_settings_are_checked() -> None:
    assert ClassifierConfig().change_detect and not ClassifierConfig(sensor="body").change_detect
    assert ClassifierConfig(change_drift=0.15, change_threshold=0.25).change_cusum_q10 == (154, 256)
    for bad in (dict(change_detect=1), dict(change_drift=-0.1), dict(change_threshold=float("nan")),
                dict(change_keep_segments=5), dict(provisional_k_min=0), dict(provisional_k_min=4),
                dict(confirm_hops_weak=0), dict(restart_half_segment="yes")):
        with pytest.raises(ConfigError):
            ClassifierConfig(**bad)
