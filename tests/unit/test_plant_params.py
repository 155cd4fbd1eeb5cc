"""Parameters: Table 1 values, validation naming the field, TOML variants and their errors."""

from __future__ import annotations

import dataclasses
import math

import pytest

from plant.errors import ParameterError
from plant.params import (NO_STOPS, NOMINAL, DamperParams, VehicleParams, builtin_variant_names,
                          load_builtin_variant, load_vehicle_params, vehicle_params_from_mapping)


def test_nominal_is_paper_table_1():
    p = NOMINAL
    assert (p.m3_kg, p.m1_kg, p.m2_kg, p.l1_m, p.l2_m, p.i3_kgm2) == (650.0, 42.0, 42.0, 1.44, 0.96, 750.0)
    assert (p.kt_npm, p.ks_npm, p.delta_1pm2) == (190_000.0, 16_000.0, 0.1)
    assert (p.damper.i_min_a, p.damper.i_max_a) == (0.3, 1.6)
    assert p.m31_kg == pytest.approx(260.0) and p.m32_kg == pytest.approx(390.0)
    # docs/model.md#tyre-and-lift-off: static tyre compression 1.56 cm front, 2.23 cm rear.
    assert p.static_tyre_load_front_n / p.kt_npm == pytest.approx(0.0156, abs=5e-5)
    assert p.static_tyre_load_rear_n / p.kt_npm == pytest.approx(0.0223, abs=5e-5)


def test_shipped_variants_load_and_differ_as_named():
    assert {"nominal", "no_stops", "wide_current", "unilateral_tyre"} <= set(builtin_variant_names())
    assert load_builtin_variant("nominal") == NOMINAL
    wide = load_builtin_variant("wide_current")
    assert (wide.damper.i_min_a, wide.damper.i_max_a) == (0.0, 2.0)
    assert dataclasses.replace(wide, damper=NOMINAL.damper) == NOMINAL
    uni = load_builtin_variant("unilateral_tyre")
    assert uni.unilateral_tyre and dataclasses.replace(uni, unilateral_tyre=False) == NOMINAL


def test_default_stops_and_the_stop_free_variant():
    # 9 cm of free travel each way, a stiff stop (30x the spring) with a 2 cm smooth onset
    assert (NOMINAL.bump_travel_m, NOMINAL.rebound_travel_m) == (0.09, 0.09)
    assert NOMINAL.stop_stiffness_npm == 500_000.0 and NOMINAL.stop_onset_m == 0.02
    assert NOMINAL.has_stops and NOMINAL.describe_stops() == "stops at 9 cm bump / 9 cm rebound"
    free = load_builtin_variant("no_stops")
    assert free == NO_STOPS == NOMINAL.without_stops()
    assert math.isinf(free.bump_travel_m) and math.isinf(free.rebound_travel_m)
    assert not free.has_stops and free.describe_stops() == "no stops"
    assert dataclasses.replace(free, bump_travel_m=0.09, rebound_travel_m=0.09) == NOMINAL
    one = dataclasses.replace(NOMINAL, rebound_travel_m=math.inf)
    assert one.has_stops and one.describe_stops() == "stops at 9 cm bump / none rebound"


@pytest.mark.parametrize("field", ["bump_travel_m", "rebound_travel_m"])
@pytest.mark.parametrize("bad", [math.nan, -math.inf, -0.01, 0.0, "0.09", True, None])
def test_travel_validation_names_the_field(field, bad):
    with pytest.raises(ParameterError, match=f"{field} must be > 0 m \\(inf for no stop\\)"):
        VehicleParams(**{field: bad})


@pytest.mark.parametrize("field", ["stop_stiffness_npm", "stop_onset_m"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0, 0.0, "1", True])
def test_stop_rate_and_onset_validation_names_the_field(field, bad):
    with pytest.raises(ParameterError, match=field):
        VehicleParams(**{field: bad})


def test_toml_travel_inf_is_no_stop(tmp_path):
    p = load_vehicle_params(_write(tmp_path, "bump_travel_m = inf\nrebound_travel_m = 0.1\n"))
    assert math.isinf(p.bump_travel_m) and p.rebound_travel_m == 0.1 and p.has_stops
    with pytest.raises(ParameterError, match="rebound_travel_m") as info:
        load_vehicle_params(_write(tmp_path, "rebound_travel_m = -inf\n"))
    assert "v.toml" in str(info.value)


@pytest.mark.parametrize("field", ["m3_kg", "m1_kg", "m2_kg", "l1_m", "l2_m", "i3_kgm2", "kt_npm", "ks_npm", "g_mps2"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0, 0.0, "650", True, None])
def test_vehicle_validation_names_the_field(field, bad):
    with pytest.raises(ParameterError, match=field):
        VehicleParams(**{field: bad})


