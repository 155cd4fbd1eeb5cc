"""Table 4 reproduced within stated bands, and the Table 3 / Figure 8 computation."""

from __future__ import annotations

import numpy as np
import pytest

from tools.studies.comfort import (RECONSTRUCTION_TABLE3_CM, RECONSTRUCTION_TABLE4, pareto_mask, run_table3,
                                 run_table4)
from plant.params import NOMINAL
from plant.reference_control import CombinedController, HybridController, PassiveController
from plant.simulate import simulate_batch

#: Band around the reconstruction's means, docs/model.md#reference-figures (rms th'' P/H
#: 1.22/0.94, y3'' P/H 1.07/0.81,
#: [0.3, 1.6] A, class C, 50 km/h, 100 m, 5 seeds): +-15 % relative.
TABLE4_BAND_REL = 0.15
#: The hybrid's improvement over passive on the 5-seed means: between these fractions
#: (paper: 27 % on th'', 20 % on y3''; reconstruction: 23 % / 24 %).
IMPROVEMENT_BAND = (0.10, 0.40)
#: Table 3, class C, max deflection over beta 0/1 and 2 seeds: within the reconstruction's
#: 2.5-3.6 cm widened by this [cm] for the fewer seeds.
TABLE3_C_MARGIN_CM = 0.5


@pytest.fixture(scope="module")
def table4():
    return run_table4()


def test_table4_within_bands_of_physics_sheet(table4):
    means = table4.means()
    for name, ours, ref in zip(("th passive", "th hybrid", "y3 passive", "y3 hybrid"), means, RECONSTRUCTION_TABLE4):
        assert abs(ours - ref) <= TABLE4_BAND_REL * ref, (name, ours, ref)


def test_hybrid_beats_passive_on_every_seed(table4):
    assert np.all(table4.rms_th_hybrid_radps2 < table4.rms_th_passive_radps2)
    assert np.all(table4.rms_y3_hybrid_mps2 < table4.rms_y3_passive_mps2)
    th_p, th_h, y_p, y_h = table4.means()
    for imp in (1 - th_h / th_p, 1 - y_h / y_p):
        assert IMPROVEMENT_BAND[0] <= imp <= IMPROVEMENT_BAND[1], imp


def test_table3_class_c_deflection_and_figure8_data():
    res = run_table3(levels=(2,), betas=(0.0, 1.0), seeds=(1, 2))
    lo, hi = RECONSTRUCTION_TABLE3_CM["C"]
    d_cm = res.max_deflection_m * 100
    assert d_cm.shape == (1, 2, 2)
    assert lo - TABLE3_C_MARGIN_CM <= d_cm.min() and d_cm.max() <= hi + TABLE3_C_MARGIN_CM, d_cm
    # Skyhook (beta = 1) is the comfort end: lower Jacc than groundhook on the same roads.
    assert np.all(res.jacc[0, 1] < res.jacc[0, 0])
    assert np.all(res.lift_off_fraction == 0.0)


def test_combined_controller_equals_separate_batches():
    rng = np.random.default_rng(5)
    q = np.cumsum(rng.normal(0, 2e-4, size=(3, 801)), axis=1)
    ctrl = CombinedController([(PassiveController(0.7), [1]), (HybridController(np.array([0.2, 0.9])), [0, 2])])
    both = simulate_batch(NOMINAL, q, q[:, ::-1], ctrl)
    alone_p = simulate_batch(NOMINAL, q[1], q[1, ::-1], PassiveController(0.7))
    alone_h = simulate_batch(NOMINAL, q[[0, 2]], q[[0, 2], ::-1], HybridController(np.array([0.2, 0.9])))
    np.testing.assert_array_equal(both.states[1], alone_p.states[0])
    np.testing.assert_array_equal(both.states[[0, 2]], alone_h.states)


def test_pareto_mask():
    jh = np.array([1.0, 2.0, 3.0, 2.5])
    ja = np.array([3.0, 2.0, 1.0, 2.5])
    np.testing.assert_array_equal(pareto_mask(jh, ja), [True, True, True, False])
