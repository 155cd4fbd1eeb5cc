"""The integer decision rules: confirmation, speed band hysteresis, segments per window, fit band."""

from __future__ import annotations

import pytest

from ecu.classifier.config import ClassifierConfig, band_plan, default_config, kmh_to_raw
from ecu.classifier.rules import confirm_level, fit_bins, segments_for_window, select_band

CFG = ClassifierConfig()


def test_confirmation_rule() -> None:
    m, n, w = 384, 2, 4
    assert confirm_level((15, 15, 0, 0), 3, 0, m, n, w) == (3, 15, 0, 0)       # first estimate at once
    assert confirm_level((3, 15, 0, 0), 3, 0, m, n, w) == (3, 15, 0, 0)
    s = confirm_level((3, 15, 0, 0), 4, m - 1, m, n, w)
    assert s == (3, 4, 0, 1)                                                    # below the margin: weak win
    s = confirm_level((3, 15, 0, 0), 4, m, m, n, w)
    assert s == (3, 4, 1, 1)                                                    # candidate, not yet
    assert confirm_level(s, 4, m, m, n, w) == (4, 15, 0, 0)                     # second win by the margin
    assert confirm_level(s, 4, m - 1, m, n, w) == (3, 4, 0, 2)                  # below: strong count restarts
    assert confirm_level(s, 5, m, m, n, w) == (3, 5, 1, 1)                      # another candidate
    assert confirm_level(s, 3, 0, m, n, w) == (3, 15, 0, 0)                     # current wins: cleared
    assert confirm_level((3, 15, 0, 0), 4, m, m, 1, w) == (4, 15, 0, 0)         # one hop (provisional)


def test_confirmation_by_persistence_without_the_margin() -> None:
    m, n, w = 384, 2, 4
    s = (3, 15, 0, 0)
    for i in range(w - 1):
        s = confirm_level(s, 4, 1, m, n, w)
        assert s == (3, 4, 0, i + 1)
    assert confirm_level(s, 4, 0, m, n, w) == (4, 15, 0, 0)                     # the w-th win in a row
    assert confirm_level(s, 3, 0, m, n, w) == (3, 15, 0, 0)                     # interrupted: nothing


def test_band_selection_hysteresis() -> None:
    bands = band_plan(CFG)
    h = kmh_to_raw(2)
    edge = bands[1].hi_raw  # 45 km/h
    assert select_band(bands, -1, edge - 1, h) == 1 and select_band(bands, -1, edge, h) == 2
    assert select_band(bands, 1, edge + h - 1, h) == 1 and select_band(bands, 1, edge + h, h) == 2
    assert select_band(bands, 2, edge - h, h) == 2 and select_band(bands, 2, edge - h - 1, h) == 1
    assert select_band(bands, -1, kmh_to_raw(180), h) == len(bands) - 1


def test_segments_cover_the_window_and_are_clipped() -> None:
    band = band_plan(CFG)[2]                              # 50 km/h
    for kmh in (40, 50, 55):
        v = kmh_to_raw(kmh)
        k = segments_for_window(CFG, band, v)
        seg_m = CFG.fft_len * band.decimation / 500 * v / 256
        assert CFG.k_min <= k <= CFG.k_max
        if CFG.k_min < k < CFG.k_max:                      # K segments overlapping by half cover the window
            assert (k + 1) * seg_m / 2 <= CFG.window_m < (k + 2) * seg_m / 2
    assert segments_for_window(CFG, band, 0) == CFG.k_max
    assert segments_for_window(CFG, band, kmh_to_raw(200)) == CFG.k_min


@pytest.mark.parametrize("sensor", ["axle", "body"])
def test_fit_band_stays_inside_the_physics_limits(sensor: str) -> None:
    """At every speed the fit bins lie in [max(3 bins, 0.011), min(n_max, 0.8 Nyquist)]."""
    cfg = default_config(sensor)
    bands = band_plan(cfg)
    for kmh in range(20, 201, 3):
        raw = kmh_to_raw(kmh)
        b = bands[select_band(bands, -1, raw, 0)]
        lo, hi = fit_bins(cfg, b, raw)
        n_per_bin = 500 / (cfg.fft_len * b.decimation * raw / 256)
        assert lo >= 3 and lo * n_per_bin >= 0.011 - 1e-12
        assert hi * n_per_bin <= cfg.fit_n_max_cpm + 1e-9
        assert hi <= 0.8 * cfg.fft_len / 2
        assert hi - lo + 1 >= cfg.fit_min_bins
