"""ISO 8608 road profiles from the paper's first-order (Ornstein-Uhlenbeck) road model.

The paper (Eqs. 5-6) drives the road height with ``q' = -alpha*v*q + w`` in time. Written in
space (``dx = v dt``) the same process is ``dq/dx = -alpha*q + w_x`` and it does not depend on
the speed at all, so a road is generated once, in space, and sampled at the wheel positions
of any speed profile. Its exact discrete form on a grid of step ``ds`` is

    q[k+1] = phi*q[k] + rho*sqrt(1 - phi**2)*xi[k],   phi = exp(-alpha*ds),  xi ~ N(0, 1)

which, at constant speed with ``ds = v*dt``, is term by term the temporal exact discrete form
``phi = exp(-alpha*v*dt)`` of PHYSICS.md section 3. Its stationary variance is ``rho**2`` and
its one-sided spatial PSD is :func:`psd_first_order_m3`.

The roughness comes from the ISO 8608 class, never from the paper's Table 2 as printed (its
rho values are ten times too large, PHYSICS.md section 3): class ``K`` (A=0 .. H=7) has the
geometric-mean ``Gd_K(n0) = 16e-6 * 4**K m^3`` at ``n0 = 0.1 cycles/m`` and ``rho`` is chosen
so that the first-order PSD passes through ``Gd(n0)`` at ``n0`` (:func:`rho_m_from_gd`).

A road is a sequence of :class:`RoadSegment` (a class or an explicit ``Gd(n0)``, and a
length). ``rho`` changes at a segment boundary; the process variance then relaxes from the
old ``rho**2`` to the new one as ``exp(-2*alpha*s)`` (a distance constant of
``1/(2*alpha) = 4.5 m`` at the default alpha), as a real road changing surface does, and the
profile itself stays continuous.

Reproducibility: the draws come from ``numpy.random.Generator(PCG64(seed))`` in a fixed order
(the starting value, then one normal per grid step). The same segments, seed and ``ds_m``
give a bit-identical profile. A different ``ds_m`` gives a different realisation (the
random numbers are consumed per grid step), with the same statistics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np
import scipy.signal

from plant.errors import ParameterError

#: ISO 8608 reference spatial frequency, cycles/m.
N0_CYCLES_PER_M = 0.1
#: ISO 8608 waviness: ``Gd(n) = Gd(n0)*(n/n0)**-W`` for the ISO classes.
WAVINESS = 2.0
#: Paper's road characteristic parameter (Table 2), 1/m (in space, so v in m/s in time).
ALPHA_1PM = 0.111
#: Geometric-mean ``Gd(n0)`` of class A, m^3; each class up is four times rougher.
GD_CLASS_A_M3 = 16e-6
#: Number of ISO classes, A..H.
N_LEVELS = 8
#: Letters of the ISO classes, index = level.
LEVEL_NAMES = "ABCDEFGH"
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


# --------------------------------------------------------------------------- ISO classes


def _check_level(level: object, name: str = "level") -> int:
    """Return ``level`` as an int 0..7 (a letter 'A'..'H' is accepted), else raise."""
    if isinstance(level, str):
        letter = level.strip().upper()
        if len(letter) == 1 and letter in LEVEL_NAMES:
            return LEVEL_NAMES.index(letter)
        raise ParameterError(f"{name} must be an ISO class letter A..H or an int 0..7, got {level!r}")
    if isinstance(level, bool) or not isinstance(level, Integral):
        raise ParameterError(f"{name} must be an int 0..7 (A..H), got {level!r}")
    if not 0 <= int(level) < N_LEVELS:
        raise ParameterError(f"{name} must be in 0..7 (A..H), got {level!r}")
    return int(level)


def _check_positive(value: object, name: str) -> float:
    """Return ``value`` as a finite float > 0, else raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
    value_f = float(value)
    if not math.isfinite(value_f) or value_f <= 0.0:
        raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
    return value_f


def iso_gd_n0_m3(level: int | str) -> float:
    """Geometric-mean ISO 8608 displacement PSD of a class at ``n0 = 0.1`` cycles/m.

    Parameters
    ----------
    level : int or str
        ISO class, 0..7 for A..H (a letter is accepted).

    Returns
    -------
    float
        ``Gd(n0) = 16e-6 * 4**level``, m^3 (m^2 per cycle/m).
    """
    return GD_CLASS_A_M3 * 4.0 ** _check_level(level)


