"""The speed of a scenario as time breakpoints ``[(t_s, v_mps)]``, linear in between.

:func:`check_points` validates a profile as the scenario file gives it (messages name the
key); :func:`segment_speed_points` builds one from per-segment speeds. The kinematics (speed,
distance and time along the profile) are :class:`plant.speed_profile.PiecewiseLinearSpeed`,
the plant's one speed model (:attr:`plant.scenario.Scenario.speed_profile`).
"""

from __future__ import annotations

from typing import Any

from dbc.validate import non_negative
from plant.errors import ParameterError
from plant.scenario.parts import RoadSegmentSpec


def check_points(key: str, points: Any) -> tuple[tuple[float, float], ...]:
    """``points`` as ``((t_s, v), ...)`` from t = 0, times strictly increasing, all >= 0."""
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
