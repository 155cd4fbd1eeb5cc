"""SIL scenarios: road segments, speed profile, sensor noise, uncertainty, seed, duration, mode.

A scenario is a frozen, validated :class:`Scenario`. :func:`scenario_from_mapping` builds it
from a mapping shaped like the TOML file (pure); :func:`load_scenario` reads the file and
:func:`load_default_scenario` the built-in one (``plant/data/default_scenario.toml``, what
``cdc-sil run`` runs bare). Every error is a :class:`plant.errors.ParameterError` whose message
names the key (``road[2].length_m must be finite and > 0, got -5.0``); unknown keys are
rejected with their names.

TOML layout (units in every key)::

    name = "my run"                 # optional
    seed = 1                        # int >= 0
    mode = "lockstep"               # or "realtime"
    duration_s = 60.0               # optional: derived from the road length and the speed
    vehicle_params = "car.toml"     # optional, relative to the scenario file (plant.params)

    [[road]]                        # one table per segment, driven in order
    level = "B"                     # ISO class letter A..H ...
    length_m = 300.0
    v_kmh = 50.0                    # optional per-segment speed (or v_mps)
    [[road]]
    gd_n0_m3 = 3.0e-4               # ... or an explicit Gd(n0) [m^3] (exactly one of the two)
    length_m = 250.0

    [speed]                         # either per-segment speeds above, or exactly one of:
    v_kmh = 50.0                    #   constant speed (or v_mps)
    profile_kmh = [[0.0, 50.0], [20.0, 80.0]]   # piecewise linear [(t_s, v_kmh)] (or profile_mps)
    ramp_mps2 = 1.5                 # acceleration between per-segment speeds

    [sensors]                       # white Gaussian noise and a constant bias on every channel
    sigma_mps2 = 0.05
    bias_mps2 = 0.0
    [sensors.body_com]              # optional per-channel override (front_axle, rear_axle,
    sigma_mps2 = 0.1                # body_front, body_rear, body_com)

    [uncertainty]                   # the paper's robustness grid, in percent
    mass_pct = 15.0                 # body mass and pitch inertia
    tyre_pct = -20.0                # tyre stiffness

    [controller]                    # damper current range for plant and ECU (optional)
    i_min_a = 0.3
    i_max_a = 1.6

    [plant]                         # actuator and failsafe of the plant (optional)
    valve_tau_s = 0.012
    default_current_a = 0.95
    command_timeout_s = 0.1
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from dbc.validate import non_negative, positive, real, reject_unknown, table
from plant.errors import ParameterError

if TYPE_CHECKING:
    from plant.params import VehicleParams

#: ISO 8608 class letters, index = level 0..7.
LEVEL_LETTERS = "ABCDEFGH"
MODES = ("lockstep", "realtime")
SENSOR_CHANNELS = ("front_axle", "rear_axle", "body_front", "body_rear", "body_com")
KMH_PER_MPS = 3.6
#: Longest scenario accepted [s]: a bound on the plant's per-cycle records (1 h at 500 Hz).
MAX_DURATION_S = 3600.0


# -- the parts of a scenario ---------------------------------------------------------------

@dataclass(frozen=True, kw_only=True)
class RoadSegmentSpec:
    """One road segment: an ISO class letter or an explicit Gd(n0), and a length.

    Attributes
    ----------
    length_m : float
        Segment length [m], > 0.
    level : str or None
        ISO 8608 class letter ``"A"`` .. ``"H"`` (Gd at the class's geometric centre).
    gd_n0_m3 : float or None
        Displacement PSD at n0 = 0.1 cycles/m [m^3], > 0. Exactly one of ``level`` and
        ``gd_n0_m3`` is given.
    v_mps : float or None
        Speed on this segment [m/s] when the scenario gives per-segment speeds.
    """

    length_m: float
    level: str | None = None
    gd_n0_m3: float | None = None
    v_mps: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "length_m", positive("length_m", self.length_m, ParameterError))
        if (self.level is None) == (self.gd_n0_m3 is None):
            raise ParameterError("exactly one of level and gd_n0_m3 must be given, got "
                                 f"level={self.level!r}, gd_n0_m3={self.gd_n0_m3!r}")
        if self.level is not None and (not isinstance(self.level, str) or self.level not in LEVEL_LETTERS
                                       or len(self.level) != 1):
            raise ParameterError(f"level must be one of {', '.join(LEVEL_LETTERS)}, got {self.level!r}")
        if self.gd_n0_m3 is not None:
            object.__setattr__(self, "gd_n0_m3", positive("gd_n0_m3", self.gd_n0_m3, ParameterError))
        if self.v_mps is not None:
            object.__setattr__(self, "v_mps", non_negative("v_mps", self.v_mps, ParameterError))

    @property
    def level_index(self) -> int | None:
        """Class index 0 (A) .. 7 (H) when given by letter, else None."""
        return None if self.level is None else LEVEL_LETTERS.index(self.level)


@dataclass(frozen=True, kw_only=True)
class ChannelNoise:
    """Noise of one accelerometer channel: white Gaussian ``sigma_mps2`` [m/s^2] plus ``bias_mps2``."""

    sigma_mps2: float = 0.05
    bias_mps2: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma_mps2", non_negative("sigma_mps2", self.sigma_mps2, ParameterError))
        object.__setattr__(self, "bias_mps2", real("bias_mps2", self.bias_mps2, ParameterError))


@dataclass(frozen=True, kw_only=True)
class SensorNoiseSpec:
    """Noise of the five accelerometer channels (see :data:`SENSOR_CHANNELS`)."""

    front_axle: ChannelNoise = field(default_factory=ChannelNoise)
    rear_axle: ChannelNoise = field(default_factory=ChannelNoise)
    body_front: ChannelNoise = field(default_factory=ChannelNoise)
    body_rear: ChannelNoise = field(default_factory=ChannelNoise)
    body_com: ChannelNoise = field(default_factory=ChannelNoise)

    def channel(self, name: str) -> ChannelNoise:
        """The noise of channel ``name``."""
        if name not in SENSOR_CHANNELS:
            raise ParameterError(f"unknown sensor channel {name!r} (known: {', '.join(SENSOR_CHANNELS)})")
        return getattr(self, name)


@dataclass(frozen=True, kw_only=True)
class UncertaintySpec:
    """Parameter uncertainty in percent of nominal (the paper's robustness grid).

    Attributes
    ----------
    mass_pct : float
        Change of body mass and pitch inertia [%], > -100.
    tyre_pct : float
        Change of tyre stiffness [%], > -100.
    """

    mass_pct: float = 0.0
    tyre_pct: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass_pct", "tyre_pct"):
            v = real(name, getattr(self, name), ParameterError)
            if not v > -100.0:
                raise ParameterError(f"{name} must be > -100, got {v!r}")
            object.__setattr__(self, name, v)

    @property
    def body_mass_factor(self) -> float:
        return 1.0 + self.mass_pct / 100.0

    @property
    def tyre_stiffness_factor(self) -> float:
        return 1.0 + self.tyre_pct / 100.0


@dataclass(frozen=True, kw_only=True)
class CurrentRange:
    """Damper current range [A] for plant and controller."""

    i_min_a: float
    i_max_a: float

    def __post_init__(self) -> None:
        lo = non_negative("i_min_a", self.i_min_a, ParameterError)
        hi = real("i_max_a", self.i_max_a, ParameterError)
        if not hi > lo:
            raise ParameterError(f"i_max_a must be > i_min_a={lo!r}, got {hi!r}")
        if hi > 2.5:
            raise ParameterError(f"i_max_a must be <= 2.5 (the command frame's range), got {hi!r}")
        object.__setattr__(self, "i_min_a", lo)
        object.__setattr__(self, "i_max_a", hi)


@dataclass(frozen=True, kw_only=True)
class PlantSettings:
    """Actuator and failsafe of the plant (DESIGN.md "Failsafe").

    Attributes
    ----------
    valve_tau_s : float
        Time constant of the first-order valve lag [s], >= 0 (0: no lag).
    default_current_a : float
        Current the plant's valve driver goes to when commands stop [A].
    command_timeout_s : float
        Time without a valid command after which the plant leaves the held current for
        ``default_current_a`` [s], > 0.
    """

    valve_tau_s: float = 0.012
    default_current_a: float = 0.95
    command_timeout_s: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "valve_tau_s", non_negative("valve_tau_s", self.valve_tau_s, ParameterError))
        object.__setattr__(self, "default_current_a",
                           non_negative("default_current_a", self.default_current_a, ParameterError))
        if self.default_current_a > 2.5:
            raise ParameterError(f"default_current_a must be <= 2.5, got {self.default_current_a!r}")
        object.__setattr__(self, "command_timeout_s", positive("command_timeout_s", self.command_timeout_s, ParameterError))


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A complete, validated SIL scenario.

    Attributes
    ----------
    name : str
        Label for reports.
    seed : int
        Seed of road and sensor noise, >= 0.
    mode : str
        ``"lockstep"`` or ``"realtime"``.
    road : tuple of RoadSegmentSpec
        Segments driven in order, at least one.
    speed_points : tuple of (t_s, v_mps)
        Piecewise-linear speed over time, first point at t = 0, times strictly increasing;
        the last speed holds after the last point.
    duration_s : float
        Simulated time [s]; the road must be long enough for it.
    sensors : SensorNoiseSpec
    uncertainty : UncertaintySpec
    vehicle_params_path : str or None
        Absolute path of a vehicle parameter file (plant.params TOML), None for nominal.
    current_range : CurrentRange or None
        Damper current range, None for the vehicle file's range.
    plant : PlantSettings
    """

    name: str = "scenario"
    seed: int = 0
    mode: str = "lockstep"
    road: tuple[RoadSegmentSpec, ...]
    speed_points: tuple[tuple[float, float], ...]
    duration_s: float
    sensors: SensorNoiseSpec = field(default_factory=SensorNoiseSpec)
    uncertainty: UncertaintySpec = field(default_factory=UncertaintySpec)
    vehicle_params_path: str | None = None
    current_range: CurrentRange | None = None
    plant: PlantSettings = field(default_factory=PlantSettings)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ParameterError(f"name must be a string, got {self.name!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.mode not in MODES:
            raise ParameterError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        road = tuple(self.road)
        if not road or not all(isinstance(s, RoadSegmentSpec) for s in road):
            raise ParameterError("road must be a non-empty sequence of segments")
        object.__setattr__(self, "road", road)
        object.__setattr__(self, "speed_points", _check_points("speed_points", self.speed_points))
        dur = positive("duration_s", self.duration_s, ParameterError)
        if dur > MAX_DURATION_S:
            raise ParameterError(f"duration_s must be <= {MAX_DURATION_S:g}, got {dur!r}")
        object.__setattr__(self, "duration_s", dur)
        need_m = self.distance_m_at(dur)
        if need_m > self.road_length_m + 1e-9:
            raise ParameterError(f"duration_s={dur:g} drives {need_m:.1f} m but the road is only "
                                 f"{self.road_length_m:.1f} m long")

    # -- derived -----------------------------------------------------------------------
    @property
    def road_length_m(self) -> float:
        """Total road length [m]."""
        return math.fsum(s.length_m for s in self.road)

    def segment_starts_m(self) -> tuple[float, ...]:
        """Start distance of each segment [m] (first is 0)."""
        out, s = [], 0.0
        for seg in self.road:
            out.append(s)
            s += seg.length_m
        return tuple(out)

    def speed_mps_at(self, t_s: float) -> float:
        """Speed [m/s] at time ``t_s`` (linear between points, last value held)."""
        pts = self.speed_points
        if t_s <= pts[0][0]:
            return pts[0][1]
        for (t0, v0), (t1, v1) in zip(pts, pts[1:]):
            if t_s <= t1:
                return v0 + (v1 - v0) * (t_s - t0) / (t1 - t0)
        return pts[-1][1]

    def distance_m_at(self, t_s: float) -> float:
        """Distance driven [m] at time ``t_s`` >= 0 (exact integral of the linear speed)."""
        return _distance_at(self.speed_points, t_s)


def _check_points(key: str, points: Any) -> tuple[tuple[float, float], ...]:
    try:
        pts = [tuple(p) for p in points]
    except TypeError:
        raise ParameterError(f"{key} must be a list of [t_s, v] pairs, got {points!r}") from None
    if not pts:
        raise ParameterError(f"{key} must hold at least one [t_s, v] pair")
    out = []
    for i, p in enumerate(pts):
        if len(p) != 2:
            raise ParameterError(f"{key}[{i}] must be a [t_s, v] pair, got {list(p)!r}")
        t = non_negative(f"{key}[{i}].t_s", p[0], ParameterError)
        v = non_negative(f"{key}[{i}].v", p[1], ParameterError)
        if out and not t > out[-1][0]:
            raise ParameterError(f"{key}[{i}].t_s must be > {out[-1][0]!r} (strictly increasing), got {t!r}")
        out.append((t, v))
    if out[0][0] != 0.0:
        raise ParameterError(f"{key}[0].t_s must be 0, got {out[0][0]!r}")
    return tuple(out)


def _distance_at(points: tuple[tuple[float, float], ...], t_s: float) -> float:
    s = 0.0
    for (t0, v0), (t1, v1) in zip(points, points[1:]):
        if t_s <= t1:
            dt = t_s - t0
            return s + v0 * dt + 0.5 * (v1 - v0) / (t1 - t0) * dt * dt
        s += 0.5 * (v0 + v1) * (t1 - t0)
    return s + points[-1][1] * (t_s - points[-1][0])


def _time_at_distance(points: tuple[tuple[float, float], ...], s_m: float) -> float | None:
    """Earliest time [s] at which the distance reaches ``s_m``; None if never."""
    s = 0.0
    for (t0, v0), (t1, v1) in zip(points, points[1:]):
        ds = 0.5 * (v0 + v1) * (t1 - t0)
        if s + ds >= s_m:
            a = (v1 - v0) / (t1 - t0)
            rem = s_m - s
            if abs(a) < 1e-12:
                return t0 + rem / v0 if v0 > 0 else t0
            # v0*dt + a/2*dt^2 = rem, smallest non-negative root
            disc = max(v0 * v0 + 2.0 * a * rem, 0.0)
            return t0 + (-v0 + math.sqrt(disc)) / a
        s += ds
    v_last = points[-1][1]
    if v_last <= 0.0:
        return None
    return points[-1][0] + (s_m - s) / v_last


def segment_speed_points(road: tuple[RoadSegmentSpec, ...], ramp_mps2: float) -> tuple[tuple[float, float], ...]:
    """Time breakpoints [(t_s, v_mps)] for per-segment speeds.

    The vehicle starts at the first segment's speed; at each segment start it changes speed
    at ``ramp_mps2`` (the ramp lies inside the new segment) and then holds it.
    """
    speeds = [seg.v_mps for seg in road]
    if any(v is None for v in speeds):
        missing = [i for i, v in enumerate(speeds) if v is None]
        raise ParameterError(f"road[{missing[0]}].v_kmh (or v_mps) is missing: give a speed on every "
                             "segment or use [speed]")
    pts: list[tuple[float, float]] = [(0.0, speeds[0])]
    t = 0.0
    v_prev = speeds[0]
    for i, (seg, v) in enumerate(zip(road, speeds)):
        length = seg.length_m
        if v != v_prev:
            t_ramp = abs(v - v_prev) / ramp_mps2
            s_ramp = 0.5 * (v + v_prev) * t_ramp
            if s_ramp > length:
                raise ParameterError(f"road[{i}].length_m={length:g} is shorter than the speed ramp "
                                     f"({s_ramp:.1f} m at speed.ramp_mps2={ramp_mps2:g})")
            if t > pts[-1][0]:
                pts.append((t, v_prev))
            t += t_ramp
            pts.append((t, v))
            length -= s_ramp
        if v <= 0.0:
            raise ParameterError(f"road[{i}] speed must be > 0 with per-segment speeds, got {v!r}")
        t += length / v
        v_prev = v
    # the last speed holds; add the end point so the profile shows the road's end time
    if pts[-1][0] < t:
        pts.append((t, v_prev))
    return tuple(pts)


# -- mapping / TOML loader -----------------------------------------------------------------

_TOP_KEYS = ("name", "seed", "mode", "duration_s", "vehicle_params", "road", "speed", "sensors",
             "uncertainty", "controller", "plant")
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
    pts = _check_points(f"speed.{form}", raw)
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
    road = tuple(_parse_segment(i, s) for i, s in enumerate(raw_road))
    speed_tab = table("speed", data.get("speed", {}), ParameterError)
    points = _parse_speed(speed_tab, road)
    points = _check_points("speed", points)
    if "duration_s" in data:
        duration = positive("duration_s", data["duration_s"], ParameterError)
    else:
        total = math.fsum(s.length_m for s in road)
        t_end = _time_at_distance(points, total)
        if t_end is None:
            raise ParameterError("duration_s is missing and the speed profile never reaches the end "
                                 f"of the {total:.1f} m road: give duration_s")
        # a whole number of 2 ms control cycles, never past the road's end
        duration = math.floor(t_end * 500.0) / 500.0
    kw: dict[str, Any] = {"road": road, "speed_points": points, "duration_s": duration}
    for k in ("name", "seed", "mode"):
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


def vehicle_params_for(scenario: Scenario, base: VehicleParams | None = None) -> VehicleParams:
    """The vehicle of a scenario: its parameter file (or ``base``/nominal), uncertainty, current range.

    Reads ``scenario.vehicle_params_path`` when set (a loader: the only I/O here).

    Raises
    ------
    ParameterError
        The parameter file is invalid, or the scaled/limited vehicle is.
    OSError
        The parameter file cannot be read.
    """
    from plant.params import NOMINAL, load_vehicle_params

    params = base if base is not None else NOMINAL
    if scenario.vehicle_params_path is not None:
        params = load_vehicle_params(scenario.vehicle_params_path)
    u = scenario.uncertainty
    if u.mass_pct or u.tyre_pct:
        params = params.scaled(body_mass_factor=u.body_mass_factor,
                               tyre_stiffness_factor=u.tyre_stiffness_factor)
    if scenario.current_range is not None:
        try:
            params = params.with_current_range(scenario.current_range.i_min_a, scenario.current_range.i_max_a)
        except ParameterError as exc:
            raise ParameterError(f"controller.{exc}") from None
    return params