@pytest.mark.parametrize("field", ["b0p", "v0p_mps", "b0m", "v0m_mps"])
def test_damper_shape_factors_must_be_positive(field):
    with pytest.raises(ParameterError, match=field):
        DamperParams(**{field: 0.0})
    with pytest.raises(ParameterError, match=field):
        DamperParams(**{field: math.nan})


def test_current_range_checks():
    assert DamperParams(i_min_a=0.0, i_max_a=2.0).i_max_a == 2.0
    with pytest.raises(ParameterError, match="i_max_a"):
        DamperParams(i_min_a=1.0, i_max_a=1.0)
    with pytest.raises(ParameterError, match="i_min_a"):
        DamperParams(i_min_a=-0.1)
    with pytest.raises(ParameterError, match="i_max_a"):
        DamperParams(i_max_a=2.6)  # beyond the CAN range
    # 2.5 A is inside the CAN range but the compression force changes sign at 2.498 A.
    with pytest.raises(ParameterError, match="i_max_a must keep the damper passive"):
        DamperParams(i_max_a=2.5)


def test_delta_and_flags():
    with pytest.raises(ParameterError, match="delta_1pm2"):
        VehicleParams(delta_1pm2=-0.1)
    with pytest.raises(ParameterError, match="unilateral_tyre"):
        VehicleParams(unilateral_tyre=1)
    with pytest.raises(ParameterError, match="damper"):
        VehicleParams(damper={"i_max_a": 2.0})


def test_params_are_frozen_and_keyword_only():
    with pytest.raises(dataclasses.FrozenInstanceError):
        NOMINAL.m3_kg = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        VehicleParams(650.0)  # type: ignore[misc]


def test_scaled_changes_body_and_tyre_only():
    s = NOMINAL.scaled(body_mass_factor=1.15, tyre_stiffness_factor=0.8)
    assert s.m3_kg == pytest.approx(650 * 1.15) and s.i3_kgm2 == pytest.approx(750 * 1.15)
    assert s.kt_npm == pytest.approx(190_000 * 0.8)
    assert dataclasses.replace(s, m3_kg=650.0, i3_kgm2=750.0, kt_npm=190_000.0) == NOMINAL
    with pytest.raises(ParameterError, match="tyre_stiffness_factor"):
        NOMINAL.scaled(tyre_stiffness_factor=0.0)


def _write(tmp_path, text):
    p = tmp_path / "v.toml"
    p.write_text(text)
    return p


def test_toml_partial_file_keeps_nominal(tmp_path):
    p = load_vehicle_params(_write(tmp_path, "m3_kg = 700\n[damper]\ni_max_a = 1.8\n"))
    assert p.m3_kg == 700.0 and isinstance(p.m3_kg, float) and p.damper.i_max_a == 1.8
    assert p.ks_npm == NOMINAL.ks_npm


@pytest.mark.parametrize("text, names", [
    ("m4_kg = 1.0\n", "m4_kg"),
    ("[damper]\ni_mx_a = 1.0\n", "damper.i_mx_a"),
    ("[dampers]\ni_max_a = 1.0\n", "dampers"),
])
def test_toml_unknown_key_rejected(tmp_path, text, names):
    with pytest.raises(ParameterError, match=f"unknown key.*{names}"):
        load_vehicle_params(_write(tmp_path, text))


@pytest.mark.parametrize("text, field", [
    ('m3_kg = "heavy"\n', "m3_kg"),
    ("m3_kg = nan\n", "m3_kg"),
    ("kt_npm = inf\n", "kt_npm"),
    ("l1_m = -1.0\n", "l1_m"),
    ("unilateral_tyre = 1\n", "unilateral_tyre"),
    ("damper = 3\n", "damper"),
    ("[damper]\ni_max_a = true\n", "i_max_a"),
    ("[damper]\ni_min_a = 2.0\n", "i_max_a"),
])
def test_toml_bad_values_name_the_key_and_the_file(tmp_path, text, field):
    path = _write(tmp_path, text)
    with pytest.raises(ParameterError, match=field) as info:
        load_vehicle_params(path)
    assert str(path) in str(info.value)


def test_toml_syntax_error_is_a_parameter_error(tmp_path):
    with pytest.raises(ParameterError, match="invalid TOML"):
        load_vehicle_params(_write(tmp_path, "m3_kg = = 1\n"))


def test_mapping_loader_rejects_non_tables():
    with pytest.raises(ParameterError, match="must be a table"):
        vehicle_params_from_mapping([1, 2])  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="unknown vehicle variant"):
        load_builtin_variant("no_such_car")
