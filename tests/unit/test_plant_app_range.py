"""The SIL plant's account of its valid range: time on the stops, largest deflection, lift-off."""

from __future__ import annotations

import json

import numpy as np
import pytest

from plant.app import PlantApp
from plant.params import NO_STOPS, NOMINAL
from plant.scenario import scenario_from_mapping

CYCLE_S = 0.002


def _run(level: str, v_kmh: float, params, length_m: float = 60.0) -> PlantApp:
    """A passive (0.95 A) run without frames: the plant alone."""
    sc = scenario_from_mapping({"seed": 4, "road": [{"level": level, "length_m": length_m, "v_kmh": v_kmh}]})
    app = PlantApp(sc, params, fixed_current_a=0.95, emit_frames=False)
    while not app.done:
        app.begin_cycle()
        app.integrate()
        app.end_cycle(())
    return app


@pytest.fixture(scope="module")
def rough():
    return _run("F", 40.0, NOMINAL), _run("F", 40.0, NO_STOPS)


def test_results_report_the_stops_deflection_and_lift_off_from_the_states(rough):
    app, _ = rough
    mr = app.results()["model_range"]
    tr = app.trace()
    d = np.stack([tr["d1_m"], tr["d2_m"]]).astype(float)
    # the figures are the cycles' own samples (the float32 trace agrees to its precision)
    assert mr["max_compression_m"] == pytest.approx(-d.min(), rel=1e-6)
    assert mr["max_extension_m"] == pytest.approx(d.max(), rel=1e-6)
    assert mr["max_deflection_m"] == max(mr["max_compression_m"], mr["max_extension_m"])
    on_bump = (d < -NOMINAL.bump_travel_m).any(axis=0)
    on_rebound = (d > NOMINAL.rebound_travel_m).any(axis=0)
    assert abs(mr["time_at_stops_s"] - np.sum(on_bump | on_rebound) * CYCLE_S) <= 2 * CYCLE_S
    assert abs(mr["time_at_bump_stop_s"] - np.sum(on_bump) * CYCLE_S) <= 2 * CYCLE_S
    assert abs(mr["time_at_rebound_stop_s"] - np.sum(on_rebound) * CYCLE_S) <= 2 * CYCLE_S
    assert mr["time_at_stops_s"] > 0.2 and mr["time_at_bump_stop_s"] > 0 and mr["time_at_rebound_stop_s"] > 0
    assert mr["time_at_stops_share"] == pytest.approx(mr["time_at_stops_s"] / (app.n_cycles * CYCLE_S))
    assert mr["lift_off_cycles"] == app.results()["lift_off_cycles"] > 0
    assert mr["lift_off_share"] == pytest.approx(mr["lift_off_cycles"] / app.n_cycles)
    assert mr["vehicle_stops"] == "stops at 9 cm bump / 9 cm rebound" and mr["bump_travel_m"] == 0.09
    json.dumps(mr, allow_nan=False)  # plain JSON


def test_without_stops_no_time_at_stops_and_a_deeper_deflection(rough):
    with_stops, free = (a.results()["model_range"] for a in rough)
    assert free["time_at_stops_s"] == 0.0 and free["vehicle_stops"] == "no stops"
    assert free["bump_travel_m"] is None and free["rebound_travel_m"] is None
    assert free["max_deflection_m"] > with_stops["max_deflection_m"] > NOMINAL.bump_travel_m
    json.dumps(free, allow_nan=False)  # an infinite travel is null, not Infinity


def test_smooth_road_stays_in_range():
    mr = _run("B", 70.0, NOMINAL).results()["model_range"]
    assert mr["time_at_stops_s"] == 0.0 and mr["lift_off_cycles"] == 0
    assert 0.0 < mr["max_deflection_m"] < 0.03


def test_reset_clears_the_figures(rough):
    app = _run("F", 40.0, NOMINAL, length_m=20.0)
    assert app.results()["model_range"]["time_at_stops_s"] > 0
    app.reset()
    mr = app.results()["model_range"]
    assert mr["cycles"] == 0 and mr["time_at_stops_s"] == 0.0 and mr["max_deflection_m"] == 0.0
