"""A complete, validated SIL scenario (:class:`Scenario`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

from dbc.validate import positive
from plant.errors import ParameterError
from plant.scenario.parts import (CurrentRange, PlantSettings, RoadSegmentSpec, SensorNoiseSpec,
                                  UncertaintySpec)
from plant.scenario.speed import check_points
from plant.speed_profile import PiecewiseLinearSpeed

MODES = ("lockstep", "realtime")
#: Longest scenario accepted [s]: a bound on the plant's per-cycle records (1 h at 500 Hz).
MAX_DURATION_S = 3600.0
#: Wall-clock date [s since 1970-01-01 UTC] that a lockstep log's simulated t = 0 is stamped
#: at: 2026-01-01T00:00:00Z. Fixed, so the same seed gives the same bytes; a real date, so
#: log viewers (log2asc, asammdf, Wireshark) show 2026 rather than 1970 or negative times.
DEFAULT_LOG_EPOCH_S = 1_767_225_600
#: candump -L writes seconds in a 10-digit field
MAX_LOG_EPOCH_S = 9_999_999_999
#: Longest road accepted [m]. The plant generates the whole road on a 1 cm grid before it
#: drives (8 bytes a point, a few times that while generating: ~9 MB per km at the peak), so
#: this bounds its memory to about 0.5 GB; 1 h at 50 km/h.
MAX_ROAD_LENGTH_M = 50_000.0
#: Most road segments accepted (a segment is a few hundred bytes; a table row in reports).
MAX_ROAD_SEGMENTS = 10_000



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
    log_epoch_s : int or float
        Where simulated t = 0 lies on the calendar in a lockstep log [s since 1970-01-01
        UTC], a whole number of microseconds; default :data:`DEFAULT_LOG_EPOCH_S`.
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
    log_epoch_s: float = DEFAULT_LOG_EPOCH_S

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
        if len(road) > MAX_ROAD_SEGMENTS:
            raise ParameterError(f"road has {len(road)} segments, more than the {MAX_ROAD_SEGMENTS} accepted")
        object.__setattr__(self, "road", road)
        if self.road_length_m > MAX_ROAD_LENGTH_M:
            raise ParameterError(f"road is {self.road_length_m:.6g} m long, more than the {MAX_ROAD_LENGTH_M:g} m "
                                 "accepted (the whole road is generated before the drive)")
        object.__setattr__(self, "speed_points", check_points("speed_points", self.speed_points))
        dur = positive("duration_s", self.duration_s, ParameterError)
        if dur > MAX_DURATION_S:
            raise ParameterError(f"duration_s must be <= {MAX_DURATION_S:g}, got {dur!r}")
        object.__setattr__(self, "duration_s", dur)
        ep = self.log_epoch_s
        if isinstance(ep, bool) or not isinstance(ep, (int, float)) or not math.isfinite(ep) \
                or not 0 <= ep <= MAX_LOG_EPOCH_S:
            raise ParameterError(f"log_epoch_s must be a number of seconds in [0, {MAX_LOG_EPOCH_S}], got {ep!r}")
        if abs(ep * 1e6 - round(ep * 1e6)) > 1e-3:
            raise ParameterError(f"log_epoch_s must be a whole number of microseconds, got {ep!r}")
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

    @cached_property
    def speed_profile(self) -> PiecewiseLinearSpeed:
        """The speed over time (linear between :attr:`speed_points`, the last value held)."""
        return PiecewiseLinearSpeed(points=self.speed_points)

    def speed_mps_at(self, t_s: float) -> float:
        """Speed [m/s] at time ``t_s`` (linear between points, last value held)."""
        return float(self.speed_profile.speed_mps(t_s))

    def distance_m_at(self, t_s: float) -> float:
        """Distance driven [m] at time ``t_s`` >= 0 (exact integral of the linear speed)."""
        return float(self.speed_profile.positions_m(t_s))
