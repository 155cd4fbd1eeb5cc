"""Vehicle and damper parameters (paper Table 1, docs/model.md#parameters) and their TOML loader.

Every parameter set is a frozen, keyword-only dataclass validated on construction; an
invalid value raises :class:`plant.errors.ParameterError` whose message names the field.
TOML variants use keys equal to the field names: top-level keys are
:class:`VehicleParams` fields, the ``[damper]`` table holds :class:`DamperParams` fields.
Keys left out keep their nominal value, so a variant file lists only what it changes.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from dbc.validate import coerce_reals, real, reject_unknown, require, table
from plant.errors import ParameterError

#: Highest current the CAN matrix can command (ECU_DamperCmd, uint12 mA, 0..2500).
CAN_MAX_CURRENT_A = 2.5


def _require(cond: bool, name: str, what: str, value: float, owner: str) -> None:
    require(cond, name, what, value, ParameterError, where=f" in {owner}")


#: The stop travels: the only fields that may be infinite (no stop).
TRAVEL_FIELDS = ("bump_travel_m", "rebound_travel_m")


def _travel(name: str, value: Any, owner: str) -> float:
    """A free travel [m]: a real number > 0, ``inf`` for no stop."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or math.isnan(float(value)) \
            or not float(value) > 0.0:
        raise ParameterError(f"{name} must be > 0 m (inf for no stop), got {value!r} in {owner}")
    return float(value)


@dataclass(frozen=True, kw_only=True)
class DamperParams:
    """CDC damper map of docs/model.md#force-map (paper Eq. 2) and its current range.

    Rebound (V > 0): ``F = (a0p + a1p*i) * (1 - exp(-b0p*V/V0p))``; compression (V < 0):
    ``F = (a0m + a1m*i) * (1 - exp(+b0m*V/V0m))``. Force falls as the current rises, so
    ``i_min_a`` is the hard end and ``i_max_a`` the soft end.

    Attributes
    ----------
    a0p_n, a1p_n_per_a : float
        Rebound force amplitude at zero current [N] and its slope per ampere [N/A].
    b0p : float
        Rebound shape factor [-], > 0.
    v0p_mps : float
        Rebound reference velocity [m/s], > 0.
    a0m_n, a1m_n_per_a, b0m, v0m_mps : float
        The same for compression (a0m_n < 0).
    i_min_a, i_max_a : float
        Current range [A]. The paper gives none; default [0.3, 1.6] A, [0, 2] A is the
        plausible alternative (docs/model.md#current-range). Both ends must keep the damper
        passive (rebound force >= 0, compression force <= 0) and lie within the CAN range
        0..2.5 A.
    """

    a0p_n: float = 4002.75
    a1p_n_per_a: float = -1567.91
    b0p: float = 3.41
    v0p_mps: float = 1.31
    a0m_n: float = -2002.45
    a1m_n_per_a: float = 801.58
    b0m: float = 9.48
    v0m_mps: float = 3.38
    i_min_a: float = 0.3
    i_max_a: float = 1.6

    def __post_init__(self) -> None:
        own = "DamperParams"
        coerce_reals(self, (f.name for f in dataclasses.fields(self)), ParameterError, where=f" in {own}")
        for name in ("b0p", "v0p_mps", "b0m", "v0m_mps"):
            _require(getattr(self, name) > 0.0, name, "> 0", getattr(self, name), own)
        # The inverse map divides by the slopes, so a flat map has no inverse.
        for name in ("a1p_n_per_a", "a1m_n_per_a"):
            _require(getattr(self, name) != 0.0, name, "non-zero (the inverse map divides by it)",
                     getattr(self, name), own)
        _require(0.0 <= self.i_min_a <= CAN_MAX_CURRENT_A, "i_min_a",
                 f"in [0, {CAN_MAX_CURRENT_A}] A", self.i_min_a, own)
        _require(self.i_min_a < self.i_max_a <= CAN_MAX_CURRENT_A, "i_max_a",
                 f"in (i_min_a={self.i_min_a}, {CAN_MAX_CURRENT_A}] A", self.i_max_a, own)
        # A semi-active damper can only dissipate: check both ends of the (linear) range.
        for name in ("i_min_a", "i_max_a"):
            i = getattr(self, name)
            amp_p = self.a0p_n + self.a1p_n_per_a * i
            amp_m = self.a0m_n + self.a1m_n_per_a * i
            if amp_p < 0.0 or amp_m > 0.0:
                raise ParameterError(
                    f"{name} must keep the damper passive (rebound amplitude {amp_p:.1f} N >= 0, "
                    f"compression amplitude {amp_m:.1f} N <= 0), got {i!r} in {own}")

    def with_current_range(self, i_min_a: float, i_max_a: float) -> "DamperParams":
        """Return a copy with another current range [A] (validated)."""
        return dataclasses.replace(self, i_min_a=i_min_a, i_max_a=i_max_a)


