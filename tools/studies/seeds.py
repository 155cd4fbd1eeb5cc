"""Which seeds tune and which seeds score: one place, so a figure is never scored on the
seeds that set it (tests/unit/test_seeds.py checks that the sets are disjoint).

Three uses, three disjoint sets:

- **calibration** (the transfer tables ``ecu/data/transfer_tables_v1.json``, built by
  :func:`tools.calibration.build.build_tables`): numpy seeds ``base + 10000 b + 100 l + r``
  for band ``b``, level ``l`` and run ``r`` (the road), ``+ 7`` for the sensor noise, with
  ``base`` = :data:`CALIBRATION_BASE_SEED`; :func:`calibration_seeds` lists them.
- **tuning** (the classifier's confirmation margin and hops, any detector threshold,
  anything chosen by looking at a figure): the study root seeds
  :data:`TUNING_ROOT_SEEDS`; a study refuses to score on them (:func:`check_scoring_root`).
- **scoring** (every study and bench figure): any other root seed; the defaults are
  :data:`SCORING_ROOT_SEEDS`. Study roads and noise are drawn from
  :func:`tools.studies.sweep.case_seed` (SHA-256 of the root seed and the case's key, 63
  bits), so two root seeds give independent streams, and a study seed cannot collide with a
  calibration seed except by a 2^-50 accident (the test checks the actual values).
"""

from __future__ import annotations

#: Base seed of the transfer-table calibration (``cdc-sil calibrate --seed``; the shipped tables).
CALIBRATION_BASE_SEED = 20240143
#: Offset of the calibration's sensor-noise seed from its road seed.
CALIBRATION_NOISE_OFFSET = 7
#: Study root seeds used to tune classifier thresholds (never to score them).
TUNING_ROOT_SEEDS = (1001, 1002)
#: Root seeds the studies and benches score on by default (``--seed``): 0 is every study's
#: default; 2026 is the fresh seed the tracking figures were re-measured on.
SCORING_ROOT_SEEDS = (0, 2026)


def calibration_seeds(runs: int, n_bands: int, n_levels: int = 8,
                      base: int = CALIBRATION_BASE_SEED) -> frozenset[int]:
    """Every numpy seed a calibration with ``runs`` runs per (band, level) uses (roads and noise)."""
    road = {base + 10000 * b + 100 * lvl + r for b in range(n_bands) for lvl in range(n_levels) for r in range(runs)}
    return frozenset(road | {s + CALIBRATION_NOISE_OFFSET for s in road})


def check_scoring_root(root_seed: int, option: str = "--seed") -> None:
    """Raise :class:`tools.errors.UsageError` if ``root_seed`` is a tuning seed."""
    from tools.errors import UsageError

    if root_seed in TUNING_ROOT_SEEDS:
        raise UsageError(f"{option} {root_seed} is a tuning seed ({', '.join(map(str, TUNING_ROOT_SEEDS))}): "
                         "it cannot score what it tuned; pick another")
