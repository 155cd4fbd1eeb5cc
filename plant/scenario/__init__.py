"""SIL scenarios: road segments, speed profile, sensor noise, uncertainty, seed, duration, mode.

A scenario is a frozen, validated :class:`Scenario` (``definition``) made of parts
(``parts``: road segments, noise, uncertainty, current range, plant settings) and a speed
profile (``speed``). :func:`scenario_from_mapping` builds it from a mapping shaped like the
TOML file (pure); :func:`load_scenario` reads the file and :func:`load_default_scenario` the
built-in one (``plant/data/default_scenario.toml``, what ``cdc-sil run`` runs bare)
(``loader``); :func:`vehicle_params_for` gives its vehicle (``vehicle``). Every error is a :class:`plant.errors.ParameterError` whose message
names the key (``road[2].length_m must be finite and > 0, got -5.0``); unknown keys are
rejected with their names.

TOML layout (units in every key)::

    name = "my run"                 # optional
    seed = 1                        # int >= 0
    mode = "lockstep"               # or "realtime"
    duration_s = 60.0               # optional: derived from the road length and the speed
    vehicle_params = "car.toml"     # optional, relative to the scenario file (plant.params)
    log_epoch_s = 1767225600        # optional: lockstep log time of t = 0 [s since 1970 UTC]
                                    # (default 2026-01-01T00:00:00Z, DEFAULT_LOG_EPOCH_S)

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

from plant.scenario.definition import (DEFAULT_LOG_EPOCH_S, MAX_DURATION_S, MAX_ROAD_LENGTH_M, MAX_ROAD_SEGMENTS,
                                       MODES, Scenario)
from plant.scenario.loader import (KMH_PER_MPS, load_default_scenario, load_scenario, scenario_from_mapping,
                                   with_overrides)
from plant.scenario.parts import (LEVEL_LETTERS, SENSOR_CHANNELS, ChannelNoise, CurrentRange, PlantSettings,
                                  RoadSegmentSpec, SensorNoiseSpec, UncertaintySpec)
from plant.scenario.speed import check_points, segment_speed_points
from plant.scenario.vehicle import vehicle_params_for

__all__ = ["DEFAULT_LOG_EPOCH_S", "KMH_PER_MPS", "LEVEL_LETTERS", "MAX_DURATION_S", "MAX_ROAD_LENGTH_M",
           "MAX_ROAD_SEGMENTS", "MODES", "SENSOR_CHANNELS", "ChannelNoise",
           "CurrentRange", "PlantSettings", "RoadSegmentSpec", "Scenario", "SensorNoiseSpec", "UncertaintySpec",
           "check_points", "load_default_scenario", "load_scenario", "scenario_from_mapping",
           "segment_speed_points", "vehicle_params_for", "with_overrides"]
