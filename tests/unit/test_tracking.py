"""tools.verdicts.tracking: level tracking by distance, from arrays and from a bus log."""

from __future__ import annotations

import math

import numpy as np
import pytest
from buslogs import drive, status, write_log

import dbc
from tools.logs.table import read_bus_log
from tools.verdicts.tracking import (
    LEVEL_UNKNOWN,
    bus_track,
    pool,
    settled_windows,
    steps_on_grid,
    track_bus_log,
    track_levels,
)

U = LEVEL_UNKNOWN


def test_shares_are_distance_weighted_and_unknown_counts_wrong():
    # 0-100 m unknown, 100-400 m right (C), 400-500 m wrong (B); true C all along
    t = track_levels([0, 100, 400], [U, 2, 1], [2, 2, 2], end_m=500)
    assert t.distance_m == 500
    assert t.correct_share == pytest.approx(0.6)
    assert t.unknown_share == pytest.approx(0.2)
    assert t.failsafe_share == 0.0
    assert t.changes == ()
    assert (t.switches, t.false_switches) == (1, 1)
    assert t.false_switches_per_km == pytest.approx(2.0)


def test_change_delay_is_the_distance_to_the_first_matching_confirmed_level():
    #          0    200   250   300   340   600
    d = [0, 200, 250, 300, 340, 600]
    est = [2, 2, 3, 3, 4, 4]  # C, then D (an intermediate level), E from 340 m
    true = [2, 2, 4, 4, 4, 2]  # C, E from 250 m, C again from 600 m
    t = track_levels(d, est, true, end_m=700)
    assert [(c.at_m, c.from_level, c.to_level) for c in t.changes] == [(250, 2, 4), (600, 4, 2)]
    assert t.changes[0].delay_m == pytest.approx(90.0)
    assert t.changes[0].stretch_m == pytest.approx(350.0)
    assert not t.changes[1].detected                   # still E at the end: never
    assert t.never == 1
    assert math.isinf(t.median_delay_m)               # two changes, one never: the median is never
    assert t.changes[1].as_dict()["delay_m"] == "never"
    # D on an E road is a false switch; D -> E is not; the ECU never switched back to C
    assert (t.switches, t.false_switches) == (2, 1)


def test_a_change_shown_before_the_next_one_only_counts_within_its_stretch():
    # the new level comes, but only after the road changed again: never for the first change
    t = track_levels([0, 100, 180, 200], [1, 1, 1, 3], [1, 3, 1, 1], end_m=300)
    assert [c.detected for c in t.changes] == [False, True]
    assert t.changes[1].delay_m == 0.0           # back on B: the ECU never left it


def test_median_counts_never_as_longest():
    t = track_levels([0, 10, 20, 30, 40, 50, 60], [0, 0, 1, 1, 0, 0, 0], [0, 1, 1, 0, 0, 1, 1], end_m=70)
    # changes at 10 (delay 10), 30 (delay 10), 50 (never)
    assert list(t.delays_m) == [10.0, 10.0, math.inf]
    assert t.median_delay_m == 10.0


def test_unknown_between_two_equal_levels_is_no_switch_and_failsafe_is_counted():
    t = track_levels([0, 100, 150, 300], [2, U, 2, 2], [2, 2, 2, 2], [False, True, True, False], end_m=400)
    assert t.switches == 0
    assert t.failsafe_share == pytest.approx(200 / 400)
    assert t.unknown_share == pytest.approx(50 / 400)


def test_samples_without_a_true_level_are_not_scored():
    t = track_levels([0, 100, 200], [2, 2, 2], [U, 2, 2], end_m=300)
    assert t.distance_m == 200
    assert t.correct_share == 1.0
    assert t.changes == ()


def test_pool_sums_distances_and_collects_changes():
    a = track_levels([0, 100], [1, 2], [1, 2], end_m=200)
    b = track_levels([0, 50], [3, 3], [3, 3], end_m=100)
    p = pool([a, b])
    assert (p.distance_m, p.runs, len(p.changes)) == (300, 2, 1)
    assert p.correct_share == 1.0


@pytest.mark.parametrize("bad", [
    dict(distance_m=[0, 2, 1], estimated_level=[0, 0, 0], true_level=[0, 0, 0]),
    dict(distance_m=[0, 1], estimated_level=[0], true_level=[0, 0]),
    dict(distance_m=[0, 1], estimated_level=[0, 0], true_level=[0, 0], end_m=0.5),
])
def test_bad_arrays_are_refused(bad):
    with pytest.raises(ValueError):
        track_levels(**bad)


def test_steps_on_grid_holds_values_and_fills_before():
    assert list(steps_on_grid([-1, 0, 5, 10, 11], [0, 10], [3, 4])) == [U, 3, 3, 4, 4]


# --------------------------------------------------------------------------- from a bus log
def test_a_bus_log_is_scored_from_the_status_against_the_truth_frames(tmp_path):
    # 10 m/s for 60 s: C for the first 300 m, then E; the ECU shows C until 350 m, then E
    rows = drive(lambda x: 2 if x < 300 else 4, lambda x: U if x < 50 else (2 if x < 350 else 4),
                 failsafe_by_x=lambda x: 400 <= x < 450)
    # a forged status with a bad CRC claiming E early is left out and counted
    rows.append((5.0005, dbc.MSG_ECU_STATUS, status(4), True))
    log = read_bus_log(write_log(tmp_path / "bus.log", rows))
    t = track_bus_log(log)
    assert t.distance_m == pytest.approx(599.0, abs=0.05)   # first to last truth frame
    assert [(c.from_level, c.to_level) for c in t.changes] == [(2, 4)]
    assert t.changes[0].delay_m == pytest.approx(50.0, abs=1.1)
    assert t.unknown_share == pytest.approx(50 / 599, abs=0.005)
    assert t.failsafe_share == pytest.approx(50 / 599, abs=0.005)
    assert t.correct_share == pytest.approx((599 - 50 - 50) / 599, abs=0.005)
    bt = bus_track(log)
    assert bt.skipped["ECU_Status"] == 1
    assert np.nanmax(bt.speed_mps) == pytest.approx(10.0)


def test_settled_windows_score_only_windows_on_one_level(tmp_path):
    # a new estimate every 10 m (the error changes), B then D from 200 m; the ECU shows D from 260 m
    rows = drive(lambda x: 1 if x < 200 else 3, lambda x: 1 if x < 260 else 3, duration_s=40.0)
    sw = settled_windows(read_bus_log(write_log(tmp_path / "bus.log", rows)), window_m=100.0)
    # estimates at 0, 10, ..., 390 m: windows ending before 100 m have no whole window, those
    # ending in [200, 300) straddle the change; the rest are settled
    assert sw.windows == 40
    assert sw.settled == 10 + 10                 # 100..190 m and 300..390 m
    assert sw.correct == 20                      # the ECU showed D from 260 m
    assert sw.accuracy == 1.0
