"""ECU configuration: one frozen dataclass (:class:`EcuConfig`) and its TOML loader.

The ECU carries its own copy of the damper characteristic (``damper_*`` fields): a real
control unit is flashed with the supplier's damper map and never sees the plant, so
:mod:`ecu` must not import :mod:`plant`. The defaults equal docs/model.md#force-map.

TOML variants use keys equal to the field names (all top level); keys left out keep their
default; unknown keys are rejected with a :class:`ecu.errors.ConfigError` naming them.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from dbc import MSG_DAMPER_CMD
from dbc.signals import signal_spec
from dbc.validate import integer, real, require
from ecu.errors import ConfigError

#: ISO 8608 road levels A..H are 0..7 on the bus; 15 is "unknown" (ECU_Status.RoadLevel).
LEVEL_UNKNOWN = 15
N_LEVELS = 8
#: Highest current the command frame can carry (ECU_DamperCmd.I_*_mA: 2500 mA in the DBC).
CAN_MAX_CURRENT_MA = int(min(signal_spec(MSG_DAMPER_CMD, s).phys_max for s in ("I_Front_mA", "I_Rear_mA")))
#: Sensor choices of the classifier, in the ECU_Status.SensorUsed encoding.
SENSOR_CODES = {"axle": 0, "body": 1, "fused": 2}


def _need(cond: bool, name: str, what: str, value: Any) -> None:
    require(cond, name, what, value, ConfigError)


@dataclass(frozen=True, kw_only=True)
class EcuConfig:
    """Every tunable of the ECU control path (velocity estimate, control law, failsafe, I/O).

    Attributes
    ----------
    cycle_ns : int
        Control cycle [ns]; the PLANT_AccelAxle period (2 ms).
    velocity_corner_hz : float
        Corner of the leaky (band-limited) velocity integrators [Hz], 0.01..2 (docs/model.md
        #velocity-estimation suggests 0.1-0.3 Hz). Lower: less phase error at the body mode, more drift.
    velocity_dc_block_hz : float
        Corner of the DC blocker ahead of each integrator [Hz]; 0 switches it off. It removes
        an accelerometer offset (mounting tilt, bias) that the leaky integrator alone would
        turn into a constant velocity offset of ``bias / (2*pi*velocity_corner_hz)``.
    damper_deadband_mps : float
        Damper speeds below this [m/s] command the soft end: no force is possible at V ~ 0
        (docs/model.md#inverse-map), and the inverse map is ill-conditioned there.
    beta_by_level : tuple of 8 float
        Hybrid weight beta for levels A..H (paper 2.5.4: A-C 1, D-E 0.6; F 0.3 fits Table 3;
        G, H not stated, 0.3 chosen).
    beta_unknown : float
        Beta while no level has been confirmed yet (start-up, or always if
        ``hold_beta_on_unknown`` is False). 0.6: the compromise weight of D-E, safe on any road.
    hold_beta_on_unknown : bool
        When the classifier falls back to "unknown" after a confirmed level, keep the last
        beta (True) or go to ``beta_unknown`` (False).
    c_sky_nspm, c_grd_nspm, c_min_nspm : int
        Skyhook, groundhook and minimum damping [N s/m] (docs/model.md#hybrid-law), integers
        because the ECU multiplies them with Q7.24 velocities.
    current_min_ma, current_max_ma : int
        Commanded current range [mA]; low current = hard damper, ``current_max_ma`` is the
        soft end.
    slew_ma_per_cycle : int
        Largest change of a commanded current per control cycle [mA].
    failsafe_current_ma : int
        The fixed medium-hard current of the failsafe [mA].
    failsafe_hold_ns : int
        After the last valid sensor cycle, the last current is held this long [ns] before
        the ramp to ``failsafe_current_ma`` starts (a few lost frames do not trip it).
    failsafe_ramp_ma_per_cycle : int
        Ramp rate towards the failsafe current [mA per cycle].
    recover_cycles : int
        Consecutive valid sensor cycles needed to leave the failsafe (the velocity
        integrators restart from zero and need time to settle).
    sensor_timeout_ns, speed_timeout_ns : int
        Receive deadlines of the acceleration frames and of the speed frame [ns]
        (10x the cycle time, as opendbc's parser does).
    status_period_ns : int
        Period of ECU_Status and ECU_FaultCounters [ns].
    max_counter_jump : int
        Largest E2E counter increment still accepted as "some frames lost" (1 = none lost).
    speed_rate_max_mps2 : float
        Largest plausible change of the vehicle speed between two speed frames, per second
        [m/s^2] (a larger step is refused and counted, :mod:`ecu.rx_guard`). The bound is
        physical: a tyre on a road transmits at most mu*g of longitudinal acceleration, with
        mu at most about 1.2 for road tyres on dry asphalt (1.5 for racing compounds), so
        15 m/s^2 (1.5 g) is beyond any real braking or acceleration and still rejects a
        second sender's speed (50 km/h to 0 in one 20 ms frame is 694 m/s^2).
    classifier_sensor : str
        Sensor fed to the road classifier: "fused" (the default: both classifiers, axle
        180 m and body 360 m windows, their log10 Gd(n0) estimates averaged, so the axle's
        tyre-stiffness bias and the body's body-mass bias cancel in part; body only when the
        axle window saturates; :mod:`ecu.classifier.fused`; ECU_Status.SensorUsed = 2),
        "axle" (front axle accelerometer AccAxleFront alone: the paper's and the reconstruction's
        lower-error sensor, 0.45 vs 1.36, docs/model.md#reference-figures) or "body"
        (centre-of-mass body accelerometer AccBodyCoM alone, the paper's P1). Fused is the
        default because it classifies more
        windows correctly than the axle alone (b2b nominal test set 98.6 vs 95.4 %; A-F,
        30-120 km/h, reasonable uncertainty 91.9 vs 88.0 %) within the RAM budget (28.0 of
        32 KiB with one shared FFT scratch). The app builds the classifier with this choice.
    damper_a0p_n ... damper_v0m_mps : float
        The ECU's copy of the CDC damper characteristic (docs/model.md#force-map).

    The plausibility ranges of the inputs are not configured here: they are the DBC's signal
    ranges (:func:`dbc.signals.signal_spec`), so a frame the matrix calls legal (a sensor at
    its rails included) is never a fault, and a value outside them always is.
    """

    cycle_ns: int = 2_000_000
    velocity_corner_hz: float = 0.2
    velocity_dc_block_hz: float = 0.05
    damper_deadband_mps: float = 0.005
    beta_by_level: tuple[float, ...] = (1.0, 1.0, 1.0, 0.6, 0.6, 0.3, 0.3, 0.3)
    beta_unknown: float = 0.6
    hold_beta_on_unknown: bool = True
    c_sky_nspm: int = 3000
    c_grd_nspm: int = 3000
    c_min_nspm: int = 300
    current_min_ma: int = 300
    current_max_ma: int = 1600
    slew_ma_per_cycle: int = 200
    failsafe_current_ma: int = 800
    failsafe_hold_ns: int = 20_000_000
    failsafe_ramp_ma_per_cycle: int = 10
    recover_cycles: int = 50
    sensor_timeout_ns: int = 20_000_000
    speed_timeout_ns: int = 200_000_000
    status_period_ns: int = 100_000_000
    max_counter_jump: int = 3
    speed_rate_max_mps2: float = 15.0
    classifier_sensor: str = "fused"
    damper_a0p_n: float = 4002.75
    damper_a1p_n_per_a: float = -1567.91
    damper_b0p: float = 3.41
    damper_v0p_mps: float = 1.31
    damper_a0m_n: float = -2002.45
    damper_a1m_n_per_a: float = 801.58
    damper_b0m: float = 9.48
    damper_v0m_mps: float = 3.38

    def __post_init__(self) -> None:
        set_ = lambda n, v: object.__setattr__(self, n, v)  # noqa: E731 (frozen dataclass)
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type in ("float", float):
                set_(f.name, real(f.name, v, ConfigError))
            elif f.type in ("int", int):
                set_(f.name, integer(f.name, v, ConfigError))
        _need(isinstance(self.hold_beta_on_unknown, bool), "hold_beta_on_unknown", "a bool",
              self.hold_beta_on_unknown)
        _need(isinstance(self.classifier_sensor, str) and self.classifier_sensor in SENSOR_CODES,
              "classifier_sensor", "'axle', 'body' or 'fused'", self.classifier_sensor)
        betas = self.beta_by_level
        _need(isinstance(betas, (tuple, list)) and len(betas) == N_LEVELS, "beta_by_level",
              f"a sequence of {N_LEVELS} numbers (levels A..H)", betas)
        betas = tuple(real(f"beta_by_level[{k}]", b, ConfigError) for k, b in enumerate(betas))
        for k, b in enumerate(betas):
            _need(0.0 <= b <= 1.0, f"beta_by_level[{k}]", "in [0, 1]", b)
        set_("beta_by_level", betas)
        _need(0.0 <= self.beta_unknown <= 1.0, "beta_unknown", "in [0, 1]", self.beta_unknown)

        _need(100_000 <= self.cycle_ns <= 100_000_000, "cycle_ns", "in [1e5, 1e8] ns", self.cycle_ns)
        nyq = 0.5e9 / self.cycle_ns
        _need(0.01 <= self.velocity_corner_hz <= min(2.0, 0.1 * nyq), "velocity_corner_hz",
              "in [0.01, 2] Hz", self.velocity_corner_hz)
        _need(self.velocity_dc_block_hz == 0.0 or 0.001 <= self.velocity_dc_block_hz <= 2.0,
              "velocity_dc_block_hz", "0 (off) or in [0.001, 2] Hz", self.velocity_dc_block_hz)
        _need(0.0 <= self.damper_deadband_mps <= 0.5, "damper_deadband_mps", "in [0, 0.5] m/s",
              self.damper_deadband_mps)
        for name in ("c_sky_nspm", "c_grd_nspm", "c_min_nspm"):
            _need(0 <= getattr(self, name) <= 65535, name, "in [0, 65535] N s/m", getattr(self, name))
        # each bound names its own field: current_max_ma out of the CAN range first, so a
        # bad maximum is not reported as a bad minimum
        _need(0 < self.current_max_ma <= CAN_MAX_CURRENT_MA, "current_max_ma",
              f"in (0, {CAN_MAX_CURRENT_MA}] mA", self.current_max_ma)
        _need(0 <= self.current_min_ma < self.current_max_ma, "current_min_ma",
              f"in [0, current_max_ma={self.current_max_ma}) mA", self.current_min_ma)
        _need(1 <= self.slew_ma_per_cycle <= CAN_MAX_CURRENT_MA, "slew_ma_per_cycle",
              f"in [1, {CAN_MAX_CURRENT_MA}] mA", self.slew_ma_per_cycle)
        _need(self.current_min_ma <= self.failsafe_current_ma <= self.current_max_ma,
              "failsafe_current_ma", f"in [{self.current_min_ma}, {self.current_max_ma}] mA",
              self.failsafe_current_ma)
        _need(0 <= self.failsafe_hold_ns <= 10_000_000_000, "failsafe_hold_ns", "in [0, 1e10] ns",
              self.failsafe_hold_ns)
        _need(1 <= self.failsafe_ramp_ma_per_cycle <= CAN_MAX_CURRENT_MA, "failsafe_ramp_ma_per_cycle",
              f"in [1, {CAN_MAX_CURRENT_MA}] mA", self.failsafe_ramp_ma_per_cycle)
        _need(1 <= self.recover_cycles <= 100_000, "recover_cycles", "in [1, 100000]", self.recover_cycles)
        for name in ("sensor_timeout_ns", "speed_timeout_ns", "status_period_ns"):
            _need(self.cycle_ns <= getattr(self, name) <= 60_000_000_000, name,
                  f"in [cycle_ns={self.cycle_ns}, 6e10] ns", getattr(self, name))
        _need(1 <= self.max_counter_jump <= 14, "max_counter_jump", "in [1, 14]", self.max_counter_jump)
        _need(1.0 <= self.speed_rate_max_mps2 <= 100.0, "speed_rate_max_mps2", "in [1, 100] m/s^2",
              self.speed_rate_max_mps2)
        for name in ("damper_b0p", "damper_v0p_mps", "damper_b0m", "damper_v0m_mps"):
            _need(getattr(self, name) > 0.0, name, "> 0", getattr(self, name))
        _need(self.damper_a0p_n > 0.0, "damper_a0p_n", "> 0 (rebound force)", self.damper_a0p_n)
        _need(self.damper_a0m_n < 0.0, "damper_a0m_n", "< 0 (compression force)", self.damper_a0m_n)
        for name in ("damper_a1p_n_per_a", "damper_a1m_n_per_a"):
            _need(abs(getattr(self, name)) >= 1.0, name, "|slope| >= 1 N/A (the inverse divides by it)",
                  getattr(self, name))
        # A semi-active damper only dissipates: both ends of the range must keep it passive.
        for name in ("current_min_ma", "current_max_ma"):
            i_a = getattr(self, name) / 1000.0
            amp_p = self.damper_a0p_n + self.damper_a1p_n_per_a * i_a
            amp_m = self.damper_a0m_n + self.damper_a1m_n_per_a * i_a
            _need(amp_p > 0.0 and amp_m < 0.0, name,
                  f"a current that keeps the damper passive (rebound {amp_p:.0f} N, "
                  f"compression {amp_m:.0f} N)", getattr(self, name))

    @property
    def cycle_s(self) -> float:
        """Control cycle [s]."""
        return self.cycle_ns * 1e-9

    @property
    def sensor_code(self) -> int:
        """``classifier_sensor`` in the ECU_Status.SensorUsed encoding."""
        return SENSOR_CODES[self.classifier_sensor]


def ecu_config_from_mapping(data: Mapping[str, Any], base: EcuConfig | None = None) -> EcuConfig:
    """Build an :class:`EcuConfig` from a mapping of field names (e.g. a parsed TOML table).

    Raises
    ------
    ConfigError
        On an unknown key (all unknown keys are named) or an invalid value.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"ECU configuration must be a table of keys, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(EcuConfig)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"unknown ECU configuration key(s): {', '.join(unknown)}")
    kwargs = dict(data)
    if "beta_by_level" in kwargs and isinstance(kwargs["beta_by_level"], list):
        kwargs["beta_by_level"] = tuple(kwargs["beta_by_level"])
    try:
        return dataclasses.replace(base or EcuConfig(), **kwargs)
    except TypeError as exc:  # pragma: no cover - names are checked above
        raise ConfigError(str(exc)) from exc


def load_ecu_config(path: str | Path) -> EcuConfig:
    """Read an ECU configuration variant from a TOML file (keys = :class:`EcuConfig` fields).

    Raises
    ------
    ConfigError
        The file is not valid TOML, has unknown keys or invalid values (the message names
        the file and the key).
    OSError
        The file cannot be read.
    """
    path = Path(path)
    with path.open("rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
        except UnicodeDecodeError as exc:  # tomllib decodes the bytes itself: not UTF-8 text
            raise ConfigError(f"{path}: not valid TOML: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except RecursionError:  # tomllib parses nested arrays and tables recursively
            raise ConfigError(f"{path}: not valid TOML: nested too deeply") from None
    try:
        return ecu_config_from_mapping(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
