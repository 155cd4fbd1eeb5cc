"""Road profiles: the first-order process generated once in space on a uniform grid.

The exact discrete form on a grid of step ``ds`` is
``q[k+1] = phi*q[k] + rho*sqrt(1 - phi**2)*xi[k]`` with ``phi = exp(-alpha*ds)``; at constant
speed with ``ds = v*dt`` it is term by term the temporal exact discrete form
``phi = exp(-alpha*v*dt)``. The same segments, seed and ``ds_m`` give a bit-identical profile.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np

from dbc.validate import positive
from plant.errors import ParameterError
from plant.road.iso import ALPHA_1PM
from plant.road.segments import RoadSegment, _check_segments

#: Default lead-in behind x = 0, m: room for the rear axle (wheelbase 2.4 m) and for
#: integrator stages that look slightly ahead of or behind a sample.
DEFAULT_LEAD_IN_M = 10.0
#: Default spatial step, m (1 kHz at 36 km/h; linear interpolation error < 1e-4 of rms in
#: the ISO band, whose highest frequency 2.83 cycles/m has a 35 cm wavelength).
DEFAULT_DS_M = 0.01

# Positions this close to a grid point (in units of ds) are taken as on it, so that the
# rear axle, one whole number of steps behind the front one, reads exactly the front's
# sample instead of a 1e-12 blend of two neighbours.
_GRID_SNAP = 1e-9


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, Integral) or int(seed) < 0:
        raise ParameterError(f"seed must be an int >= 0, got {seed!r}")
    return int(seed)


@dataclass(frozen=True, eq=False)
class RoadProfile:
    """A generated road: heights on a uniform grid ``x_k = x_start_m + k*ds_m``.

    The road proper runs from ``x = 0`` to ``total_length_m``; the grid starts
    ``lead_in_m`` before 0 (the lead-in continues the first segment) so that the rear axle
    has road under it at the start. Build it with :func:`generate_road_profile`.

    Attributes
    ----------
    segments : tuple of RoadSegment
        The segments, in driving order, starting at x = 0.
    q_m : ndarray
        Road heights at the grid points, m (read-only).
    x_start_m : float
        Position of ``q_m[0]``, m (``-lead_in_m``, rounded to whole steps).
    ds_m : float
        Grid step, m.
    alpha_1pm : float
        Spatial corner of the first-order model used, 1/m.
    seed : int
        Seed of the draws.
    """

    segments: tuple[RoadSegment, ...]
    q_m: np.ndarray
    x_start_m: float
    ds_m: float
    alpha_1pm: float
    seed: int
    _starts_m: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.q_m.setflags(write=False)
        starts = np.concatenate(([0.0], np.cumsum([s.length_m for s in self.segments])[:-1]))
        starts.setflags(write=False)
        object.__setattr__(self, "_starts_m", starts)

    @property
    def total_length_m(self) -> float:
        """Length of the road proper (sum of the segment lengths), m."""
        return float(sum(s.length_m for s in self.segments))

    @property
    def lead_in_m(self) -> float:
        """Road available behind x = 0, m."""
        return -self.x_start_m

    @property
    def x_end_m(self) -> float:
        """Position of the last grid point, m (>= total_length_m)."""
        return self.x_start_m + (self.q_m.size - 1) * self.ds_m

    @property
    def x_m(self) -> np.ndarray:
        """Grid positions, m."""
        return self.x_start_m + np.arange(self.q_m.size) * self.ds_m

    @property
    def segment_starts_m(self) -> np.ndarray:
        """Start position of each segment, m (the first is 0)."""
        return self._starts_m

    def _grid_position(self, x_m: np.ndarray) -> np.ndarray:
        pos = (x_m - self.x_start_m) / self.ds_m
        last = self.q_m.size - 1
        nearest = np.rint(pos)
        pos = np.where(np.abs(pos - nearest) <= _GRID_SNAP * np.maximum(1.0, np.abs(pos)), nearest, pos)
        if pos.size and (not np.all(np.isfinite(pos)) or pos.min() < 0.0 or pos.max() > last):
            bad = x_m[~np.isfinite(pos) | (pos < 0.0) | (pos > last)].ravel()[0]
            raise ParameterError(
                f"x_m must lie on the profile [{self.x_start_m:.6g}, {self.x_end_m:.6g}] m, "
                f"got {bad!r} (lengthen the road or its lead_in_m)")
        return pos

    def q_at(self, x_m: float | np.ndarray) -> float | np.ndarray:
        """Road height at positions, by linear interpolation of the grid.

        Parameters
        ----------
        x_m : float or ndarray
            Positions along the road, m, within ``[x_start_m, x_end_m]``.

        Returns
        -------
        float or ndarray
            Heights, m, of the shape of ``x_m`` (a float for a scalar).
        """
        if isinstance(x_m, (float, int)) and not isinstance(x_m, bool):
            return self._q_at_scalar(float(x_m))
        x = np.asarray(x_m, dtype=float)
        pos = self._grid_position(x)
        k = np.minimum(np.floor(pos).astype(np.int64), self.q_m.size - 2)
        frac = pos - k
        # On a grid point frac is 0 (or 1 at the last point), which returns the sample itself.
        q = self.q_m[k] * (1.0 - frac) + self.q_m[k + 1] * frac
        return float(q) if q.ndim == 0 else q

    def _q_at_scalar(self, x_m: float) -> float:
        # Same arithmetic as the array path, without numpy's per-call overhead, for
        # steppers that ask for one position at a time.
        pos = (x_m - self.x_start_m) / self.ds_m
        nearest = round(pos) if math.isfinite(pos) else pos
        if abs(pos - nearest) <= _GRID_SNAP * max(1.0, abs(pos)):
            pos = float(nearest)
        last = self.q_m.size - 1
        if not 0.0 <= pos <= last:
            raise ParameterError(
                f"x_m must lie on the profile [{self.x_start_m:.6g}, {self.x_end_m:.6g}] m, "
                f"got {x_m!r} (lengthen the road or its lead_in_m)")
        k = min(int(pos), last - 1)
        frac = pos - k
        return float(self.q_m[k] * (1.0 - frac) + self.q_m[k + 1] * frac)

    def segment_at(self, x_m: float | np.ndarray) -> int | np.ndarray:
        """Index into :attr:`segments` of the segment at positions (the lead-in is segment 0).

        A position on a boundary belongs to the segment that starts there; positions past
        the end belong to the last segment.
        """
        x = np.asarray(x_m, dtype=float)
        if not np.all(np.isfinite(x)):
            raise ParameterError(f"x_m must be finite, got {x_m!r}")
        idx = np.clip(np.searchsorted(self._starts_m, x, side="right") - 1, 0, len(self.segments) - 1)
        return int(idx) if idx.ndim == 0 else idx.astype(np.int64)

    def gd_n0_m3_at(self, x_m: float | np.ndarray) -> float | np.ndarray:
        """True ``Gd(n0)`` of the road at positions, m^3."""
        table = np.array([s.effective_gd_n0_m3 for s in self.segments])
        out = table[self.segment_at(x_m)]
        return float(out) if np.ndim(out) == 0 else out

    def level_at(self, x_m: float | np.ndarray) -> int | np.ndarray:
        """True ISO level 0..7 (A..H) of the road at positions."""
        table = np.array([s.true_level for s in self.segments], dtype=np.int64)
        out = table[self.segment_at(x_m)]
        return int(out) if np.ndim(out) == 0 else out

    def rho_m_at(self, x_m: float | np.ndarray) -> float | np.ndarray:
        """Stationary rms height of the segment at positions, m."""
        table = np.array([s.rho_m(self.alpha_1pm) for s in self.segments])
        out = table[self.segment_at(x_m)]
        return float(out) if np.ndim(out) == 0 else out


def generate_road_profile(segments: Sequence[RoadSegment] | RoadSegment, seed: int,
                          ds_m: float = DEFAULT_DS_M, lead_in_m: float = DEFAULT_LEAD_IN_M,
                          alpha_1pm: float = ALPHA_1PM) -> RoadProfile:
    """Generate a road with the exact discrete first-order process in space.

    ``q[k+1] = phi*q[k] + rho_k*sqrt(1 - phi**2)*xi[k]`` with ``phi = exp(-alpha*ds)`` and
    ``rho_k`` the rho of the segment at the midpoint of the step; ``q`` at the start of the
    lead-in is drawn from the stationary distribution ``N(0, rho_0**2)`` of the first
    segment, so the road is stationary from its first sample (no start-up transient).

    Parameters
    ----------
    segments : sequence of RoadSegment or RoadSegment
        The road, in driving order, starting at x = 0.
    seed : int
        Seed of ``numpy.random.Generator(PCG64(seed))``, >= 0.
    ds_m : float
        Grid step, m, > 0 and at most ``1/alpha/10`` (so the grid resolves the process).
    lead_in_m : float
        Road behind x = 0, m, >= 0, rounded up to whole steps; it continues the first
        segment. The default 10 m covers the rear axle of the paper's car (2.4 m).
    alpha_1pm : float
        Spatial corner, 1/m.

    Returns
    -------
    RoadProfile
    """
    segs = _check_segments(segments)
    seed_i = _check_seed(seed)
    ds = positive("ds_m", ds_m, ParameterError)
    alpha = positive("alpha_1pm", alpha_1pm, ParameterError)
    if ds > 0.1 / alpha:
        raise ParameterError(f"ds_m must be <= 0.1/alpha_1pm = {0.1 / alpha:.4g} m, got {ds_m!r}")
    if isinstance(lead_in_m, bool) or not isinstance(lead_in_m, Real) \
            or not math.isfinite(float(lead_in_m)) or float(lead_in_m) < 0.0:
        raise ParameterError(f"lead_in_m must be finite and >= 0, got {lead_in_m!r}")

    total_m = sum(s.length_m for s in segs)
    n_lead = math.ceil(float(lead_in_m) / ds - _GRID_SNAP)
    n_road = math.ceil(total_m / ds - _GRID_SNAP)
    n_points = n_lead + n_road + 1
    x_start = -n_lead * ds

    starts = np.concatenate(([0.0], np.cumsum([s.length_m for s in segs])[:-1]))
    rho_table = np.array([s.rho_m(alpha) for s in segs])
    x_mid = x_start + (np.arange(n_points - 1) + 0.5) * ds
    seg_of_step = np.clip(np.searchsorted(starts, x_mid, side="right") - 1, 0, len(segs) - 1)

    phi = math.exp(-alpha * ds)
    gain = math.sqrt(-math.expm1(-2.0 * alpha * ds))  # sqrt(1 - phi**2) without cancellation
    rng = np.random.Generator(np.random.PCG64(seed_i))
    q0 = rho_table[0] * rng.standard_normal()
    xi = rng.standard_normal(n_points - 1)

    # q[k] = phi*q[k-1] + u[k-1]: a one-pole recursive filter fed with q0 then the shocks.
    drive = np.empty(n_points)
    drive[0] = q0
    drive[1:] = rho_table[seg_of_step] * gain * xi
    q = one_pole(drive, phi)
    return RoadProfile(segments=segs, q_m=q, x_start_m=x_start, ds_m=ds, alpha_1pm=alpha, seed=seed_i)


def one_pole(drive: np.ndarray, phi: float) -> np.ndarray:
    """``q[k] = drive[k] + phi * q[k-1]`` from rest: ``scipy.signal.lfilter([1], [1, -phi], drive)``.

    lfilter's own arithmetic (direct form II transposed: ``y = x * b0 + z``, then
    ``z = x * b1 - y * a1`` with ``b = (1, 0)``, ``a1 = -phi``), so the floats are the same, signed
    zeros included (tests/unit/test_road_profile_filter.py checks it against scipy bit for
    bit). Written out because ``scipy.signal`` takes 0.5-2 s to import and every plant start
    generates a road.
    """
    a1 = -phi
    z = 0.0
    out = []
    append = out.append
    for x in drive.tolist():
        y = x * 1.0 + z
        z = x * 0.0 - y * a1
        append(y)
    return np.array(out, dtype=float)
