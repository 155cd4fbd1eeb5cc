"""Scenario loader: validated dataclasses, errors that name the key, unknown keys rejected."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.errors import ParameterError
from plant.scenario import (Scenario, load_default_scenario, load_scenario, scenario_from_mapping,
                            vehicle_params_for)

BASE = {"road": [{"level": "C", "length_m": 200.0}], "speed": {"v_kmh": 72.0}}


def _with(**changes):
    d = {**BASE, **changes}
    return {k: v for k, v in d.items() if v is not None}


def test_minimal_scenario_derives_duration_from_road() -> None:
    sc = scenario_from_mapping(BASE)
    assert sc.speed_points == ((0.0, 20.0),)
    assert sc.duration_s == pytest.approx(10.0)
    assert sc.mode == "lockstep" and sc.seed == 0
    assert sc.road[0].level_index == 2


def test_default_scenario_is_valid_and_about_a_minute_or_more() -> None:
    sc = load_default_scenario()
    assert 45.0 <= sc.duration_s <= 100.0
    assert len({s.level for s in sc.road}) >= 4
    assert len({s.v_mps for s in sc.road}) >= 3
    # the road covers the whole run
    assert sc.distance_m_at(sc.duration_s) <= sc.road_length_m + 1e-9


def test_per_segment_speeds_ramp_inside_the_next_segment() -> None:
    sc = scenario_from_mapping({"road": [{"level": "B", "length_m": 100.0, "v_kmh": 36.0},
                                         {"level": "D", "length_m": 100.0, "v_mps": 5.0}],
                                "speed": {"ramp_mps2": 1.0}})
    # 10 s on the first segment, then 5 s of ramp (37.5 m), then 62.5 m at 5 m/s
    assert sc.speed_mps_at(5.0) == pytest.approx(10.0)
    assert sc.speed_mps_at(12.5) == pytest.approx(7.5)
    assert sc.distance_m_at(10.0) == pytest.approx(100.0)
    assert sc.distance_m_at(15.0) == pytest.approx(137.5)
    assert sc.duration_s == pytest.approx(27.5, abs=0.002)


def test_piecewise_profile_in_kmh_and_explicit_duration() -> None:
    sc = scenario_from_mapping(_with(speed={"profile_kmh": [[0, 36.0], [10, 72.0]]}, duration_s=5.0,
                                     road=[{"gd_n0_m3": 3e-4, "length_m": 500.0}]))
    assert sc.speed_points == ((0.0, 10.0), (10.0, 20.0))
    assert sc.distance_m_at(10.0) == pytest.approx(150.0)
    assert sc.road[0].level is None and sc.road[0].gd_n0_m3 == 3e-4


@pytest.mark.parametrize("data, needle", [
    (_with(colour="red"), "colour"),
    (_with(road=[{"level": "C", "length_m": 10.0, "lenght_m": 3}]), "road[0].lenght_m"),
    (_with(road=[{"level": "C", "length_m": -1.0}]), "road[0].length_m"),
    (_with(road=[{"level": "Q", "length_m": 10.0}]), "road[0].level"),
    (_with(road=[{"length_m": 10.0}]), "road[0]"),
    (_with(road=[{"level": "C", "gd_n0_m3": 1e-4, "length_m": 10.0}]), "exactly one"),
    (_with(road=[]), "road"),
    (_with(speed={"v_kmh": 50.0, "v_mps": 3.0}), "exactly one of v_kmh"),
    (_with(speed={}), "speed"),
    (_with(speed={"profile_mps": [[1.0, 3.0]]}), "speed.profile_mps[0].t_s"),
    (_with(speed={"profile_mps": [[0.0, 3.0], [0.0, 4.0]]}), "speed.profile_mps[1].t_s"),
    (_with(speed={"v_kmh": float("nan")}), "speed.v_kmh"),
    (_with(mode="fast"), "mode"),
    (_with(seed=-1), "seed"),
    (_with(seed=1.5), "seed"),
    (_with(duration_s=100.0), "duration_s"),
    (_with(sensors={"sigma_mps2": -0.1}), "sensors.sigma_mps2"),
    (_with(sensors={"body_com": {"sigma": 0.1}}), "sensors.body_com.sigma"),
    (_with(sensors={"front_axle": {"bias_mps2": "x"}}), "sensors.front_axle.bias_mps2"),
    (_with(uncertainty={"mass_pct": -100.0}), "uncertainty.mass_pct"),
    (_with(uncertainty={"tyre": 3}), "uncertainty.tyre"),
    (_with(controller={"i_min_a": 1.0, "i_max_a": 0.5}), "controller.i_max_a"),
    (_with(controller={"i_min_a": 1.0}), "controller"),
    (_with(plant={"valve_tau_s": -1.0}), "plant.valve_tau_s"),
    (_with(vehicle_params=3), "vehicle_params"),
])
def test_bad_input_names_the_key(data, needle: str) -> None:
    with pytest.raises(ParameterError) as exc:
        scenario_from_mapping(data, source="x.toml")
    msg = str(exc.value)
    assert msg.startswith("x.toml: ")
    assert needle in msg
    assert "\n" not in msg


def test_load_scenario_file_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("road = [\n")
    with pytest.raises(ParameterError, match="invalid TOML"):
        load_scenario(bad)
    with pytest.raises(OSError):
        load_scenario(tmp_path / "missing.toml")


def test_vehicle_params_file_relative_to_scenario_and_uncertainty(tmp_path: Path) -> None:
    (tmp_path / "car.toml").write_text("m3_kg = 700.0\n")
    (tmp_path / "s.toml").write_text(
        'vehicle_params = "car.toml"\n[[road]]\nlevel = "A"\nlength_m = 50.0\n[speed]\nv_mps = 10.0\n'
        "[uncertainty]\nmass_pct = 10.0\ntyre_pct = -20.0\n[controller]\ni_min_a = 0.0\ni_max_a = 2.0\n")
    sc = load_scenario(tmp_path / "s.toml")
    p = vehicle_params_for(sc)
    assert p.m3_kg == pytest.approx(770.0)
    assert p.kt_npm == pytest.approx(0.8 * 190_000.0)
    assert (p.damper.i_min_a, p.damper.i_max_a) == (0.0, 2.0)


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(st.sampled_from(["name", "seed", "mode", "duration_s", "road", "speed", "sensors",
                                        "uncertainty", "controller", "plant", "junk"]),
                       st.one_of(st.none(), st.integers(-5, 5), st.floats(allow_nan=True), st.text(max_size=3),
                                 st.lists(st.dictionaries(st.sampled_from(["level", "length_m", "v_kmh",
                                                                           "gd_n0_m3"]),
                                                          st.one_of(st.floats(), st.text(max_size=2),
                                                                    st.integers(-3, 300)), max_size=3),
                                          max_size=3),
                                 st.dictionaries(st.text(max_size=4), st.floats(), max_size=2)),
                       max_size=6))
def test_fuzzed_mappings_either_load_or_raise_parameter_error(data) -> None:
    data = {k: v for k, v in data.items() if v is not None}
    try:
        sc = scenario_from_mapping(data)
    except ParameterError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert isinstance(sc, Scenario) and math.isfinite(sc.duration_s)


@pytest.mark.parametrize("value", [-1, 1e10, "2026-01-01", True, float("nan"), 1.0000001])
def test_log_epoch_must_be_a_calendar_second_count(value) -> None:
    with pytest.raises(ParameterError, match="log_epoch_s"):
        scenario_from_mapping(_with(log_epoch_s=value))


def test_log_epoch_defaults_to_2026_and_is_kept() -> None:
    import datetime

    from plant.scenario import DEFAULT_LOG_EPOCH_S

    assert scenario_from_mapping(BASE).log_epoch_s == DEFAULT_LOG_EPOCH_S
    assert datetime.datetime.fromtimestamp(DEFAULT_LOG_EPOCH_S, datetime.timezone.utc).isoformat() \
        == "2026-01-01T00:00:00+00:00"
    assert scenario_from_mapping(_with(log_epoch_s=1_700_000_000.25)).log_epoch_s == 1_700_000_000.25