def class_bounds_gd_n0_m3(level: int | str) -> tuple[float, float]:
    """Lower (inclusive) and upper (exclusive) ``Gd(n0)`` of a class, m^3.

    The boundaries are the geometric midpoints between class centres, ``Gd_K/2`` and
    ``2*Gd_K``. ISO 8608 leaves A open below and H open above; here they get the same
    factor-of-two width so that :func:`draw_gd_in_class` has a finite range for every class.
    """
    centre = iso_gd_n0_m3(level)
    return centre / 2.0, centre * 2.0


# Upper boundaries of A..G (the lower boundaries of B..H): 32e-6, 128e-6, ...
_UPPER_BOUNDS_M3 = np.array([2.0 * GD_CLASS_A_M3 * 4.0**k for k in range(N_LEVELS - 1)])


def level_of_gd(gd_n0_m3: float | np.ndarray) -> int | np.ndarray:
    """ISO class of a ``Gd(n0)``: A below 32e-6 m^3, B below 128e-6, ..., H above.

    Parameters
    ----------
    gd_n0_m3 : float or ndarray
        Displacement PSD at ``n0 = 0.1`` cycles/m, m^3, finite and > 0.

    Returns
    -------
    int or ndarray of int
        Level 0..7 (A..H); a boundary value belongs to the rougher class.
    """
    gd = np.asarray(gd_n0_m3, dtype=float)
    if not np.all(np.isfinite(gd)) or np.any(gd <= 0.0):
        raise ParameterError(f"gd_n0_m3 must be finite and > 0, got {gd_n0_m3!r}")
    levels = np.searchsorted(_UPPER_BOUNDS_M3, gd, side="right")
    if levels.ndim == 0:
        return int(levels)
    return levels.astype(np.int64)


def rho_m_from_gd(gd_n0_m3: float, alpha_1pm: float = ALPHA_1PM) -> float:
    """Standard deviation ``rho`` of the first-order road whose PSD is ``Gd(n0)`` at ``n0``.

    ``rho = sqrt(Gd(n0)*(alpha**2 + (2*pi*n0)**2)/(4*alpha))``, the inverse of
    :func:`psd_first_order_m3` at ``n = n0``. Class A gives 3.83 mm, class C 15.3 mm (the
    paper's Table 2 divided by ten, within 3 %).

    Parameters
    ----------
    gd_n0_m3 : float
        Displacement PSD at ``n0 = 0.1`` cycles/m, m^3.
    alpha_1pm : float
        Spatial corner of the first-order model, 1/m.

    Returns
    -------
    float
        ``rho``, m (the stationary rms road height).
    """
    gd = _check_positive(gd_n0_m3, "gd_n0_m3")
    alpha = _check_positive(alpha_1pm, "alpha_1pm")
    return math.sqrt(gd * (alpha**2 + (2.0 * math.pi * N0_CYCLES_PER_M) ** 2) / (4.0 * alpha))


def psd_first_order_m3(n_cycles_per_m: float | np.ndarray, rho_m: float,
                       alpha_1pm: float = ALPHA_1PM) -> float | np.ndarray:
    """One-sided spatial PSD of the first-order road, ``4*rho**2*alpha/(alpha**2+(2*pi*n)**2)``.

    Parameters
    ----------
    n_cycles_per_m : float or ndarray
        Spatial frequency, cycles/m.
    rho_m : float
        Stationary rms road height, m.
    alpha_1pm : float
        Spatial corner, 1/m.

    Returns
    -------
    float or ndarray
        PSD, m^3 (m^2 per cycle/m); integrates to ``rho**2`` over ``n`` in [0, inf).
    """
    rho = _check_positive(rho_m, "rho_m")
    alpha = _check_positive(alpha_1pm, "alpha_1pm")
    n = np.asarray(n_cycles_per_m, dtype=float)
    psd = 4.0 * rho**2 * alpha / (alpha**2 + (2.0 * np.pi * n) ** 2)
    return float(psd) if psd.ndim == 0 else psd


