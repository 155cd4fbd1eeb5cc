"""Road inputs under the axles: the profile read at the front and the rear wheel positions."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dbc.validate import positive
from plant.errors import ParameterError
from plant.road.iso import ALPHA_1PM
from plant.road.profile import _GRID_SNAP, RoadProfile, generate_road_profile
from plant.road.segments import RoadSegment, _check_segments


def axle_inputs(profile: RoadProfile, x_front_m: float | np.ndarray,
                wheelbase_m: float) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Front and rear road inputs for front-axle positions (same track).

    ``q2 = q(x_front - wheelbase)``: the rear wheel rolls over the same road one wheelbase
    later. At constant speed that is the front input delayed by ``wheelbase/v`` exactly; at
    varying speed it is still the physical input, where a fixed time delay would not be.

    Parameters
    ----------
    profile : RoadProfile
    x_front_m : float or ndarray
        Front-axle positions, m.
    wheelbase_m : float
        Distance front to rear axle (L1 + L2), m, > 0.

    Returns
    -------
    (q1_m, q2_m)
        Front and rear road heights, m, of the shape of ``x_front_m``.
    """
    if not isinstance(profile, RoadProfile):
        raise ParameterError(f"profile must be a RoadProfile, got {type(profile).__name__}")
    wheelbase = positive("wheelbase_m", wheelbase_m, ParameterError)
    x = np.asarray(x_front_m, dtype=float)
    return profile.q_at(x), profile.q_at(x - wheelbase)


def temporal_road_inputs(segments: Sequence[RoadSegment] | RoadSegment, v_mps: float,
                         dt_s: float, duration_s: float | None, seed: int,
                         wheelbase_m: float, alpha_1pm: float = ALPHA_1PM,
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Front and rear road inputs sampled in time at constant speed, for studies.

    The road is generated in space with ``ds = v*dt``, so the samples are exactly the
    temporal exact discrete process ``phi = exp(-alpha*v*dt)`` of docs/model.md#shaping-filter, and
    the rear input is the front one delayed by ``wheelbase/v`` (exactly whole samples when
    ``wheelbase/(v*dt)`` is an integer, linear interpolation of the same road otherwise).

    Parameters
    ----------
    segments : sequence of RoadSegment or RoadSegment
        The road from x = 0.
    v_mps : float
        Speed, m/s, > 0.
    dt_s : float
        Sample step, s, > 0.
    duration_s : float or None
        Time span, s; None drives the whole road. ``v*duration`` must fit on the road.
    seed : int
        Seed of the road draws.
    wheelbase_m : float
        L1 + L2, m, > 0 (the lead-in is made long enough for it).
    alpha_1pm : float
        Spatial corner, 1/m.

    Returns
    -------
    (t_s, q1_m, q2_m) : tuple of ndarray
        Times ``k*dt`` for k = 0..round(duration/dt), and the front and rear road heights, m.
    """
    v = positive("v_mps", v_mps, ParameterError)
    dt = positive("dt_s", dt_s, ParameterError)
    wheelbase = positive("wheelbase_m", wheelbase_m, ParameterError)
    segs = _check_segments(segments)
    alpha = positive("alpha_1pm", alpha_1pm, ParameterError)
    if v * dt > 0.1 / alpha:
        raise ParameterError(f"dt_s must be <= 0.1/(alpha_1pm*v_mps) = {0.1 / (alpha * v):.4g} s "
                             f"so the road grid resolves the process, got {dt_s!r}")
    total_m = sum(s.length_m for s in segs)
    if duration_s is None:
        n_steps = math.floor(total_m / (v * dt) + _GRID_SNAP)
    else:
        duration = positive("duration_s", duration_s, ParameterError)
        n_steps = round(duration / dt)
        if n_steps * dt * v > total_m * (1.0 + _GRID_SNAP):
            raise ParameterError(
                f"duration_s = {duration_s!r} s at v_mps = {v_mps!r} needs {n_steps * dt * v:.6g} m "
                f"of road, the segments give {total_m:.6g} m")
    profile = generate_road_profile(segs, seed, ds_m=v * dt, lead_in_m=wheelbase + 2.0 * v * dt,
                                    alpha_1pm=alpha_1pm)
    t = np.arange(n_steps + 1) * dt
    # Positions as whole grid steps times ds, so every front sample is a grid sample.
    x = np.arange(n_steps + 1) * profile.ds_m
    q1, q2 = axle_inputs(profile, x, wheelbase)
    return t, q1, q2


def sample_axle_inputs(profile: RoadProfile, speed_profile: object, t_s: float | np.ndarray,
                       wheelbase_m: float) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Front and rear road inputs at times ``t_s`` for a speed profile.

    ``q1(t) = q(x(t))`` and ``q2(t) = q(x(t) - wheelbase)`` with ``x(t)`` the front-axle
    position of ``speed_profile`` (any object with ``positions_m(t_s)``, e.g.
    :class:`plant.speed_profile.ConstantSpeed`). Precompute on the integrator's grid (and its
    half steps for RK4) rather than calling per step.
    """
    positions = getattr(speed_profile, "positions_m", None)
    if not callable(positions):
        raise ParameterError(
            f"speed_profile must have a positions_m(t_s) method, got {type(speed_profile).__name__}")
    return axle_inputs(profile, positions(t_s), wheelbase_m)
