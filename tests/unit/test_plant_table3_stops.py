"""Tables 3 and 4 with and without the bump and rebound stops.

Where no run reaches a stop (class C and D at 50 km/h with the default 9 cm of travel) the
stop force is exactly zero and the tables are identical to the bit with and without stops;
on E and F the stops take the load and bound the deflection. Every study names its vehicle.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from plant.params import NO_STOPS, NOMINAL
from tools.cli import main
from tools.studies.comfort import TABLE3_BETAS, run_table3, run_table4

#: the Table 3 seeds the paper's rows are compared on (cdc-sil study table3: 1..5)
SEEDS = (1, 2, 3, 4, 5)


@pytest.fixture(scope="module")
def table3_pair():
    kw = dict(levels=(2, 3, 4, 5), betas=TABLE3_BETAS, seeds=SEEDS)
    return run_table3(params=NOMINAL, **kw), run_table3(params=NO_STOPS, **kw)


def test_class_c_and_d_rows_identical_with_and_without_stops(table3_pair):
    stops, free = table3_pair
    for li in (0, 1):  # C, D
        assert np.all(stops.stop_fraction[li] == 0.0)
        np.testing.assert_array_equal(stops.max_deflection_m[li], free.max_deflection_m[li])
        np.testing.assert_array_equal(stops.jacc[li], free.jacc[li])
        np.testing.assert_array_equal(stops.jhand_m[li], free.jhand_m[li])
        np.testing.assert_array_equal(stops.lift_off_fraction[li], free.lift_off_fraction[li])
    # D comes closest: its deepest compression stays short of the 9 cm travel
    assert 0.06 < free.max_deflection_m[1].max() < NOMINAL.bump_travel_m


def test_class_e_and_f_rows_meet_the_stops(table3_pair):
    stops, free = table3_pair
    for li in (2, 3):  # E, F
        assert np.all(stops.stop_fraction[li] > 0.0) and np.all(free.stop_fraction[li] == 0.0)
        assert np.all(stops.max_deflection_m[li] < free.max_deflection_m[li])
    # F: the stop-free model deflects 30-40 cm (mean of the per-seed maxima); on the stops the
    # car takes ~20 cm (a 500 kN/m stop is a spring: class F at 50 km/h penetrates it ~10 cm)
    assert free.max_deflection_m[3].mean() > 0.3
    assert stops.max_deflection_m[3].mean() < 0.7 * free.max_deflection_m[3].mean()


def test_table4_identical_with_and_without_stops():
    a, b = run_table4(params=NOMINAL, seeds=(1, 2)), run_table4(params=NO_STOPS, seeds=(1, 2))
    assert a.means() == b.means() and not a.stop_fraction.any()


def test_studies_name_their_vehicle(tmp_path, capsys):
    assert main(["study", "table3", "--out", str(tmp_path), "--seeds", "1", "--length-m", "8",
                 "--vehicle", "no_stops"]) == 0
    out = capsys.readouterr().out
    assert "vehicle no_stops (no stops," in out and "on a stop |" in out
    rows = list(csv.DictReader((tmp_path / "table3.csv").open()))
    assert {r["vehicle_stops"] for r in rows} == {"no stops"}
    assert main(["study", "table4", "--out", str(tmp_path / "t4"), "--seeds", "1", "--length-m", "8"]) == 0
    assert "vehicle nominal (stops at 9 cm bump / 9 cm rebound," in capsys.readouterr().out
    rows = list(csv.DictReader((tmp_path / "t4" / "table4.csv").open()))
    assert rows[0]["vehicle_stops"] == "stops at 9 cm bump / 9 cm rebound"


def test_table3_does_not_score_rows_on_stops_against_the_stop_free_band(table3_pair):
    from tools.studies.table3 import markdown_table3

    stops, free = table3_pair
    rows = {line.split("|")[1].strip(): line for line in markdown_table3(stops).splitlines()[2:]}
    assert "not comparable (on stops)" in rows["E"] and "not comparable (on stops)" in rows["F"]
    assert "not comparable" not in rows["C"] and "not comparable" not in rows["D"]
    assert "not comparable" not in markdown_table3(free)
