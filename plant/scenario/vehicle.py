"""The vehicle of a scenario: its parameter file, uncertainty and current range applied."""

from __future__ import annotations

from typing import TYPE_CHECKING

from plant.errors import ParameterError
from plant.scenario.definition import Scenario

if TYPE_CHECKING:
    from plant.params import VehicleParams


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
