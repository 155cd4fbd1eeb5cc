"""Fixtures shared by the classifier's unit tests."""

from __future__ import annotations

import pytest

from ecu.classifier.calib import assemble_tables, estimate_log10_h
from ecu.classifier.config import ClassifierConfig, band_plan
from ecu.classifier.synthetic import synthetic_run

#: Class C road (Gd(n0) [m^3]) the synthetic vehicle is calibrated on.
SYNTH_GD_C_M3 = 256e-6


@pytest.fixture(scope="session")
def synth_tables():
    """Axle tables of the synthetic linear vehicle (one H for every level), 4 runs per band,
    for the default :class:`ClassifierConfig`."""
    cfg = ClassifierConfig()
    h = {}
    for b in band_plan(cfg):
        runs = [synthetic_run(SYNTH_GD_C_M3, b.centre_mps, 60, seed=1000 + 10 * b.index + i) for i in range(4)]
        lh, _ = estimate_log10_h(runs, cfg, b)
        for lvl in range(8):
            h[("axle", b.index, lvl)] = lh
    return assemble_tables({"axle": cfg}, h, {"synthetic": True}, {"runs": 4})