def iso_psd_m3(n_cycles_per_m: float | np.ndarray, gd_n0_m3: float) -> float | np.ndarray:
    """ISO 8608 straight-line PSD ``Gd(n0)*(n/n0)**-2``, m^3, for comparison plots and tests."""
    gd = _check_positive(gd_n0_m3, "gd_n0_m3")
    n = np.asarray(n_cycles_per_m, dtype=float)
    psd = gd * (n / N0_CYCLES_PER_M) ** (-WAVINESS)
    return float(psd) if psd.ndim == 0 else psd


def draw_gd_in_class(level: int | str, rng: np.random.Generator) -> float:
    """Draw a ``Gd(n0)`` log-uniformly anywhere inside an ISO class.

    Tests and studies that only use class centres never see the class-boundary cases, where
    a classifier is most likely wrong; this covers the whole class.

    Parameters
    ----------
    level : int or str
        ISO class 0..7 (A..H).
    rng : numpy.random.Generator
        Source of the draw (one uniform).

    Returns
    -------
    float
        ``Gd(n0)`` in ``[Gd_K/2, 2*Gd_K)``, m^3; ``level_of_gd`` of it is ``level``.
    """
    level_i = _check_level(level)
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    lower, upper = class_bounds_gd_n0_m3(level_i)
    gd = lower * 4.0 ** rng.uniform(0.0, 1.0)
    # Rounding may land exactly on the exclusive upper boundary; stay inside the class.
    return min(gd, float(np.nextafter(upper, 0.0)))


# --------------------------------------------------------------------------- segments


@dataclass(frozen=True)
class RoadSegment:
    """A stretch of road of one roughness: an ISO class or an explicit ``Gd(n0)``.

    Parameters
    ----------
    length_m : float
        Length, m, finite and > 0.
    level : int or str, optional
        ISO class 0..7 (a letter 'A'..'H' is accepted and stored as its int); the segment
        then has the class's geometric-mean ``Gd(n0)``.
    gd_n0_m3 : float, optional
        Explicit displacement PSD at ``n0 = 0.1`` cycles/m, m^3 (e.g. from
        :func:`draw_gd_in_class`); its true level is :func:`level_of_gd` of it.

    Exactly one of ``level`` and ``gd_n0_m3`` is given.
    """

    length_m: float
    level: int | None = None
    gd_n0_m3: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "length_m", _check_positive(self.length_m, "length_m"))
        if (self.level is None) == (self.gd_n0_m3 is None):
            raise ParameterError(
                "exactly one of level and gd_n0_m3 must be given, got "
                f"level={self.level!r}, gd_n0_m3={self.gd_n0_m3!r}")
        if self.level is not None:
            object.__setattr__(self, "level", _check_level(self.level))
        else:
            object.__setattr__(self, "gd_n0_m3", _check_positive(self.gd_n0_m3, "gd_n0_m3"))

    @property
    def effective_gd_n0_m3(self) -> float:
        """``Gd(n0)`` of the segment, m^3 (the class centre when given by level)."""
        if self.gd_n0_m3 is not None:
            return self.gd_n0_m3
        return iso_gd_n0_m3(self.level)

    @property
    def true_level(self) -> int:
        """ISO class 0..7 of the segment (the truth a classifier is scored against)."""
        if self.level is not None:
            return self.level
        return level_of_gd(self.gd_n0_m3)

    def rho_m(self, alpha_1pm: float = ALPHA_1PM) -> float:
        """Stationary rms road height of the segment, m."""
        return rho_m_from_gd(self.effective_gd_n0_m3, alpha_1pm)


def _check_segments(segments: object) -> tuple[RoadSegment, ...]:
    if isinstance(segments, RoadSegment):
        return (segments,)
    if isinstance(segments, (str, bytes)) or not isinstance(segments, Sequence):
        raise ParameterError(f"segments must be a sequence of RoadSegment, got {type(segments).__name__}")
    if len(segments) == 0:
        raise ParameterError("segments must hold at least one RoadSegment, got none")
    for i, seg in enumerate(segments):
        if not isinstance(seg, RoadSegment):
            raise ParameterError(f"segments[{i}] must be a RoadSegment, got {type(seg).__name__}")
    return tuple(segments)


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, Integral) or int(seed) < 0:
        raise ParameterError(f"seed must be an int >= 0, got {seed!r}")
    return int(seed)


