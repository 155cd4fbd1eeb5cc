"""The paper's robustness grid (section 3, Tables 5 and 6): model uncertainty and sensor noise.

Body mass and pitch inertia are scaled together by 0 / +15 / +30 %, tyre stiffness by
0 / 20 / 40 % and the accelerometer noise is sigma = 0.05 or 0.2 m/s^2: 3 x 3 x 2 = 18 cases
per accelerometer location, 36 for the axle and the body sensor together. The paper writes
the tyre change as "+-20 %" and "+-40 %" with one case each, so the sign is a parameter
(``tyre_sign``): +1 (stiffer tyre) by default, -1 for a softer one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Sequence

from plant.errors import ParameterError
from plant.params import NOMINAL, VehicleParams

#: Body mass and inertia uncertainty levels of the paper [%], in the order of Table 5.
BODY_MASS_PCT = (30.0, 15.0, 0.0)
#: Tyre stiffness uncertainty magnitudes [%], in the order of Table 5.
TYRE_STIFFNESS_PCT = (40.0, 20.0, 0.0)
#: Accelerometer noise levels [m/s^2].
NOISE_SIGMA_MPS2 = (0.05, 0.2)
#: Accelerometer locations of Tables 5 (axle) and 6 (body, point P1 = centre of mass).
SENSOR_LOCATIONS = ("axle", "body")


@dataclass(frozen=True, kw_only=True)
class UncertaintyCase:
    """One case of the grid.

    Attributes
    ----------
    number : int
        Case number as in the paper's Tables 5/6 (1..18 per sensor location).
    sensor : str
        ``"axle"`` or ``"body"``.
    body_mass_pct : float
        Change of body mass and pitch inertia [%].
    tyre_stiffness_pct : float
        Signed change of tyre stiffness [%].
    noise_sigma_mps2 : float
        Accelerometer noise standard deviation [m/s^2].
    params : VehicleParams
        The scaled vehicle.
    """

    number: int
    sensor: str
    body_mass_pct: float
    tyre_stiffness_pct: float
    noise_sigma_mps2: float
    params: VehicleParams

    @property
    def label(self) -> str:
        """Short label, e.g. ``"axle #3: m+30% kt+20% sigma0.05"``."""
        return (f"{self.sensor} #{self.number}: m{self.body_mass_pct:+.0f}% "
                f"kt{self.tyre_stiffness_pct:+.0f}% sigma{self.noise_sigma_mps2:g}")


def scaled_params(body_mass_pct: float, tyre_stiffness_pct: float, base: VehicleParams = NOMINAL) -> VehicleParams:
    """``base`` with body mass and inertia changed by ``body_mass_pct`` and tyre stiffness by
    ``tyre_stiffness_pct`` (signed percentages; must stay above -100 %)."""
    for name, v in (("body_mass_pct", body_mass_pct), ("tyre_stiffness_pct", tyre_stiffness_pct)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not -100.0 < v < 1000.0:
            raise ParameterError(f"{name} must be a number in (-100, 1000) %, got {v!r}")
    return base.scaled(body_mass_factor=1.0 + body_mass_pct / 100.0,
                       tyre_stiffness_factor=1.0 + tyre_stiffness_pct / 100.0)


def paper_grid(sensors: Sequence[str] = SENSOR_LOCATIONS, tyre_sign: int = 1,
               base: VehicleParams = NOMINAL) -> Iterator[UncertaintyCase]:
    """Yield the paper's grid: 18 cases per sensor location, in the order of Table 5/6.

    Parameters
    ----------
    sensors : sequence of str
        Locations to include, ``("axle",)`` gives 18 cases, both give 36.
    tyre_sign : int
        +1 for stiffer, -1 for softer tyres (the paper's "+-").
    base : VehicleParams
        The nominal vehicle.
    """
    if tyre_sign not in (1, -1):
        raise ParameterError(f"tyre_sign must be +1 or -1, got {tyre_sign!r}")
    for s in sensors:
        if s not in SENSOR_LOCATIONS:
            raise ParameterError(f"sensors must be among {SENSOR_LOCATIONS}, got {s!r}")
    for sensor in sensors:
        number = 0
        for mass in BODY_MASS_PCT:
            for tyre in TYRE_STIFFNESS_PCT:
                params = scaled_params(mass, tyre_sign * tyre, base)
                for sigma in NOISE_SIGMA_MPS2:
                    number += 1
                    yield UncertaintyCase(number=number, sensor=sensor, body_mass_pct=mass,
                                          tyre_stiffness_pct=tyre_sign * tyre + 0.0,
                                          noise_sigma_mps2=sigma, params=params)