@dataclass(frozen=True, kw_only=True)
class VehicleParams:
    """Half-car of docs/model.md#parameters (paper Table 1).

    Attributes
    ----------
    m3_kg : float
        Sprung (body) mass [kg].
    m1_kg, m2_kg : float
        Front and rear unsprung (axle) masses [kg].
    l1_m, l2_m : float
        Distances of the front and rear axle from the centre of mass [m].
    i3_kgm2 : float
        Body pitch inertia [kg m^2].
    kt_npm : float
        Tyre stiffness [N/m].
    ks_npm : float
        Linear suspension spring rate [N/m].
    delta_1pm2 : float
        Cubic spring coefficient [1/m^2], ``Fs = Ks*d + delta*Ks*d^3``; >= 0 (hardening).
    damper : DamperParams
        CDC damper map, the same on both axles.
    unilateral_tyre : bool
        If true the tyre cannot pull: its load is ``max(0, N_i)`` and the wheel flies
        when it lifts off. Default false (the paper's linear bilateral tyre).
    g_mps2 : float
        Gravity [m/s^2]; only used for static tyre loads (the motion is about static
        equilibrium).
    bump_travel_m, rebound_travel_m : float
        Free travel [m] from the static position before the bump stop (compression,
        ``d < -bump_travel_m``) and the rebound stop (extension, ``d > rebound_travel_m``)
        engage; > 0, ``inf`` for no stop (the paper's model, variant ``no_stops``). Default
        9 cm each: a passenger car has roughly 7-10 cm of each
        (docs/model.md#bump-and-rebound-stops); 9 cm also lies beyond what class D reaches at
        50 km/h (at most 8.0 cm over 20 seeds), so the paper's tables move only where a car would hit its stops.
    stop_stiffness_npm : float
        Rate of a fully engaged stop [N/m], > 0 (default 500 kN/m, ~30x the spring).
    stop_onset_m : float
        Penetration [m] over which the stop's rate rises linearly from 0 to
        ``stop_stiffness_npm``, > 0 (default 2 cm): the stop force is continuously
        differentiable, as an elastomer jounce bumper's is (:func:`plant.suspension.stop_force_n`).
    """

    m3_kg: float = 650.0
    m1_kg: float = 42.0
    m2_kg: float = 42.0
    l1_m: float = 1.44
    l2_m: float = 0.96
    i3_kgm2: float = 750.0
    kt_npm: float = 190_000.0
    ks_npm: float = 16_000.0
    delta_1pm2: float = 0.1
    damper: DamperParams = field(default_factory=DamperParams)
    unilateral_tyre: bool = False
    g_mps2: float = 9.81
    bump_travel_m: float = 0.09
    rebound_travel_m: float = 0.09
    stop_stiffness_npm: float = 500_000.0
    stop_onset_m: float = 0.02

    def __post_init__(self) -> None:
        own = "VehicleParams"
        coerce_reals(self, (f.name for f in dataclasses.fields(self)
                            if f.name not in ("damper", "unilateral_tyre") + TRAVEL_FIELDS),
                     ParameterError, where=f" in {own}")
        for name in TRAVEL_FIELDS:
            object.__setattr__(self, name, _travel(name, getattr(self, name), own))
        for name in ("stop_stiffness_npm", "stop_onset_m"):
            _require(getattr(self, name) > 0.0, name, "> 0", getattr(self, name), own)
        for name in ("m3_kg", "m1_kg", "m2_kg", "l1_m", "l2_m", "i3_kgm2", "kt_npm", "ks_npm", "g_mps2"):
            _require(getattr(self, name) > 0.0, name, "> 0", getattr(self, name), own)
        _require(self.delta_1pm2 >= 0.0, "delta_1pm2", ">= 0 (a softening spring has no stable rest)",
                 self.delta_1pm2, own)
        if not isinstance(self.damper, DamperParams):
            raise ParameterError(f"damper must be a DamperParams, got {type(self.damper).__name__} in {own}")
        if not isinstance(self.unilateral_tyre, bool):
            raise ParameterError(f"unilateral_tyre must be a bool, got {self.unilateral_tyre!r} in {own}")

    # -- derived quantities ---------------------------------------------------------
    @property
    def has_stops(self) -> bool:
        """True if either stop is at a finite travel."""
        return math.isfinite(self.bump_travel_m) or math.isfinite(self.rebound_travel_m)

    def without_stops(self) -> "VehicleParams":
        """Return a copy with both stops removed (travel = inf): the paper's stop-free model."""
        return dataclasses.replace(self, bump_travel_m=math.inf, rebound_travel_m=math.inf)

    def describe_stops(self) -> str:
        """One phrase for reports: ``"stops at 9 cm bump / 9 cm rebound"`` or ``"no stops"``."""
        if not self.has_stops:
            return "no stops"

        def cm(x: float) -> str:
            return f"{100.0 * x:g} cm" if math.isfinite(x) else "none"

        return f"stops at {cm(self.bump_travel_m)} bump / {cm(self.rebound_travel_m)} rebound"

    @property
    def wheelbase_m(self) -> float:
        """Axle distance L1 + L2 [m]."""
        return self.l1_m + self.l2_m

    @property
    def m31_kg(self) -> float:
        """Share of the body mass statically on the front axle, m3*L2/(L1+L2) [kg]."""
        return self.m3_kg * self.l2_m / self.wheelbase_m

    @property
    def m32_kg(self) -> float:
        """Share of the body mass statically on the rear axle, m3*L1/(L1+L2) [kg]."""
        return self.m3_kg * self.l1_m / self.wheelbase_m

    @property
    def static_tyre_load_front_n(self) -> float:
        """Static front tyre load (m1 + m3,1)*g [N]."""
        return (self.m1_kg + self.m31_kg) * self.g_mps2

    @property
    def static_tyre_load_rear_n(self) -> float:
        """Static rear tyre load (m2 + m3,2)*g [N]."""
        return (self.m2_kg + self.m32_kg) * self.g_mps2

    def scaled(self, *, body_mass_factor: float = 1.0, tyre_stiffness_factor: float = 1.0) -> "VehicleParams":
        """Return a copy with body mass and pitch inertia, and tyre stiffness, scaled.

        Parameters
        ----------
        body_mass_factor : float
            Factor on ``m3_kg`` and ``i3_kgm2`` (e.g. 1.15 for the paper's +15 %).
        tyre_stiffness_factor : float
            Factor on ``kt_npm`` (e.g. 0.8 for -20 %).
        """
        b = real("body_mass_factor", body_mass_factor, ParameterError, where=" in scaled()")
        t = real("tyre_stiffness_factor", tyre_stiffness_factor, ParameterError, where=" in scaled()")
        _require(b > 0.0, "body_mass_factor", "> 0", b, "scaled()")
        _require(t > 0.0, "tyre_stiffness_factor", "> 0", t, "scaled()")
        return dataclasses.replace(self, m3_kg=self.m3_kg * b, i3_kgm2=self.i3_kgm2 * b,
                                   kt_npm=self.kt_npm * t)

    def with_current_range(self, i_min_a: float, i_max_a: float) -> "VehicleParams":
        """Return a copy whose damper has another current range [A]."""
        return dataclasses.replace(self, damper=self.damper.with_current_range(i_min_a, i_max_a))


