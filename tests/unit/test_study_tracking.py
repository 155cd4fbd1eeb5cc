"""The tracking study: drives scored by distance as a bus log is, intervals over seeds, targets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.road import iso_gd_n0_m3
from tools.studies import tracking
from tools.studies.drives import (DriveCase, DriveSpec, classify_drive, confirmed_by_cycle, drive_tracking,
                                  simulate_drives)
from tools.verdicts.tracking import Tracking


def test_mean_ci_is_the_student_t_interval():
    m, h = tracking.mean_ci([0.8, 0.9, 1.0])
    assert m == pytest.approx(0.9)
    assert h == pytest.approx(4.302653 * 0.1 / math.sqrt(3), rel=1e-5)
    assert math.isnan(tracking.mean_ci([0.5])[1])
    assert math.isnan(tracking.mean_ci([])[0])


def _result(line, seed, correct_m, false_sw, settled):
    t = Tracking(distance_m=1000.0, correct_m=correct_m, unknown_m=0.0, failsafe_m=0.0, false_switches=false_sw)
    return tracking.SeedResult(line=line, seed=seed, tracking=t, settled=settled)


def test_targets_pool_the_stationary_lines_and_name_the_worst():
    stat = tracking.Line("stationary-C-50", "C", lambda s, r: None, stationary=True)
    rows = [tracking.summarise(stat, [_result("stationary-C-50", 0, 1000.0, 0, (20, 20)),
                                      _result("stationary-C-50", 1, 900.0, 2, (20, 18))])]
    res = {t.split(":")[0] + ":" + t.split(":")[1]: (m, ok) for t, m, ok in tracking.targets(rows)}
    (acc_m, acc_ok), = [v for k, v in res.items() if "settled" in k]
    (fs_m, fs_ok), = [v for k, v in res.items() if "false" in k]
    assert "95.0 % of 40" in acc_m and not acc_ok       # 38/40 < 97 %
    assert "1.00/km" in fs_m and not fs_ok              # mean of 0 and 2 per km


@pytest.mark.slow
def test_a_drive_is_scored_on_the_distance_its_confirmed_level_holds():
    spec = DriveSpec(segments=((220.0, iso_gd_n0_m3(2), 90.0), (120.0, iso_gd_n0_m3(4), 90.0)))
    sig, = simulate_drives([DriveCase(spec=spec, key=("test-tracking", 0))], root_seed=5)
    dec = classify_drive(sig)
    assert dec and any(d.valid for d in dec)
    tr = drive_tracking(sig, dec)
    est = confirmed_by_cycle(sig.x_m.size, dec)
    # the same share, cycle by cycle: each cycle holds its level up to the next cycle's position
    dx = np.diff(np.append(sig.x_m, sig.x_m[-1]))
    assert tr.correct_share == pytest.approx(float(dx[est == sig.true_level].sum() / dx.sum()), abs=1e-9)
    assert tr.distance_m == pytest.approx(sig.x_m[-1] - sig.x_m[0])
    assert [(c.from_level, c.to_level) for c in tr.changes] == [(2, 4)]
    assert tr.changes[0].at_m == pytest.approx(220.0, abs=0.1)