# --------------------------------------------------------------------------- profile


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
    ds = _check_positive(ds_m, "ds_m")
    alpha = _check_positive(alpha_1pm, "alpha_1pm")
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
    q = scipy.signal.lfilter([1.0], [1.0, -phi], drive)
    return RoadProfile(segments=segs, q_m=q, x_start_m=x_start, ds_m=ds, alpha_1pm=alpha, seed=seed_i)


def welch_gd_n0_m3(q_m: np.ndarray, ds_m: float, band_cycles_per_m: tuple[float, float] = (0.05, 1.0),
                   segment_m: float = 100.0) -> tuple[float, float]:
    """Reference estimate of ``Gd(n0)`` of a road profile, for checks and studies.

    A Hann-windowed Welch PSD (50 % overlap, segments of ``segment_m``) and an ordinary
    least-squares line through ``log10 PSD`` against ``log10 n`` over the band, read at
    ``n0``. Welch averaging makes the log bias of single periodogram bins negligible (less
    than 0.005 decades with a 10 km road). For the first-order model the line through the
    exact PSD over 0.05..1 cycles/m reads 0.9985 Gd(n0) at n0 (-0.0007 decades).

    Parameters
    ----------
    q_m : ndarray
        Heights on a uniform grid, m.
    ds_m : float
        Grid step, m.
    band_cycles_per_m : (float, float)
        Fit band, cycles/m.
    segment_m : float
        Welch segment length, m (sets the resolution 1/segment_m cycles/m).

    Returns
    -------
    (gd_n0_m3, slope)
        The estimate, m^3, and the fitted log-log slope (-2 for an ISO road).
    """
    ds = _check_positive(ds_m, "ds_m")
    seg = _check_positive(segment_m, "segment_m")
    q = np.asarray(q_m, dtype=float)
    nperseg = int(round(seg / ds))
    if q.ndim != 1 or nperseg < 8 or q.size < nperseg:
        raise ParameterError(f"q_m must be 1-D and at least segment_m/ds_m = {nperseg} samples, "
                             f"got shape {q.shape}")
    lo, hi = (float(b) for b in band_cycles_per_m)
    n, psd = scipy.signal.welch(q, fs=1.0 / ds, window="hann", nperseg=nperseg)
    band = (n >= lo) & (n <= hi)
    if np.count_nonzero(band) < 3 or not np.all(psd[band] > 0.0):
        raise ParameterError(f"band_cycles_per_m {band_cycles_per_m!r} holds fewer than 3 PSD bins")
    slope, offset = np.polyfit(np.log10(n[band]), np.log10(psd[band]), 1)
    return float(10.0 ** (slope * math.log10(N0_CYCLES_PER_M) + offset)), float(slope)


# --------------------------------------------------------------------------- axle inputs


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
    wheelbase = _check_positive(wheelbase_m, "wheelbase_m")
    x = np.asarray(x_front_m, dtype=float)
    return profile.q_at(x), profile.q_at(x - wheelbase)


def temporal_road_inputs(segments: Sequence[RoadSegment] | RoadSegment, v_mps: float,
                         dt_s: float, duration_s: float | None, seed: int,
                         wheelbase_m: float, alpha_1pm: float = ALPHA_1PM,
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Front and rear road inputs sampled in time at constant speed, for studies.

    The road is generated in space with ``ds = v*dt``, so the samples are exactly the
    temporal exact discrete process ``phi = exp(-alpha*v*dt)`` of PHYSICS.md section 3, and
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
    v = _check_positive(v_mps, "v_mps")
    dt = _check_positive(dt_s, "dt_s")
    wheelbase = _check_positive(wheelbase_m, "wheelbase_m")
    segs = _check_segments(segments)
    alpha = _check_positive(alpha_1pm, "alpha_1pm")
    if v * dt > 0.1 / alpha:
        raise ParameterError(f"dt_s must be <= 0.1/(alpha_1pm*v_mps) = {0.1 / (alpha * v):.4g} s "
                             f"so the road grid resolves the process, got {dt_s!r}")
    total_m = sum(s.length_m for s in segs)
    if duration_s is None:
        n_steps = math.floor(total_m / (v * dt) + _GRID_SNAP)
    else:
        duration = _check_positive(duration_s, "duration_s")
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
