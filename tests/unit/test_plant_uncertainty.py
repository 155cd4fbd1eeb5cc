"""The paper's robustness grid: 18 cases per sensor in Table 5's order, scaled parameters."""

from __future__ import annotations

import pytest

from plant.errors import ParameterError
from plant.params import NOMINAL
from plant.uncertainty import paper_grid, scaled_params


def test_grid_has_18_cases_per_sensor_in_table_order():
    axle = list(paper_grid(sensors=("axle",)))
    assert [c.number for c in axle] == list(range(1, 19))
    first, last = axle[0], axle[-1]
    assert (first.body_mass_pct, first.tyre_stiffness_pct, first.noise_sigma_mps2) == (30.0, 40.0, 0.05)
    assert (axle[1].noise_sigma_mps2, axle[2].tyre_stiffness_pct) == (0.2, 20.0)
    assert (last.body_mass_pct, last.tyre_stiffness_pct, last.noise_sigma_mps2) == (0.0, 0.0, 0.2)
    assert axle[16].params == NOMINAL  # case 17: the nominal vehicle, sigma 0.05
    both = list(paper_grid())
    assert len(both) == 36 and {c.sensor for c in both} == {"axle", "body"}


def test_grid_scales_mass_inertia_and_tyre():
    c = list(paper_grid(sensors=("body",), tyre_sign=-1))[2]  # +30 %, -20 %
    assert c.params.m3_kg == pytest.approx(650 * 1.3) and c.params.i3_kgm2 == pytest.approx(750 * 1.3)
    assert c.params.kt_npm == pytest.approx(190_000 * 0.8) and c.tyre_stiffness_pct == -20.0
    assert c.params.m1_kg == NOMINAL.m1_kg and "body #3" in c.label


def test_bad_grid_arguments():
    with pytest.raises(ParameterError, match="tyre_sign"):
        list(paper_grid(tyre_sign=0))
    with pytest.raises(ParameterError, match="sensors"):
        list(paper_grid(sensors=("roof",)))
    with pytest.raises(ParameterError, match="tyre_stiffness_pct"):
        scaled_params(0.0, -100.0)