#: Paper Table 1 with the default current range [0.3, 1.6] A and the default stops.
NOMINAL = VehicleParams()
#: The paper's model: NOMINAL without stops (variant ``no_stops``); the classifier's
#: transfer functions are calibrated on it.
NO_STOPS = NOMINAL.without_stops()

_DATA = resources.files("plant").joinpath("data")
_DAMPER_FIELDS = {f.name: f for f in dataclasses.fields(DamperParams)}
_VEHICLE_FIELDS = {f.name: f for f in dataclasses.fields(VehicleParams)}


def vehicle_params_from_mapping(data: Mapping[str, Any], *, source: str = "mapping",
                                base: VehicleParams = NOMINAL) -> VehicleParams:
    """Build validated VehicleParams from a mapping shaped like the TOML files.

    Parameters
    ----------
    data : Mapping
        Top-level keys are VehicleParams field names; ``damper`` is a mapping of
        DamperParams field names. Missing keys keep the value of ``base``.
    source : str
        Name used in error messages (e.g. the file path).
    base : VehicleParams
        Values for the keys the mapping leaves out.

    Raises
    ------
    ParameterError
        On an unknown key, a wrong type, a non-finite or an out-of-range value; the
        message names the key and the source.
    """
    try:
        return _vehicle_params(data, base)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


