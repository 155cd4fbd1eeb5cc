"""Scenarios from mappings shaped like the TOML file and from TOML files (the layout is in
:mod:`plant.scenario`); the built-in default scenario."""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from dbc.validate import non_negative, positive, reject_unknown, table
from plant.errors import ParameterError
from plant.scenario.definition import MAX_ROAD_SEGMENTS, Scenario
from plant.scenario.parts import (SENSOR_CHANNELS, ChannelNoise, CurrentRange, PlantSettings, RoadSegmentSpec,
                                  SensorNoiseSpec, UncertaintySpec)
from plant.scenario.speed import check_points, segment_speed_points
from plant.speed_profile import PiecewiseLinearSpeed

KMH_PER_MPS = 3.6

_TOP_KEYS = ("name", "seed", "mode", "duration_s", "vehicle_params", "road", "speed", "sensors",
             "uncertainty", "controller", "plant", "log_epoch_s")
_SEGMENT_KEYS = ("level", "gd_n0_m3", "length_m", "v_kmh", "v_mps")
_SPEED_KEYS = ("v_kmh", "v_mps", "profile_kmh", "profile_mps", "ramp_mps2")
_NOISE_KEYS = ("sigma_mps2", "bias_mps2")
_DEFAULT_RAMP_MPS2 = 1.5


def _speed_value(key: str, tab: Mapping[str, Any]) -> float | None:
    if "v_kmh" in tab and "v_mps" in tab:
        raise ParameterError(f"{key}: give v_kmh or v_mps, not both")
    if "v_kmh" in tab:
        return non_negative(f"{key}.v_kmh", tab["v_kmh"], ParameterError) / KMH_PER_MPS
    if "v_mps" in tab:
        return non_negative(f"{key}.v_mps", tab["v_mps"], ParameterError)
    return None


def _parse_segment(i: int, tab: Any) -> RoadSegmentSpec:
    key = f"road[{i}]"
    tab = table(key, tab, ParameterError)
    reject_unknown(key, tab, _SEGMENT_KEYS, ParameterError)
    if "length_m" not in tab:
        raise ParameterError(f"{key}.length_m is missing")
    level = tab.get("level")
    if isinstance(level, str):
        level = level.strip().upper()
    v_mps = _speed_value(key, tab)
    try:
        return RoadSegmentSpec(length_m=tab["length_m"], level=level, gd_n0_m3=tab.get("gd_n0_m3"),
                               v_mps=v_mps)
    except ParameterError as exc:
        msg = str(exc)
        sep = "." if msg.split(" ", 1)[0] in _SEGMENT_KEYS else ": "
        raise ParameterError(f"{key}{sep}{msg}") from None


def _parse_speed(tab: Mapping[str, Any], road: tuple[RoadSegmentSpec, ...]) -> tuple[tuple[float, float], ...]:
    reject_unknown("speed", tab, _SPEED_KEYS, ParameterError)
    per_segment = [s.v_mps is not None for s in road]
    forms = [k for k in ("v_kmh", "v_mps", "profile_kmh", "profile_mps") if k in tab]
    if any(per_segment):
        if forms:
            raise ParameterError(f"speed.{forms[0]} conflicts with per-segment speeds in [[road]]: use one")
        ramp = positive("speed.ramp_mps2", tab.get("ramp_mps2", _DEFAULT_RAMP_MPS2), ParameterError)
        return segment_speed_points(road, ramp)
    if "ramp_mps2" in tab:
        raise ParameterError("speed.ramp_mps2 only applies to per-segment speeds in [[road]]")
    if len(forms) != 1:
        raise ParameterError("speed: give exactly one of v_kmh, v_mps, profile_kmh, profile_mps "
                             f"(or per-segment speeds), got {forms or 'none'}")
    form = forms[0]
    if form in ("v_kmh", "v_mps"):
        v = _speed_value("speed", tab)
        return ((0.0, v),)
    raw = tab[form]
    if not isinstance(raw, (list, tuple)):
        raise ParameterError(f"speed.{form} must be a list of [t_s, v] pairs, got {raw!r}")
    pts = check_points(f"speed.{form}", raw)
    if form == "profile_kmh":
        pts = tuple((t, v / KMH_PER_MPS) for t, v in pts)
    return pts


def _parse_sensors(tab: Mapping[str, Any]) -> SensorNoiseSpec:
    reject_unknown("sensors", tab, _NOISE_KEYS + SENSOR_CHANNELS, ParameterError)
    try:
        base = ChannelNoise(**{k: tab[k] for k in _NOISE_KEYS if k in tab})
    except ParameterError as exc:
        raise ParameterError(f"sensors.{exc}") from None
    chans = {}
    for ch in SENSOR_CHANNELS:
        if ch not in tab:
            chans[ch] = base
            continue
        sub = table(f"sensors.{ch}", tab[ch], ParameterError)
        reject_unknown(f"sensors.{ch}", sub, _NOISE_KEYS, ParameterError)
        kw = {"sigma_mps2": base.sigma_mps2, "bias_mps2": base.bias_mps2, **sub}
        try:
            chans[ch] = ChannelNoise(**kw)
        except ParameterError as exc:
            raise ParameterError(f"sensors.{ch}.{exc}") from None
    return SensorNoiseSpec(**chans)


