"""Every input has a bound with a one-line error: nesting, road length, segment count, jobs.

Deeply nested TOML or JSON makes Python's parsers recurse until RecursionError; the loaders
say "nested too deeply" instead. A road longer than the plant can generate (it is generated
whole before the drive), a road of too many segments and more worker processes than CPUs are
refused before any work starts.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ecu.classifier.tables import load_transfer_tables
from ecu.config import load_ecu_config
from ecu.errors import CalibrationError, ConfigError
from plant.errors import ParameterError
from plant.params import load_vehicle_params
from plant.scenario import MAX_ROAD_LENGTH_M, MAX_ROAD_SEGMENTS, load_scenario, scenario_from_mapping

DEPTH = 100_000  # far past Python's recursion limit


def _nested_toml(path: Path) -> Path:
    path.write_text("a = " + "[" * DEPTH + "]" * DEPTH + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("load, error", [(load_scenario, ParameterError), (load_vehicle_params, ParameterError),
                                         (load_ecu_config, ConfigError)])
def test_nested_toml_is_one_line(load, error, tmp_path: Path) -> None:
    with pytest.raises(error, match="nested too deeply") as exc:
        load(_nested_toml(tmp_path / "deep.toml"))
    assert "\n" not in str(exc.value)


def test_nested_json_tables_are_one_line(tmp_path: Path) -> None:
    p = tmp_path / "deep.json"
    p.write_text("[" * DEPTH + "]" * DEPTH, encoding="utf-8")
    with pytest.raises(CalibrationError, match="nested too deeply"):
        load_transfer_tables(p)


def _scenario(road: list[dict]) -> dict:
    return {"seed": 1, "duration_s": 1.0, "speed": {"v_kmh": 36.0}, "road": road}


def test_a_road_longer_than_the_bound_is_refused_before_it_is_generated() -> None:
    with pytest.raises(ParameterError, match=r"road is 1e\+09 m long, more than the 50000 m accepted"):
        scenario_from_mapping(_scenario([{"level": "C", "length_m": 1e9}]))
    scenario_from_mapping(_scenario([{"level": "C", "length_m": MAX_ROAD_LENGTH_M}]))  # the bound itself is fine


def test_too_many_segments_are_refused() -> None:
    road = [{"level": "C", "length_m": 1.0}] * (MAX_ROAD_SEGMENTS + 1)
    with pytest.raises(ParameterError, match=f"road has {MAX_ROAD_SEGMENTS + 1} segments"):
        scenario_from_mapping(_scenario(road))