def _vehicle_params(data: Mapping[str, Any], base: VehicleParams) -> VehicleParams:
    if not isinstance(data, Mapping):
        raise ParameterError(f"vehicle parameters must be a table, got {type(data).__name__}")
    reject_unknown("", data, _VEHICLE_FIELDS, ParameterError)
    kwargs = dict(data)
    damper = base.damper
    if "damper" in kwargs:
        dtab = table("damper", kwargs.pop("damper"), ParameterError)
        reject_unknown("damper", dtab, _DAMPER_FIELDS, ParameterError)
        try:
            damper = dataclasses.replace(base.damper, **dict(dtab))
        except ParameterError as exc:
            raise ParameterError(f"damper.{exc}") from None
    if "unilateral_tyre" in kwargs and not isinstance(kwargs["unilateral_tyre"], bool):
        raise ParameterError(f"unilateral_tyre must be true or false, got {kwargs['unilateral_tyre']!r}")
    return dataclasses.replace(base, damper=damper, **kwargs)


def load_vehicle_params(path: str | Path, *, base: VehicleParams = NOMINAL) -> VehicleParams:
    """Load a TOML variant file (keys = field names, ``[damper]`` table) into VehicleParams.

    Raises
    ------
    ParameterError
        Unknown keys, wrong types, non-finite or out-of-range values, or invalid TOML.
    OSError
        The file cannot be read.
    """
    p = Path(path)
    return vehicle_params_from_mapping(read_toml(p), source=str(p), base=base)


def read_toml(path: str | Path) -> dict:
    """The plant's one TOML reader: a mapping, or a ParameterError naming the file.

    Raises
    ------
    ParameterError
        Invalid TOML or text that is not UTF-8.
    OSError
        The file cannot be read.
    """
    p = Path(path)
    with p.open("rb") as fh:
        try:
            return tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"{p}: invalid TOML: {exc}") from None
        except UnicodeDecodeError as exc:  # tomllib decodes the bytes itself: not UTF-8 text
            raise ParameterError(f"{p}: invalid TOML: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except RecursionError:  # tomllib parses nested arrays and tables recursively
            raise ParameterError(f"{p}: invalid TOML: nested too deeply") from None


def builtin_variant_names() -> list[str]:
    """Names of the vehicle parameter files shipped in ``plant/data`` (without ``.toml``).

    ``*_scenario.toml`` files in the same folder are scenarios, not vehicles, and are skipped.
    """
    return sorted(r.name[:-5] for r in _DATA.iterdir()
                  if r.name.endswith(".toml") and not r.name.endswith("_scenario.toml"))


def load_builtin_variant(name: str) -> VehicleParams:
    """Load a shipped variant by name, e.g. ``"nominal"``, ``"no_stops"``, ``"wide_current"``."""
    names = builtin_variant_names()
    if name not in names:
        raise ParameterError(f"unknown vehicle variant {name!r} (known: {', '.join(names)})")
    with resources.as_file(_DATA / f"{name}.toml") as p:
        return load_vehicle_params(p)
