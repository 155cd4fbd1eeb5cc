"""The parts of a scenario: road segments, sensor noise, uncertainty, current range, plant settings.

Each is a frozen, keyword-only dataclass validated on construction; errors are
:class:`plant.errors.ParameterError` naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dbc.validate import non_negative, positive, real
from plant.errors import ParameterError

#: ISO 8608 class letters, index = level 0..7.
LEVEL_LETTERS = "ABCDEFGH"
SENSOR_CHANNELS = ("front_axle", "rear_axle", "body_front", "body_rear", "body_com")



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
    """Actuator and failsafe of the plant (docs/design.md#plant).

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
