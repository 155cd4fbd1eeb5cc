"""Fixed-step RK4 integration of the half-car (docs/model.md#integration).

Two paths with the same arithmetic:

- :func:`simulate_batch`: many cases at once, vectorised with numpy over a leading case
  axis, with a reference controller in the loop; for studies.
- :class:`HalfCarPlant`: one case with plain floats and :mod:`math` (numpy's per-call
  overhead would cost more than the arithmetic); the SIL plant's inner loop.

Conventions shared by both:

- the damper currents are held over each step (zero-order hold, as an ECU output is);
- the road heights are linearly interpolated within a step (RK4's midpoint stages see
  the mean of the two end values);
- the start is static equilibrium on the road: ``y_i = q_i``, ``d_i = 0``, body on both
  wheels, zero velocities;
- outputs at a sample ``t_k`` (accelerations from the equations of motion, never from
  differencing) use the current held over the step *ending* at ``t_k`` - what a sensor
  sampled at ``t_k`` sees before the next command acts; at ``t_0`` the first current
  (the body is at rest there, so the damper force is zero whatever the current);
- a state that goes non-finite raises :class:`plant.errors.SimulationError` naming the
  time, the case and the state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple, Protocol, Sequence

import numpy as np
from numpy.typing import ArrayLike

from plant.damper import force_coefficients
from plant.errors import ParameterError, SimulationError
from plant.model import STATE_NAMES, CaseParams, derivatives, equilibrium_state, outputs
from plant.params import NOMINAL, VehicleParams

#: Default integrator step [s] (1 kHz).
DT_S = 1e-3
#: Largest accepted step [s]: the stiffest damper pole is ~35 Hz (docs/model.md#integration).
MAX_DT_S = 2e-3


def _check_dt(dt_s: float) -> float:
    if isinstance(dt_s, bool) or not isinstance(dt_s, (int, float)) or not math.isfinite(dt_s) \
            or not 0.0 < dt_s <= MAX_DT_S:
        raise ParameterError(f"dt_s must be finite and in (0, {MAX_DT_S}] s, got {dt_s!r}")
    return float(dt_s)


class BatchController(Protocol):
    """What :func:`simulate_batch` needs from a controller."""

    def currents_a(self, x: np.ndarray, cp: CaseParams) -> tuple[np.ndarray, np.ndarray]:
        """Front and rear currents [A], shape ``(n_cases,)`` each, for states ``x``."""


def _state_message(t_s: float, step: int, case: int | None, x: Sequence[float], extra: str) -> str:
    where = f" in case {case}" if case is not None else ""
    state = ", ".join(f"{n}={v:.6g}" for n, v in zip(STATE_NAMES, x))
    return f"state went non-finite at t={t_s:.4f} s (step {step}){where}: {state}; {extra}"


@dataclass(frozen=True)
class BatchResult:
    """Time histories of a batch; arrays are ``(n_cases, n_steps + 1)`` unless stated.

    Attributes
    ----------
    t_s : numpy.ndarray
        Sample times [s], ``(n_steps + 1,)``, starting at 0.
    states : numpy.ndarray
        ``(n_cases, n_steps + 1, 8)``, order :data:`plant.model.STATE_NAMES`.
    q_front_m, q_rear_m : numpy.ndarray
        Road under the front and rear wheel [m].
    i_front_a, i_rear_a : numpy.ndarray
        Currents [A] held over step k (from ``t_k`` to ``t_k+1``), ``(n_cases, n_steps)``.
    acc_y3_mps2, acc_th_radps2, acc_y1_mps2, acc_y2_mps2 : numpy.ndarray
        Body heave [m/s^2], pitch [rad/s^2], front and rear axle [m/s^2] accelerations.
    acc_body_front_mps2, acc_body_rear_mps2 : numpy.ndarray
        Body accelerations above the front and rear axle [m/s^2].
    d1_m, d2_m : numpy.ndarray
        Front and rear suspension deflection from static [m] (> 0 = extension).
    tyre_load_front_n, tyre_load_rear_n : numpy.ndarray
        Tyre loads [N] (negative for a bilateral tyre that would lift off).
    lift_off_front, lift_off_rear : numpy.ndarray of bool
        Wheel off the road.
    stop_force_front_n, stop_force_rear_n : numpy.ndarray
        Force of the bump or rebound stop [N] (spring sign convention; 0 within the travel).
    on_stop_front, on_stop_rear : numpy.ndarray of bool
        Suspension beyond its free travel (on a stop).
    params : tuple of VehicleParams
        One per case.
    dt_s : float
    """

    t_s: np.ndarray
    states: np.ndarray
    q_front_m: np.ndarray
    q_rear_m: np.ndarray
    i_front_a: np.ndarray
    i_rear_a: np.ndarray
    acc_y3_mps2: np.ndarray
    acc_th_radps2: np.ndarray
    acc_y1_mps2: np.ndarray
    acc_y2_mps2: np.ndarray
    acc_body_front_mps2: np.ndarray
    acc_body_rear_mps2: np.ndarray
    d1_m: np.ndarray
    d2_m: np.ndarray
    tyre_load_front_n: np.ndarray
    tyre_load_rear_n: np.ndarray
    lift_off_front: np.ndarray
    lift_off_rear: np.ndarray
    stop_force_front_n: np.ndarray
    stop_force_rear_n: np.ndarray
    on_stop_front: np.ndarray
    on_stop_rear: np.ndarray
    params: tuple[VehicleParams, ...]
    dt_s: float

    @property
    def n_cases(self) -> int:
        return self.states.shape[0]

    @property
    def n_steps(self) -> int:
        return self.states.shape[1] - 1


_OUTPUT_FIELDS = ("acc_y3_mps2", "acc_th_radps2", "acc_y1_mps2", "acc_y2_mps2", "acc_body_front_mps2",
                  "acc_body_rear_mps2", "d1_m", "d2_m", "tyre_load_front_n", "tyre_load_rear_n",
                  "lift_off_front", "lift_off_rear", "stop_force_front_n", "stop_force_rear_n", "on_stop_front",
                  "on_stop_rear")


def _road_array(name: str, q: ArrayLike, n_cases: int | None) -> np.ndarray:
    a = np.asarray(q, dtype=float)
    if a.ndim == 1:
        a = a[None, :] if n_cases is None else np.broadcast_to(a, (n_cases, a.shape[0]))
    if a.ndim != 2 or a.shape[1] < 2:
        raise ParameterError(f"{name} must have shape (n_cases, n_steps + 1) with n_steps >= 1, got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ParameterError(f"{name} must be finite, got {a[tuple(bad)]!r} at case {bad[0]}, sample {bad[1]}")
    return a


def simulate_batch(params: VehicleParams | Sequence[VehicleParams], q_front_m: ArrayLike, q_rear_m: ArrayLike,
                   controller: BatchController, dt_s: float = DT_S,
                   progress: Callable[[float], None] | None = None,
                   control_period_steps: int = 1) -> BatchResult:
    """Simulate many cases at once with a controller in the loop.

    Parameters
    ----------
    params : VehicleParams or sequence of VehicleParams
        One vehicle for all cases, or one per case.
    q_front_m, q_rear_m : array_like
        Road under the front and rear wheel at the sample times [m],
        ``(n_cases, n_steps + 1)``; a 1-D array is used for every case.
    controller : BatchController
        E.g. :class:`plant.reference_control.HybridController`; called once per step
        with the states at the step's start (zero-order hold over the step).
    dt_s : float
        Step [s], in (0, 2 ms].
    progress : callable, optional
        Called with the completed fraction (0..1) about a hundred times.
    control_period_steps : int
        The controller runs every this many steps and its currents are held in between
        (e.g. 2 for a 2 ms ECU cycle at dt = 1 ms). The control period is part of the
        system, so a dt-convergence check halves dt and doubles this.

    Returns
    -------
    BatchResult

    Raises
    ------
    ParameterError
        Bad shapes, non-finite road input, bad ``dt_s``.
    SimulationError
        A state went non-finite (the message names time, case and state).
    """
    dt = _check_dt(dt_s)
    if isinstance(control_period_steps, bool) or not isinstance(control_period_steps, int) \
            or control_period_steps < 1:
        raise ParameterError(f"control_period_steps must be an int >= 1, got {control_period_steps!r}")
    n_hint = None if isinstance(params, VehicleParams) else len(params)
    q1 = _road_array("q_front_m", q_front_m, n_hint)
    q2 = _road_array("q_rear_m", q_rear_m, n_hint)
    if q1.shape[0] == 1 and q2.shape[0] > 1:
        q1 = np.broadcast_to(q1, q2.shape)
    if q2.shape[0] == 1 and q1.shape[0] > 1:
        q2 = np.broadcast_to(q2, q1.shape)
    if q1.shape != q2.shape:
        raise ParameterError(f"q_front_m {q1.shape} and q_rear_m {q2.shape} must have the same shape")
    n_cases, n_samples = q1.shape
    cp = CaseParams.from_params(params, n_cases)
    n_steps = n_samples - 1

    # Time-major storage so each step writes contiguous rows.
    q1t = np.ascontiguousarray(q1.T)
    q2t = np.ascontiguousarray(q2.T)
    states = np.empty((n_samples, n_cases, 8))
    cur1 = np.empty((n_steps, n_cases))
    cur2 = np.empty((n_steps, n_cases))

    x = equilibrium_state(q1t[0], q2t[0], cp)
    states[0] = x
    h = dt
    hh = 0.5 * dt
    h6 = dt / 6.0
    report_every = max(1, -(-n_steps // 100))
    for k in range(n_steps):
        if k % control_period_steps == 0:
            i1, i2 = controller.currents_a(x, cp)
            i1 = np.broadcast_to(np.asarray(i1, dtype=float), (n_cases,))
            i2 = np.broadcast_to(np.asarray(i2, dtype=float), (n_cases,))
        cur1[k] = i1
        cur2[k] = i2
        qa1, qb1 = q1t[k], q1t[k + 1]
        qa2, qb2 = q2t[k], q2t[k + 1]
        qm1 = 0.5 * (qa1 + qb1)
        qm2 = 0.5 * (qa2 + qb2)
        k1 = derivatives(x, qa1, qa2, i1, i2, cp)
        k2 = derivatives(x + hh * k1, qm1, qm2, i1, i2, cp)
        k3 = derivatives(x + hh * k2, qm1, qm2, i1, i2, cp)
        k4 = derivatives(x + h * k3, qb1, qb2, i1, i2, cp)
        x = x + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not np.isfinite(x).all():
            case = int(np.argwhere(~np.isfinite(x).all(axis=1))[0, 0])
            raise SimulationError(_state_message(
                (k + 1) * dt, k + 1, case, x[case],
                f"inputs over the step: q1_m={qb1[case]:.6g}, q2_m={qb2[case]:.6g}, "
                f"i_front_a={i1[case]:.6g}, i_rear_a={i2[case]:.6g}"))
        states[k + 1] = x
        if progress is not None and ((k + 1) % report_every == 0 or k + 1 == n_steps):
            progress((k + 1) / n_steps)

    # Outputs of all samples in one vectorised pass (cheaper than per step): sample k + 1
    # uses the current held over step k, sample 0 the first current.
    held1 = np.concatenate([cur1[:1], cur1])
    held2 = np.concatenate([cur2[:1], cur2])
    o = outputs(states, q1t, q2t, held1, held2, cp)
    outs = {name: getattr(o, name) for name in _OUTPUT_FIELDS}
    return BatchResult(
        t_s=np.arange(n_samples) * dt, states=states.transpose(1, 0, 2), q_front_m=q1, q_rear_m=q2,
        i_front_a=cur1.T, i_rear_a=cur2.T, params=cp.params, dt_s=dt,
        **{name: arr.T for name, arr in outs.items()},
    )


class PlantSample(NamedTuple):
    """One sample of :class:`HalfCarPlant` (same meaning as the BatchResult fields)."""

    t_s: float
    state: tuple[float, float, float, float, float, float, float, float]
    acc_y3_mps2: float
    acc_th_radps2: float
    acc_y1_mps2: float
    acc_y2_mps2: float
    acc_body_front_mps2: float
    acc_body_rear_mps2: float
    d1_m: float
    d2_m: float
    tyre_load_front_n: float
    tyre_load_rear_n: float
    lift_off_front: bool
    lift_off_rear: bool
    on_stop_front: bool = False
    on_stop_rear: bool = False


class HalfCarPlant:
    """Fast single-case half-car stepper (plain floats), the SIL plant's inner loop.

    Parameters
    ----------
    params : VehicleParams
    dt_s : float
        Step [s], in (0, 2 ms]; default 1 ms.

    Examples
    --------
    >>> plant = HalfCarPlant(NOMINAL)
    >>> s = plant.reset(0.0, 0.0)
    >>> s = plant.step(0.95, 0.95, 0.0, 0.001, 0.0, 0.0)
    """

    def __init__(self, params: VehicleParams = NOMINAL, dt_s: float = DT_S) -> None:
        if not isinstance(params, VehicleParams):
            raise ParameterError(f"params must be a VehicleParams, got {type(params).__name__}")
        self.params = params
        self.dt_s = _check_dt(dt_s)
        self._build()
        self.reset(0.0, 0.0)

    # The inner loop binds every constant as a closure local: attribute lookups would cost
    # more than the arithmetic.
    def _build(self) -> None:
        p = self.params
        m3, m1, m2, i3 = p.m3_kg, p.m1_kg, p.m2_kg, p.i3_kgm2
        l1, l2, ks, delta, kt = p.l1_m, p.l2_m, p.ks_npm, p.delta_1pm2, p.kt_npm
        n1s, n2s = p.static_tyre_load_front_n, p.static_tyre_load_rear_n
        uni = p.unilateral_tyre
        a0p, a1p, kp, a0m, a1m, km = force_coefficients(p.damper)
        expm1 = math.expm1
        stops = p.has_stops
        bump, rebound, k_stop = p.bump_travel_m, p.rebound_travel_m, p.stop_stiffness_npm
        onset, two_onset, half_onset = p.stop_onset_m, 2.0 * p.stop_onset_m, 0.5 * p.stop_onset_m

        def stop(d):
            # plant.suspension.stop_force_n with the same arithmetic, for one deflection
            if d > rebound:
                e = d - rebound
                return k_stop * (e * e / two_onset if e < onset else e - half_onset)
            if d < -bump:
                e = -bump - d
                return -(k_stop * (e * e / two_onset if e < onset else e - half_onset))
            return 0.0

        self._stop = stop

        def rhs_held(y3, th, y1, y2, v3, w, v1, v2, q1, q2, gp1, gm1, gp2, gm2):
            # gp*, gm*: the damper force's current terms (a0 + a1 * i) of each side, rebound
            # and compression, fixed over a step; the force is plant.damper's
            # cdc_force_scalar_n with the same arithmetic
            d1 = y3 + l1 * th - y1
            d2 = y3 - l2 * th - y2
            u1 = v3 + l1 * w - v1
            u2 = v3 - l2 * w - v2
            f1 = ks * d1 * (1.0 + delta * d1 * d1) + (
                gp1 * -expm1(-kp * u1) if u1 > 0.0 else gm1 * -expm1(km * u1) if u1 < 0.0 else 0.0)
            f2 = ks * d2 * (1.0 + delta * d2 * d2) + (
                gp2 * -expm1(-kp * u2) if u2 > 0.0 else gm2 * -expm1(km * u2) if u2 < 0.0 else 0.0)
            if stops:
                f1 = f1 + stop(d1)
                f2 = f2 + stop(d2)
            t1 = -kt * (y1 - q1)
            t2 = -kt * (y2 - q2)
            if uni:
                if t1 < -n1s:
                    t1 = -n1s
                if t2 < -n2s:
                    t2 = -n2s
            return -(f1 + f2) / m3, (l2 * f2 - l1 * f1) / i3, (f1 + t1) / m1, (f2 + t2) / m2

        def rhs(y3, th, y1, y2, v3, w, v1, v2, q1, q2, i1, i2):
            return rhs_held(y3, th, y1, y2, v3, w, v1, v2, q1, q2, a0p + a1p * i1, a0m + a1m * i1,
                            a0p + a1p * i2, a0m + a1m * i2)

        self._rhs = rhs
        dt = self.dt_s
        h, hh, h6 = dt, 0.5 * dt, dt / 6.0

        def advance(x, i1, i2, qa1, qm1, qb1, qa2, qm2, qb2):
            y3, th, y1, y2, v3, w, v1, v2 = x
            # the currents are held over the step: their force terms once for its 4 stages
            gp1, gm1, gp2, gm2 = a0p + a1p * i1, a0m + a1m * i1, a0p + a1p * i2, a0m + a1m * i2
            a3, ath, a1, a2 = rhs_held(y3, th, y1, y2, v3, w, v1, v2, qa1, qa2, gp1, gm1, gp2, gm2)
            # stage 2
            y3b, thb, y1b, y2b = y3 + hh * v3, th + hh * w, y1 + hh * v1, y2 + hh * v2
            v3b, wb, v1b, v2b = v3 + hh * a3, w + hh * ath, v1 + hh * a1, v2 + hh * a2
            b3, bth, b1, b2 = rhs_held(y3b, thb, y1b, y2b, v3b, wb, v1b, v2b, qm1, qm2, gp1, gm1, gp2, gm2)
            # stage 3
            y3c, thc, y1c, y2c = y3 + hh * v3b, th + hh * wb, y1 + hh * v1b, y2 + hh * v2b
            v3c, wc, v1c, v2c = v3 + hh * b3, w + hh * bth, v1 + hh * b1, v2 + hh * b2
            c3, cth, c1, c2 = rhs_held(y3c, thc, y1c, y2c, v3c, wc, v1c, v2c, qm1, qm2, gp1, gm1, gp2, gm2)
            # stage 4
            y3d, thd, y1d, y2d = y3 + h * v3c, th + h * wc, y1 + h * v1c, y2 + h * v2c
            v3d, wd, v1d, v2d = v3 + h * c3, w + h * cth, v1 + h * c1, v2 + h * c2
            d3, dth, d1, d2 = rhs_held(y3d, thd, y1d, y2d, v3d, wd, v1d, v2d, qb1, qb2, gp1, gm1, gp2, gm2)
            return (y3 + h6 * (v3 + 2.0 * v3b + 2.0 * v3c + v3d),
                    th + h6 * (w + 2.0 * wb + 2.0 * wc + wd),
                    y1 + h6 * (v1 + 2.0 * v1b + 2.0 * v1c + v1d),
                    y2 + h6 * (v2 + 2.0 * v2b + 2.0 * v2c + v2d),
                    v3 + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
                    w + h6 * (ath + 2.0 * bth + 2.0 * cth + dth),
                    v1 + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
                    v2 + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + d2))

        self._advance = advance

    # -- public API -------------------------------------------------------------------
    @property
    def state(self) -> tuple[float, ...]:
        """Current state, order :data:`plant.model.STATE_NAMES`."""
        return self._x

    @property
    def step_count(self) -> int:
        """Steps taken since :meth:`reset`."""
        return self._k

    @property
    def t_s(self) -> float:
        """Simulated time since :meth:`reset` [s]."""
        return self._k * self.dt_s

    @property
    def held_inputs(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((q1, q2), (i_front, i_rear))``: the road at the current time and the currents held
        over the last step, what :meth:`sample` evaluates with [m, A]."""
        return self._q, self._i

    def restore(self, state: Sequence[float], step_count: int, q_m: tuple[float, float],
                i_a: tuple[float, float]) -> None:
        """Put the plant back to a state it had (:attr:`state`, :attr:`step_count`, :attr:`held_inputs`)."""
        self._x = tuple(float(v) for v in state)
        self._k = int(step_count)
        self._q = (float(q_m[0]), float(q_m[1]))
        self._i = (float(i_a[0]), float(i_a[1]))

    def reset(self, q1_m: float = 0.0, q2_m: float = 0.0) -> PlantSample:
        """Start at static equilibrium on the road (``y_i = q_i``, ``d_i = 0``, at rest)."""
        q1, q2 = float(q1_m), float(q2_m)
        if not (math.isfinite(q1) and math.isfinite(q2)):
            raise ParameterError(f"q1_m and q2_m must be finite, got {q1_m!r}, {q2_m!r}")
        p = self.params
        lsum = p.l1_m + p.l2_m
        self._x = ((p.l2_m * q1 + p.l1_m * q2) / lsum, (q1 - q2) / lsum, q1, q2, 0.0, 0.0, 0.0, 0.0)
        self._k = 0
        self._q = (q1, q2)
        self._i = (p.damper.i_max_a, p.damper.i_max_a)
        return self.sample()

    def sample(self) -> PlantSample:
        """Outputs at the current time with the last held current and road."""
        x = self._x
        y3, th, y1, y2, v3, w, v1, v2 = x
        q1, q2 = self._q
        i1, i2 = self._i
        p = self.params
        a3, ath, a1, a2 = self._rhs(y3, th, y1, y2, v3, w, v1, v2, q1, q2, i1, i2)
        n1 = p.static_tyre_load_front_n - p.kt_npm * (y1 - q1)
        n2 = p.static_tyre_load_rear_n - p.kt_npm * (y2 - q2)
        lift1, lift2 = n1 < 0.0, n2 < 0.0
        if p.unilateral_tyre:
            n1, n2 = max(n1, 0.0), max(n2, 0.0)
        d1, d2 = y3 + p.l1_m * th - y1, y3 - p.l2_m * th - y2
        bump, rebound = p.bump_travel_m, p.rebound_travel_m
        return PlantSample(self._k * self.dt_s, x, a3, ath, a1, a2, a3 + p.l1_m * ath, a3 - p.l2_m * ath,
                           d1, d2, n1, n2, lift1, lift2, d1 > rebound or d1 < -bump, d2 > rebound or d2 < -bump)

    def accelerations(self, i_front_a: float | None = None, i_rear_a: float | None = None
                      ) -> tuple[float, float, float, float]:
        """``(y3'', th'', y1'', y2'')`` at the current state and road [m/s^2, rad/s^2].

        Parameters
        ----------
        i_front_a, i_rear_a : float, optional
            Currents to evaluate the damper forces with [A]; default the ones held over
            the last step (the left limit a sensor sampled now sees).
        """
        y3, th, y1, y2, v3, w, v1, v2 = self._x
        q1, q2 = self._q
        i1 = self._i[0] if i_front_a is None else i_front_a
        i2 = self._i[1] if i_rear_a is None else i_rear_a
        return self._rhs(y3, th, y1, y2, v3, w, v1, v2, q1, q2, i1, i2)

    def deflections_m(self) -> tuple[float, float]:
        """Front and rear suspension deflection ``(d1, d2)`` from static [m]."""
        y3, th, y1, y2 = self._x[:4]
        return y3 + self.params.l1_m * th - y1, y3 - self.params.l2_m * th - y2

    def advance(self, i_front_a: float, i_rear_a: float, q1_m0: float, q1_m1: float, q2_m0: float,
                q2_m1: float, q1_mid_m: float | None = None, q2_mid_m: float | None = None) -> tuple[float, ...]:
        """One step without building a sample; returns the new state.

        Pass Python floats: numpy scalars make the float arithmetic several times slower.

        Parameters
        ----------
        i_front_a, i_rear_a : float
            Currents held over the step [A] (the caller keeps them in range).
        q1_m0, q1_m1, q2_m0, q2_m1 : float
            Road under the front and rear wheel at the start and end of the step [m].
        q1_mid_m, q2_mid_m : float, optional
            Road at the middle of the step [m] for RK4's midpoint stages; default the mean
            of the end values (linear interpolation, as :func:`simulate_batch`).
        """
        qm1 = 0.5 * (q1_m0 + q1_m1) if q1_mid_m is None else q1_mid_m
        qm2 = 0.5 * (q2_m0 + q2_m1) if q2_mid_m is None else q2_mid_m
        x = self._advance(self._x, i_front_a, i_rear_a, q1_m0, qm1, q1_m1, q2_m0, qm2, q2_m1)
        s = x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + x[6] + x[7]
        if s - s != 0.0:  # nan or inf anywhere (an inf sum minus itself is nan)
            raise SimulationError(_state_message(
                (self._k + 1) * self.dt_s, self._k + 1, None, x,
                f"inputs over the step: q1_m={q1_m1:.6g}, q2_m={q2_m1:.6g}, "
                f"i_front_a={i_front_a:.6g}, i_rear_a={i_rear_a:.6g}"))
        self._x = x
        self._k += 1
        self._q = (q1_m1, q2_m1)
        self._i = (i_front_a, i_rear_a)
        return x

    def step(self, i_front_a: float, i_rear_a: float, q1_m0: float, q1_m1: float, q2_m0: float,
             q2_m1: float, q1_mid_m: float | None = None, q2_mid_m: float | None = None) -> PlantSample:
        """One RK4 step with the currents held; returns the sample at the step's end.

        Parameters are those of :meth:`advance`.

        Raises
        ------
        SimulationError
            The state went non-finite (message names time and state).
        """
        self.advance(i_front_a, i_rear_a, q1_m0, q1_m1, q2_m0, q2_m1, q1_mid_m, q2_mid_m)
        return self.sample()
