"""The 4-DOF nonlinear half-car about static equilibrium (docs/model.md#half-car, paper Eq. 1).

State vector order (last axis): ``[y3_m, th_rad, y1_m, y2_m, y3_mps, th_radps, y1_mps,
y2_mps]`` with y positive up and th positive nose up (the front body point is
``y3 + L1*th``). Everything is vectorised over a leading case axis: parameters become
per-case arrays (:class:`CaseParams`), so one call evaluates many vehicles at once.

Equations of motion::

    d_i  = y3_i - y_i,  V_i = y3_i' - y_i',  F_i = Fs(d_i) + Fd(i_i, V_i) + Fstop(d_i)
    m3*y3''  = -F_1 - F_2
    I3*th''  = -L1*F_1 + L2*F_2
    m_i*y_i'' = F_i + T_i,   T_i = N_i - N_static,i  (tyre force about static, -Kt*(y_i - q_i))
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike

from plant.damper import cdc_force_n
from plant.errors import ParameterError
from plant.params import DamperParams, VehicleParams
from plant.suspension import on_stop, spring_force_n, stop_ramp_m, tyre_dynamic_force_n

STATE_NAMES = ("y3_m", "th_rad", "y1_m", "y2_m", "y3_mps", "th_radps", "y1_mps", "y2_mps")
N_STATES = len(STATE_NAMES)


@dataclass(frozen=True)
class DamperArrays:
    """DamperParams with one value per case (arrays of shape ``(n_cases,)``).

    It has the attribute names of :class:`plant.params.DamperParams`, so the array
    functions of :mod:`plant.damper` accept it unchanged.
    """

    a0p_n: np.ndarray
    a1p_n_per_a: np.ndarray
    b0p: np.ndarray
    v0p_mps: np.ndarray
    a0m_n: np.ndarray
    a1m_n_per_a: np.ndarray
    b0m: np.ndarray
    v0m_mps: np.ndarray
    i_min_a: np.ndarray
    i_max_a: np.ndarray


@dataclass(frozen=True)
class CaseParams:
    """VehicleParams of ``n_cases`` cases as arrays of shape ``(n_cases,)``.

    Build it with :meth:`from_params`; the field names are those of VehicleParams plus
    the derived static tyre loads.
    """

    n_cases: int
    params: tuple[VehicleParams, ...]
    m3_kg: np.ndarray
    m1_kg: np.ndarray
    m2_kg: np.ndarray
    l1_m: np.ndarray
    l2_m: np.ndarray
    i3_kgm2: np.ndarray
    kt_npm: np.ndarray
    ks_npm: np.ndarray
    delta_1pm2: np.ndarray
    unilateral_tyre: np.ndarray
    static_load_front_n: np.ndarray
    static_load_rear_n: np.ndarray
    damper: DamperArrays
    any_unilateral: bool
    bump_travel_m: np.ndarray
    rebound_travel_m: np.ndarray
    stop_stiffness_npm: np.ndarray
    stop_onset_m: np.ndarray
    any_stops: bool
    #: the shortest bump and rebound travel of the batch [m] (inf: no such stop in any case)
    min_bump_travel_m: float
    min_rebound_travel_m: float

    @classmethod
    def from_params(cls, params: VehicleParams | Sequence[VehicleParams], n_cases: int | None = None) -> "CaseParams":
        """Stack one VehicleParams (broadcast to ``n_cases``) or one per case.

        Raises
        ------
        ParameterError
            If the sequence length disagrees with ``n_cases`` or an item is not a
            VehicleParams.
        """
        if isinstance(params, VehicleParams):
            n = 1 if n_cases is None else int(n_cases)
            plist = (params,) * n
        else:
            plist = tuple(params)
            if n_cases is not None and len(plist) != n_cases:
                raise ParameterError(f"params has {len(plist)} cases, expected n_cases={n_cases}")
        if not plist:
            raise ParameterError("params must hold at least one case")
        for k, p in enumerate(plist):
            if not isinstance(p, VehicleParams):
                raise ParameterError(f"params[{k}] must be a VehicleParams, got {type(p).__name__}")

        def col(name: str, src=plist) -> np.ndarray:
            return np.array([getattr(p, name) for p in src], dtype=float)

        dampers = [p.damper for p in plist]
        damper = DamperArrays(**{f.name: col(f.name, dampers) for f in dataclasses.fields(DamperParams)})
        uni = np.array([p.unilateral_tyre for p in plist], dtype=bool)
        return cls(
            n_cases=len(plist), params=plist,
            m3_kg=col("m3_kg"), m1_kg=col("m1_kg"), m2_kg=col("m2_kg"), l1_m=col("l1_m"), l2_m=col("l2_m"),
            i3_kgm2=col("i3_kgm2"), kt_npm=col("kt_npm"), ks_npm=col("ks_npm"), delta_1pm2=col("delta_1pm2"),
            unilateral_tyre=uni, static_load_front_n=col("static_tyre_load_front_n"),
            static_load_rear_n=col("static_tyre_load_rear_n"), damper=damper, any_unilateral=bool(uni.any()),
            bump_travel_m=col("bump_travel_m"), rebound_travel_m=col("rebound_travel_m"),
            stop_stiffness_npm=col("stop_stiffness_npm"), stop_onset_m=col("stop_onset_m"),
            any_stops=any(p.has_stops for p in plist),
            min_bump_travel_m=min(p.bump_travel_m for p in plist),
            min_rebound_travel_m=min(p.rebound_travel_m for p in plist),
        )


def take_cases(cp: CaseParams, idx: Sequence[int] | np.ndarray) -> CaseParams:
    """The sub-batch of ``cp`` with the cases ``idx`` (in that order)."""
    ix = np.asarray(idx, dtype=np.int64)
    arrays = {f.name: getattr(cp, f.name)[ix] for f in dataclasses.fields(cp)
              if isinstance(getattr(cp, f.name), np.ndarray)}
    damper = DamperArrays(**{f.name: getattr(cp.damper, f.name)[ix] for f in dataclasses.fields(DamperArrays)})
    uni = arrays["unilateral_tyre"]
    params = tuple(cp.params[k] for k in ix.tolist())
    return dataclasses.replace(cp, n_cases=int(ix.size), params=params, damper=damper,
                               any_unilateral=bool(uni.any()), any_stops=any(p.has_stops for p in params),
                               min_bump_travel_m=min(p.bump_travel_m for p in params),
                               min_rebound_travel_m=min(p.rebound_travel_m for p in params), **arrays)


def equilibrium_state(q1_m: ArrayLike, q2_m: ArrayLike, cp: CaseParams) -> np.ndarray:
    """Static equilibrium on the road: ``y_i = q_i``, ``d_i = 0``, zero velocities.

    Returns
    -------
    numpy.ndarray
        States of shape ``(n_cases, 8)``.
    """
    q1 = np.broadcast_to(np.asarray(q1_m, dtype=float), (cp.n_cases,))
    q2 = np.broadcast_to(np.asarray(q2_m, dtype=float), (cp.n_cases,))
    lsum = cp.l1_m + cp.l2_m
    x = np.zeros((cp.n_cases, N_STATES))
    x[:, 0] = (cp.l2_m * q1 + cp.l1_m * q2) / lsum
    x[:, 1] = (q1 - q2) / lsum
    x[:, 2] = q1
    x[:, 3] = q2
    return x


def _tyre_force(y, q, kt, static_n, cp: CaseParams):
    # The all-bilateral batch (the usual one) skips the per-case select.
    if cp.any_unilateral:
        return tyre_dynamic_force_n(y, q, kt, static_n, cp.unilateral_tyre)
    return -kt * (y - q)


def _stop_force(d: np.ndarray, cp: CaseParams) -> np.ndarray | None:
    """:func:`plant.suspension.stop_force_n` of ``d``, or None when no case is on a stop (the
    usual case: adding nothing keeps the stop-free arithmetic and costs two reductions)."""
    if d.max() <= cp.min_rebound_travel_m and d.min() >= -cp.min_bump_travel_m:
        return None
    return cp.stop_stiffness_npm * (stop_ramp_m(d - cp.rebound_travel_m, cp.stop_onset_m)
                                    - stop_ramp_m(-cp.bump_travel_m - d, cp.stop_onset_m))


def derivatives(x: np.ndarray, q1_m: np.ndarray, q2_m: np.ndarray, i1_a: np.ndarray, i2_a: np.ndarray,
                cp: CaseParams) -> np.ndarray:
    """Time derivative of the state, shape ``(n_cases, 8)``; accelerations in columns 4..7.

    Parameters
    ----------
    x : numpy.ndarray
        States ``(n_cases, 8)`` (order :data:`STATE_NAMES`).
    q1_m, q2_m : numpy.ndarray
        Road heights under the front and rear wheel [m], shape ``(n_cases,)``.
    i1_a, i2_a : numpy.ndarray
        Front and rear damper currents [A], shape ``(n_cases,)``.
    cp : CaseParams
    """
    y3, th, y1, y2, v3, w, v1, v2 = x.T
    l1, l2 = cp.l1_m, cp.l2_m
    d1 = y3 + l1 * th - y1
    d2 = y3 - l2 * th - y2
    f1 = spring_force_n(d1, cp.ks_npm, cp.delta_1pm2) + cdc_force_n(i1_a, v3 + l1 * w - v1, cp.damper)
    f2 = spring_force_n(d2, cp.ks_npm, cp.delta_1pm2) + cdc_force_n(i2_a, v3 - l2 * w - v2, cp.damper)
    # a batch without stops skips them (and so keeps the stop-free model's arithmetic)
    if cp.any_stops:
        fs1, fs2 = _stop_force(d1, cp), _stop_force(d2, cp)
        if fs1 is not None:
            f1 = f1 + fs1
        if fs2 is not None:
            f2 = f2 + fs2
    out = np.empty_like(x)
    out[:, 0] = v3
    out[:, 1] = w
    out[:, 2] = v1
    out[:, 3] = v2
    out[:, 4] = -(f1 + f2) / cp.m3_kg
    out[:, 5] = (l2 * f2 - l1 * f1) / cp.i3_kgm2
    out[:, 6] = (f1 + _tyre_force(y1, q1_m, cp.kt_npm, cp.static_load_front_n, cp)) / cp.m1_kg
    out[:, 7] = (f2 + _tyre_force(y2, q2_m, cp.kt_npm, cp.static_load_rear_n, cp)) / cp.m2_kg
    return out


class Outputs(NamedTuple):
    """Measured quantities at one instant, each of shape ``(n_cases,)``."""

    acc_y3_mps2: np.ndarray
    acc_th_radps2: np.ndarray
    acc_y1_mps2: np.ndarray
    acc_y2_mps2: np.ndarray
    acc_body_front_mps2: np.ndarray
    acc_body_rear_mps2: np.ndarray
    d1_m: np.ndarray
    d2_m: np.ndarray
    damper_force_front_n: np.ndarray
    damper_force_rear_n: np.ndarray
    tyre_load_front_n: np.ndarray
    tyre_load_rear_n: np.ndarray
    lift_off_front: np.ndarray
    lift_off_rear: np.ndarray
    stop_force_front_n: np.ndarray
    stop_force_rear_n: np.ndarray
    on_stop_front: np.ndarray
    on_stop_rear: np.ndarray


def outputs(x: np.ndarray, q1_m: np.ndarray, q2_m: np.ndarray, i1_a: np.ndarray, i2_a: np.ndarray,
            cp: CaseParams) -> Outputs:
    """Accelerations (from the equations of motion), deflections, forces and tyre loads.

    The body-corner accelerations are ``y3'' + L1*th''`` (front) and ``y3'' - L2*th''``
    (rear). A bilateral tyre reports a negative load when it would lift off; a
    unilateral tyre reports ``max(0, N)``; ``lift_off_*`` is true in both cases.
    ``on_stop_*`` is true beyond the free travel, and ``stop_force_*_n`` is the stop's force
    (part of the suspension force, 0 within the travel).

    ``x`` may carry extra leading axes (e.g. ``(n_times, n_cases, 8)``, with the road and
    currents ``(n_times, n_cases)``): the per-case parameters broadcast over them.
    """
    y3, th, y1, y2, v3, w, v1, v2 = (x[..., j] for j in range(8))
    l1, l2 = cp.l1_m, cp.l2_m
    d1 = y3 + l1 * th - y1
    d2 = y3 - l2 * th - y2
    fd1 = cdc_force_n(i1_a, v3 + l1 * w - v1, cp.damper)
    fd2 = cdc_force_n(i2_a, v3 - l2 * w - v2, cp.damper)
    f1 = spring_force_n(d1, cp.ks_npm, cp.delta_1pm2) + fd1
    f2 = spring_force_n(d2, cp.ks_npm, cp.delta_1pm2) + fd2
    fs1 = fs2 = None
    if cp.any_stops:
        fs1, fs2 = _stop_force(d1, cp), _stop_force(d2, cp)
        if fs1 is not None:
            f1 = f1 + fs1
        if fs2 is not None:
            f2 = f2 + fs2
    fs1 = np.zeros_like(d1) if fs1 is None else fs1
    fs2 = np.zeros_like(d2) if fs2 is None else fs2
    t1 = _tyre_force(y1, q1_m, cp.kt_npm, cp.static_load_front_n, cp)
    t2 = _tyre_force(y2, q2_m, cp.kt_npm, cp.static_load_rear_n, cp)
    a3 = -(f1 + f2) / cp.m3_kg
    ath = (l2 * f2 - l1 * f1) / cp.i3_kgm2
    n1_raw = cp.static_load_front_n - cp.kt_npm * (y1 - q1_m)
    n2_raw = cp.static_load_rear_n - cp.kt_npm * (y2 - q2_m)
    return Outputs(
        acc_y3_mps2=a3, acc_th_radps2=ath,
        acc_y1_mps2=(f1 + t1) / cp.m1_kg, acc_y2_mps2=(f2 + t2) / cp.m2_kg,
        acc_body_front_mps2=a3 + l1 * ath, acc_body_rear_mps2=a3 - l2 * ath,
        d1_m=d1, d2_m=d2, damper_force_front_n=fd1, damper_force_rear_n=fd2,
        tyre_load_front_n=cp.static_load_front_n + t1, tyre_load_rear_n=cp.static_load_rear_n + t2,
        lift_off_front=n1_raw < 0.0, lift_off_rear=n2_raw < 0.0,
        stop_force_front_n=fs1, stop_force_rear_n=fs2,
        on_stop_front=on_stop(d1, cp.bump_travel_m, cp.rebound_travel_m),
        on_stop_rear=on_stop(d2, cp.bump_travel_m, cp.rebound_travel_m),
    )


# -- linear modal analysis (test oracle) ---------------------------------------------

def mass_matrix(params: VehicleParams) -> np.ndarray:
    """Mass matrix for the positions ``[y3, th, y1, y2]`` [kg, kg m^2]."""
    return np.diag([params.m3_kg, params.i3_kgm2, params.m1_kg, params.m2_kg])


def linear_stiffness_matrix(params: VehicleParams) -> np.ndarray:
    """Stiffness matrix of the linearised springs and tyres for ``[y3, th, y1, y2]``.

    From the potential ``Ks*(d1^2 + d2^2)/2 + Kt*(y1^2 + y2^2)/2`` with
    ``d1 = y3 + L1*th - y1`` and ``d2 = y3 - L2*th - y2`` (the cubic spring term has no
    linear part at equilibrium).
    """
    ks, kt, l1, l2 = params.ks_npm, params.kt_npm, params.l1_m, params.l2_m
    b1 = np.array([1.0, l1, -1.0, 0.0])
    b2 = np.array([1.0, -l2, 0.0, -1.0])
    k = ks * (np.outer(b1, b1) + np.outer(b2, b2))
    k[2, 2] += kt
    k[3, 3] += kt
    return k


def linear_modes_hz(params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Undamped natural frequencies [Hz] (ascending) and mode shapes of the linear model.

    Returns
    -------
    freqs_hz : numpy.ndarray
        Four frequencies; nominal: body bounce 1.006, pitch 1.276, wheel hop 11.150 / 11.152 Hz.
    shapes : numpy.ndarray
        Columns are the mode shapes in ``[y3, th, y1, y2]``.
    """
    from scipy.linalg import eigh

    w2, shapes = eigh(linear_stiffness_matrix(params), mass_matrix(params))
    return np.sqrt(w2) / (2.0 * np.pi), shapes