def _parse_section(key: str, tab: Any, cls: type, known: tuple[str, ...]) -> Any:
    tab = table(key, tab, ParameterError)
    reject_unknown(key, tab, known, ParameterError)
    try:
        return cls(**tab)
    except ParameterError as exc:
        raise ParameterError(f"{key}.{exc}") from None
    except TypeError as exc:  # a required field left out
        raise ParameterError(f"{key}: {exc}") from None


def scenario_from_mapping(data: Mapping[str, Any], *, base_dir: str | Path | None = None,
                          source: str = "scenario") -> Scenario:
    """Build a validated :class:`Scenario` from a mapping shaped like the TOML file (pure).

    Parameters
    ----------
    data : Mapping
        The parsed TOML document.
    base_dir : path, optional
        Directory that a relative ``vehicle_params`` path is resolved against.
    source : str
        Name used in error messages (the file path).

    Raises
    ------
    ParameterError
        Unknown keys, missing or malformed values; the message names the key and the source.
    """
    try:
        return _from_mapping(data, base_dir)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


def _from_mapping(data: Mapping[str, Any], base_dir: str | Path | None) -> Scenario:
    data = table("scenario", data, ParameterError)
    reject_unknown("", data, _TOP_KEYS, ParameterError)
    if "road" not in data:
        raise ParameterError("road is missing: give at least one [[road]] segment")
    raw_road = data["road"]
    if not isinstance(raw_road, list) or not raw_road:
        raise ParameterError("road must be a non-empty array of tables ([[road]])")
    if len(raw_road) > MAX_ROAD_SEGMENTS:  # before parsing each one
        raise ParameterError(f"road has {len(raw_road)} segments, more than the {MAX_ROAD_SEGMENTS} accepted")
    road = tuple(_parse_segment(i, s) for i, s in enumerate(raw_road))
    speed_tab = table("speed", data.get("speed", {}), ParameterError)
    points = _parse_speed(speed_tab, road)
    points = check_points("speed", points)
    if "duration_s" in data:
        duration = positive("duration_s", data["duration_s"], ParameterError)
    else:
        total = math.fsum(s.length_m for s in road)
        try:
            t_end = float(PiecewiseLinearSpeed(points=points).time_at_position_s(total))
        except ParameterError:  # the speed drops to 0 before the end
            raise ParameterError("duration_s is missing and the speed profile never reaches the end "
                                 f"of the {total:.1f} m road: give duration_s") from None
        # a whole number of 2 ms control cycles, never past the road's end
        duration = math.floor(t_end * 500.0) / 500.0
    kw: dict[str, Any] = {"road": road, "speed_points": points, "duration_s": duration}
    for k in ("name", "seed", "mode", "log_epoch_s"):
        if k in data:
            kw[k] = data[k]
    if "sensors" in data:
        kw["sensors"] = _parse_sensors(table("sensors", data["sensors"], ParameterError))
    if "uncertainty" in data:
        kw["uncertainty"] = _parse_section("uncertainty", data["uncertainty"], UncertaintySpec,
                                           ("mass_pct", "tyre_pct"))
    if "controller" in data:
        kw["current_range"] = _parse_section("controller", data["controller"], CurrentRange,
                                             ("i_min_a", "i_max_a"))
    if "plant" in data:
        kw["plant"] = _parse_section("plant", data["plant"], PlantSettings,
                                     ("valve_tau_s", "default_current_a", "command_timeout_s"))
    if "vehicle_params" in data:
        vp = data["vehicle_params"]
        if not isinstance(vp, str) or not vp:
            raise ParameterError(f"vehicle_params must be a file path string, got {vp!r}")
        p = Path(vp)
        if not p.is_absolute() and base_dir is not None:
            p = Path(base_dir) / p
        kw["vehicle_params_path"] = str(p)
    return Scenario(**kw)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ParameterError
        Invalid TOML, unknown keys or bad values (the message names the file and the key).
    OSError
        The file cannot be read.
    """
    from plant.params import read_toml

    p = Path(path)
    return scenario_from_mapping(read_toml(p), base_dir=p.parent, source=str(p))


def load_default_scenario() -> Scenario:
    """The built-in scenario ``plant/data/default_scenario.toml`` (what ``cdc-sil run`` runs bare)."""
    res = resources.files("plant").joinpath("data", "default_scenario.toml")
    with resources.as_file(res) as p:
        return load_scenario(p)


def with_overrides(scenario: Scenario, **changes: Any) -> Scenario:
    """A copy with some fields replaced (e.g. ``seed``, ``mode`` from the command line), validated."""
    import dataclasses

    return dataclasses.replace(scenario, **changes)
