"""EcuConfig validation and its TOML loader."""

from __future__ import annotations

import dataclasses

import pytest

from ecu.config import EcuConfig, ecu_config_from_mapping, load_ecu_config
from ecu.errors import ConfigError


def test_defaults_are_the_documented_ones() -> None:
    c = EcuConfig()
    assert c.cycle_ns == 2_000_000 and c.cycle_s == pytest.approx(0.002)
    assert c.beta_by_level == (1.0, 1.0, 1.0, 0.6, 0.6, 0.3, 0.3, 0.3)
    assert (c.current_min_ma, c.current_max_ma, c.failsafe_current_ma) == (300, 1600, 800)
    assert c.classifier_sensor == "fused" and c.sensor_code == 2   # SensorUsed 2 (ecu.classifier.fused)


@pytest.mark.parametrize("field,value", [
    ("cycle_ns", 0), ("velocity_corner_hz", float("nan")), ("velocity_corner_hz", 5.0),
    ("beta_unknown", 1.5), ("current_min_ma", 1700), ("current_max_ma", 2600),
    ("failsafe_current_ma", 200), ("slew_ma_per_cycle", 0), ("c_sky_nspm", -1),
    ("c_sky_nspm", 3000.5), ("damper_v0p_mps", 0.0), ("classifier_sensor", "wheel"),
    ("hold_beta_on_unknown", 1), ("max_counter_jump", 0), ("sensor_timeout_ns", 1000),
    ("current_max_ma", 2500),  # 2.5 A makes the rebound force negative: not passive
])
def test_bad_values_raise_naming_the_field(field: str, value) -> None:
    with pytest.raises(ConfigError, match=field):
        dataclasses.replace(EcuConfig(), **{field: value})


def test_beta_table_is_checked_per_entry() -> None:
    with pytest.raises(ConfigError, match=r"beta_by_level\[5\]"):
        EcuConfig(beta_by_level=(1, 1, 1, 0.6, 0.6, -0.3, 0.3, 0.3))
    with pytest.raises(ConfigError, match="beta_by_level"):
        EcuConfig(beta_by_level=(1.0, 1.0))


def test_mapping_rejects_unknown_keys_naming_them() -> None:
    with pytest.raises(ConfigError, match="bogus_key.*typo_hz|typo_hz.*bogus_key"):
        ecu_config_from_mapping({"bogus_key": 1, "typo_hz": 2, "cycle_ns": 2_000_000})


def test_toml_round_trip(tmp_path) -> None:
    p = tmp_path / "ecu.toml"
    p.write_text('beta_by_level = [1.0, 1.0, 0.8, 0.6, 0.5, 0.3, 0.2, 0.1]\n'
                 'current_min_ma = 0\ncurrent_max_ma = 2000\nvelocity_corner_hz = 0.15\n'
                 'classifier_sensor = "body"\n')
    c = load_ecu_config(p)
    assert c.beta_by_level[2] == 0.8 and c.current_max_ma == 2000 and c.velocity_corner_hz == 0.15
    assert c.sensor_code == 1 and c.cycle_ns == EcuConfig().cycle_ns


def test_toml_errors_name_file_and_key(tmp_path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("slew_ma_per_cycle = 0\n")
    with pytest.raises(ConfigError, match=r"bad\.toml.*slew_ma_per_cycle"):
        load_ecu_config(p)
    p.write_text("this is = = not toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_ecu_config(p)
    p.write_text("unknown_thing = 3\n")
    with pytest.raises(ConfigError, match="unknown_thing"):
        load_ecu_config(p)


@pytest.mark.parametrize("kw,field", [
    ({"current_max_ma": 5000}, "current_max_ma"),           # beyond the CAN field
    ({"current_max_ma": 0, "current_min_ma": 0}, "current_max_ma"),
    ({"current_min_ma": 1700}, "current_min_ma"),           # above the maximum
    ({"current_min_ma": -1}, "current_min_ma"),
])
def test_current_range_errors_name_the_offending_field(kw: dict, field: str) -> None:
    # the message must start with the field at fault, not merely mention it
    with pytest.raises(ConfigError, match=rf"^{field} "):
        dataclasses.replace(EcuConfig(), **kw)
