"""The accuracy study's extra lines (near-boundary roads, short segment, ramp) and its
intervals over roads: what they drive and how they are summed (no simulation)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from plant.road import level_of_gd
from tools.studies import accuracy_lines, tracking
from tools.studies.accuracy import accuracy_ci


@pytest.mark.parametrize("vehicle", ["default", "no_stops"])
def test_near_boundary_roads_lie_inside_the_band_on_both_sides(vehicle) -> None:
    lines = {ln.name: ln for ln in accuracy_lines.lines(vehicle)}
    assert list(lines) == ["near-boundary-BC", "near-boundary-DE", "short-E-in-C", "ramp-B-D"]
    for name, lower in (("near-boundary-BC", 1), ("near-boundary-DE", 3)):
        edge = tracking._class_log_bounds(lower)[1]
        for s in range(6):
            spec = lines[name].spec(s, 2026)
            assert spec.vehicle == vehicle and len(spec.segments) == 1
            gd = spec.segments[0][1]
            d = math.log10(gd) - edge
            lo, hi = accuracy_lines.NEAR_BOUNDARY_DEC
            assert lo <= abs(d) <= hi
            assert int(level_of_gd(gd)) == (lower + 1 if s % 2 == 0 else lower)
    assert lines["short-E-in-C"].spec(0, 2026).vehicle == vehicle
    assert len(lines["ramp-B-D"].spec(0, 2026).segments) == 2


def test_accuracy_interval_is_over_roads_not_windows() -> None:
    def rec(seed: int, ok: bool) -> SimpleNamespace:
        return SimpleNamespace(seed=seed, level=2, raw_level=2 if ok else 3)

    # road 0: 9 of 10 windows right; road 1: 1 of 2; road 2: 3 of 3
    rs = [rec(0, i < 9) for i in range(10)] + [rec(1, i < 1) for i in range(2)] + [rec(2, True) for _ in range(3)]
    m, h = accuracy_ci(rs)
    assert m == pytest.approx((0.9 + 0.5 + 1.0) / 3) and h > 0
    m1, h1 = accuracy_ci([r for r in rs if r.seed == 0])
    assert m1 == pytest.approx(0.9) and math.isnan(h1)


def test_extra_lines_are_summed_and_tabled_per_line(monkeypatch) -> None:
    from tools.verdicts.tracking import track_levels

    def fake_run_line(line, n_seeds, root_seed, sensor="fused"):
        # every road: right from 100 m on, one change at 400 m seen 50 m late
        out = []
        for s in range(n_seeds):
            t = track_levels([0.0, 100.0, 400.0, 450.0], [15, 2, 2, 4], [2, 2, 4, 4], end_m=800.0)
            out.append(tracking.SeedResult(line=line.name, seed=s, tracking=t, settled=(4, 3 + s % 2)))
        return out

    monkeypatch.setattr(tracking, "run_line", fake_run_line)
    seen = []
    rows = accuracy_lines.run_lines(3, 2026, "no_stops", progress=seen.append)
    assert [r["line"] for r in rows] == [ln.name for ln in accuracy_lines.lines()] and len(seen) == 4
    r = rows[0]
    assert r["seeds"] == 3 and r["median_delay_m"] == pytest.approx(50.0) and r["never"] == 0
    assert r["correct_share"]["mean"] == pytest.approx(650.0 / 800.0)
    md = accuracy_lines.lines_md(rows)
    assert md.count("\n") == 1 + len(rows) and "| near-boundary-DE |" in md and "50 m" in md
