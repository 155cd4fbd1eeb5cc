"""Seeds that tune never score: calibration, tuning and scoring seeds are disjoint."""

from __future__ import annotations

import argparse

import pytest

from ecu.classifier.config import band_plan, default_config
from tools.calibration.build import CalibrationSettings
from tools.errors import UsageError
from tools.studies import seeds, tracking
from tools.studies.sweep import case_seed


def _calibration_seeds() -> frozenset[int]:
    s = CalibrationSettings()
    n_bands = max(len(band_plan(default_config(x))) for x in ("axle", "body"))
    return seeds.calibration_seeds(s.runs, n_bands, base=s.seed)


def test_the_shipped_calibration_uses_the_registered_base_seed():
    assert CalibrationSettings().seed == seeds.CALIBRATION_BASE_SEED


def test_tuning_and_scoring_root_seeds_are_disjoint():
    assert set(seeds.TUNING_ROOT_SEEDS).isdisjoint(seeds.SCORING_ROOT_SEEDS)


def test_study_road_and_noise_seeds_never_meet_the_calibration_or_tuning_seeds():
    calib = _calibration_seeds()
    # every road seed is there (a noise seed, road + 7, may equal another run's road seed)
    assert len(calib) >= CalibrationSettings().runs * 8 * max(len(band_plan(default_config(x))) for x in ("axle", "body"))
    scoring, tuning = set(), set()
    for line in tracking.lines():
        for s in range(8):
            # the keys tools.studies.drives draws the road and each sensor's noise from
            for key in (("drive-road", "tracking", line.name, s), ("drive-noise", "tracking", line.name, s, "axle"),
                        ("drive-noise", "tracking", line.name, s, "body")):
                scoring |= {case_seed(*key, root_seed=r) for r in seeds.SCORING_ROOT_SEEDS}
                tuning |= {case_seed(*key, root_seed=r) for r in seeds.TUNING_ROOT_SEEDS}
    assert scoring.isdisjoint(calib)
    assert tuning.isdisjoint(calib)
    assert scoring.isdisjoint(tuning)


@pytest.mark.parametrize("root", seeds.TUNING_ROOT_SEEDS)
def test_the_tracking_study_refuses_to_score_on_a_tuning_seed(root):
    args = argparse.Namespace(seeds=1, seed=root, quick=True)
    with pytest.raises(UsageError, match="tuning seed"):
        tracking.check_args(args)


def test_the_tracking_study_scores_on_a_scoring_seed():
    tracking.check_args(argparse.Namespace(seeds=1, seed=seeds.SCORING_ROOT_SEEDS[-1], quick=True))
