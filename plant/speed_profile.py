"""Vehicle speed over time and the distance it covers, in m/s and m.

The paper writes its road model with "v in km/h"; that is a unit slip (docs/model.md#shaping-filter):
every speed in cdc-sil is in m/s, and :func:`kmh_to_mps` converts scenario inputs. A speed
profile maps simulated time to the front-axle position ``x(t) = integral_0^t v dt`` along the
road (x = 0 at t = 0), which :func:`plant.road.axle_inputs` turns into road inputs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Real

import numpy as np

from plant.errors import ParameterError

_KMH_PER_MPS = 3.6


def kmh_to_mps(v_kmh: float | np.ndarray) -> float | np.ndarray:
    """Convert km/h to m/s (``v / 3.6``)."""
    return np.asarray(v_kmh, dtype=float) / _KMH_PER_MPS if isinstance(v_kmh, np.ndarray) \
        else float(v_kmh) / _KMH_PER_MPS


def mps_to_kmh(v_mps: float | np.ndarray) -> float | np.ndarray:
    """Convert m/s to km/h (``v * 3.6``)."""
    return np.asarray(v_mps, dtype=float) * _KMH_PER_MPS if isinstance(v_mps, np.ndarray) \
        else float(v_mps) * _KMH_PER_MPS


def _check_speed(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ParameterError(f"{name} must be a finite number >= 0 (m/s), got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0.0:
        raise ParameterError(f"{name} must be finite and >= 0 (m/s), got {value!r}")
    return v


def _as_times(t_s: float | np.ndarray) -> np.ndarray:
    t = np.asarray(t_s, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ParameterError(f"t_s must be finite, got {t_s!r}")
    return t


def _out(a: np.ndarray) -> float | np.ndarray:
    return float(a) if a.ndim == 0 else a


@dataclass(frozen=True)
class ConstantSpeed:
    """Constant speed ``v_mps`` (m/s, finite, >= 0); ``x(t) = v*t``."""

    v_mps: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "v_mps", _check_speed(self.v_mps, "v_mps"))

    def speed_mps(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Speed at times ``t_s`` (s), m/s."""
        t = _as_times(t_s)
        return _out(np.full(t.shape, self.v_mps))

    def positions_m(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Front-axle position at times ``t_s`` (s), m, with x(0) = 0."""
        return _out(self.v_mps * _as_times(t_s))

    def time_at_position_s(self, x_m: float | np.ndarray) -> float | np.ndarray:
        """Time at which the front axle reaches ``x_m`` (m), s; needs ``v_mps > 0``."""
        if self.v_mps == 0.0:
            raise ParameterError("v_mps must be > 0 to reach a position, got 0.0")
        x = np.asarray(x_m, dtype=float)
        return _out(x / self.v_mps)


@dataclass(frozen=True)
class PiecewiseLinearSpeed:
    """Speed linear in time between knots ``points = [(t_s, v_mps), ...]``.

    Times strictly increasing and finite, speeds finite and >= 0 (m/s). Before the first
    knot the speed is held at its first value, after the last at its last value. Positions
    are the exact integral of this speed (piecewise quadratic), with x(0) = 0.
    """

    points: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        pts = self.points
        if isinstance(pts, (str, bytes)) or not isinstance(pts, Sequence) or len(pts) == 0:
            raise ParameterError(f"points must be a non-empty sequence of (t_s, v_mps), got {pts!r}")
        clean: list[tuple[float, float]] = []
        for i, p in enumerate(pts):
            if isinstance(p, (str, bytes)) or not isinstance(p, Sequence) or len(p) != 2:
                raise ParameterError(f"points[{i}] must be a pair (t_s, v_mps), got {p!r}")
            t_raw, v_raw = p
            if isinstance(t_raw, bool) or not isinstance(t_raw, Real) or not math.isfinite(float(t_raw)):
                raise ParameterError(f"points[{i}].t_s must be finite, got {t_raw!r}")
            t = float(t_raw)
            v = _check_speed(v_raw, f"points[{i}].v_mps")
            if clean and t <= clean[-1][0]:
                raise ParameterError(
                    f"points[{i}].t_s must be > points[{i - 1}].t_s = {clean[-1][0]!r} "
                    f"(times strictly increasing), got {t_raw!r}")
            clean.append((t, v))
        object.__setattr__(self, "points", tuple(clean))
        t_k = np.array([p[0] for p in clean])
        v_k = np.array([p[1] for p in clean])
        # Distance from the first knot to each knot (trapezoids are exact for linear v).
        x_k = np.concatenate(([0.0], np.cumsum(0.5 * (v_k[1:] + v_k[:-1]) * np.diff(t_k))))
        for name, arr in (("_t_k", t_k), ("_v_k", v_k), ("_x_k", x_k)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "_x_at_zero", 0.0)
        object.__setattr__(self, "_x_at_zero", float(self._distance_from_first_knot(np.asarray(0.0))))

    def _distance_from_first_knot(self, t: np.ndarray) -> np.ndarray:
        t_k, v_k, x_k = self._t_k, self._v_k, self._x_k
        if t_k.size == 1:
            return v_k[0] * (t - t_k[0])
        i = np.clip(np.searchsorted(t_k, t, side="right") - 1, 0, t_k.size - 2)
        tau = np.clip(t - t_k[i], 0.0, t_k[i + 1] - t_k[i])
        slope = (v_k[i + 1] - v_k[i]) / (t_k[i + 1] - t_k[i])
        inside = x_k[i] + v_k[i] * tau + 0.5 * slope * tau**2
        before = v_k[0] * np.minimum(t - t_k[0], 0.0)
        after = v_k[-1] * np.maximum(t - t_k[-1], 0.0)
        return inside + before + after

    def speed_mps(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Speed at times ``t_s`` (s), m/s (held constant outside the knots)."""
        t = _as_times(t_s)
        return _out(np.interp(t, self._t_k, self._v_k))

    def positions_m(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Front-axle position at times ``t_s`` (s), m: the exact integral of the speed, x(0) = 0."""
        t = _as_times(t_s)
        return _out(self._distance_from_first_knot(t) - self._x_at_zero)

    def time_at_position_s(self, x_m: float | np.ndarray) -> float | np.ndarray:
        """Earliest time at which the front axle reaches ``x_m`` (m), s.

        Inverts the piecewise-quadratic position exactly. Positions the profile never reaches
        (a final speed of 0 short of them) raise :class:`ParameterError`.
        """
        x = np.asarray(x_m, dtype=float)
        if not np.all(np.isfinite(x)):
            raise ParameterError(f"x_m must be finite, got {x_m!r}")
        d = x + self._x_at_zero  # distance from the first knot
        t_k, v_k, x_k = self._t_k, self._v_k, self._x_k
        out = np.empty(d.shape)
        flat_d, flat_out = d.ravel(), out.ravel()
        for j, dj in enumerate(flat_d):
            if dj <= 0.0:
                if v_k[0] == 0.0:
                    if dj < 0.0:
                        raise ParameterError(f"x_m = {float(x.ravel()[j])!r} m lies before the reachable road")
                    flat_out[j] = t_k[0]
                else:
                    flat_out[j] = t_k[0] + dj / v_k[0]
                continue
            if dj > x_k[-1]:
                if v_k[-1] == 0.0:
                    raise ParameterError(
                        f"x_m = {float(x.ravel()[j])!r} m is never reached (final speed 0 m/s)")
                flat_out[j] = t_k[-1] + (dj - x_k[-1]) / v_k[-1]
                continue
            i = min(int(np.searchsorted(x_k, dj, side="left")) - 1, t_k.size - 2)
            i = max(i, 0)
            rem = dj - x_k[i]
            h = t_k[i + 1] - t_k[i]
            a = 0.5 * (v_k[i + 1] - v_k[i]) / h
            b = v_k[i]
            if abs(a) * h <= 1e-12 * max(b, 1e-300):
                tau = rem / b
            else:
                # Root of a*tau^2 + b*tau - rem = 0 in the stable form.
                tau = 2.0 * rem / (b + math.sqrt(max(b * b + 4.0 * a * rem, 0.0)))
            flat_out[j] = t_k[i] + min(max(tau, 0.0), h)
        return _out(out)
