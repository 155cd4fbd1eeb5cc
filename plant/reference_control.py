"""Reference controllers with true states (docs/model.md#control): the ECU's yardstick.

A controller maps states to damper currents in two ways:

- ``currents_a(x, cp) -> (i_front_a, i_rear_a)``: vectorised over cases, for
  :func:`plant.simulate.simulate_batch` (``x`` of shape ``(n_cases, 8)``).
- ``scalar_law(params, case=0) -> law``: ``law(state) -> (i_front_a, i_rear_a)`` on a
  sequence of 8 floats, for :class:`plant.simulate.HalfCarPlant`'s inner loop.

Both give the same numbers (the scalar law is the float twin of the array code).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from plant.damper import cdc_inverse_current_a, make_inverse_scalar
from plant.errors import ParameterError
from plant.model import CaseParams
from plant.params import VehicleParams

ScalarLaw = Callable[[Sequence[float]], tuple[float, float]]


def _finite_nonneg(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


class PassiveController:
    """The CDC damper held at one current: the paper's "passive" reference.

    Parameters
    ----------
    current_a : float
        Held current [A], default 0.95 A (mid-range; docs/model.md#comfort). It is
        clipped to each vehicle's current range.
    """

    def __init__(self, current_a: float = 0.95) -> None:
        self.current_a = _finite_nonneg("current_a", current_a)

    def __repr__(self) -> str:
        return f"PassiveController(current_a={self.current_a})"

    def currents_a(self, x: np.ndarray, cp: CaseParams) -> tuple[np.ndarray, np.ndarray]:
        """Held current per case [A], shape ``(n_cases,)`` twice."""
        i = np.clip(np.full(cp.n_cases, self.current_a), cp.damper.i_min_a, cp.damper.i_max_a)
        return i, i.copy()

    def scalar_law(self, params: VehicleParams, case: int = 0) -> ScalarLaw:
        """Float law for one vehicle; ``case`` is accepted for symmetry with HybridController."""
        i = min(max(self.current_a, params.damper.i_min_a), params.damper.i_max_a)
        out = (i, i)

        def law(state: Sequence[float]) -> tuple[float, float]:
            return out

        return law


def hybrid_force_n(v_corner_mps: ArrayLike, v_wheel_mps: ArrayLike, beta: ArrayLike, c_sky_nspm: float,
                   c_grd_nspm: float, c_min_nspm: float) -> np.ndarray:
    """Desired damper force of the hybrid skyhook/groundhook law [N] (Eqs. 16-19).

    ``V = v_corner - v_wheel``;
    skyhook ``c_sky*v_corner`` if ``v_corner*V >= 0`` else ``c_min*V``;
    groundhook ``-c_grd*v_wheel`` if ``v_wheel*V <= 0`` else ``c_min*V``;
    ``F = beta*F_sky + (1 - beta)*F_grd``. Every branch has the sign of V, so the
    request is dissipative (``F*V >= 0``) for ``0 <= beta <= 1``.

    Parameters
    ----------
    v_corner_mps : array_like
        Body velocity above the axle ``y3_i'`` [m/s].
    v_wheel_mps : array_like
        Wheel velocity ``y_i'`` [m/s].
    beta : array_like
        Weight in [0, 1] (1 = pure skyhook, comfort; 0 = pure groundhook, handling).
    """
    vc = np.asarray(v_corner_mps, dtype=float)
    vw = np.asarray(v_wheel_mps, dtype=float)
    v = vc - vw
    soft = c_min_nspm * v
    f_sky = np.where(vc * v >= 0.0, c_sky_nspm * vc, soft)
    f_grd = np.where(vw * v <= 0.0, -c_grd_nspm * vw, soft)
    return beta * f_sky + (1.0 - beta) * f_grd


class HybridController:
    """Hybrid skyhook/groundhook control with true states, forces -> currents by the
    inverse CDC map, clipped to the current range (docs/model.md#hybrid-law).

    Parameters
    ----------
    beta : float or array_like
        Weight in [0, 1]; an array gives one weight per case of a batch.
    c_sky_nspm, c_grd_nspm, c_min_nspm : float
        Skyhook, groundhook and minimum damping [N s/m]; paper 3000 / 3000 / 300.
    """

    def __init__(self, beta: float | ArrayLike = 1.0, c_sky_nspm: float = 3000.0, c_grd_nspm: float = 3000.0,
                 c_min_nspm: float = 300.0) -> None:
        b = np.asarray(beta, dtype=float) if not isinstance(beta, bool) else None
        if b is None or b.ndim > 1 or not np.all(np.isfinite(b)) or np.any((b < 0.0) | (b > 1.0)):
            raise ParameterError(f"beta must be finite and in [0, 1] (scalar or one per case), got {beta!r}")
        self.beta = b
        self.c_sky_nspm = _finite_nonneg("c_sky_nspm", c_sky_nspm)
        self.c_grd_nspm = _finite_nonneg("c_grd_nspm", c_grd_nspm)
        self.c_min_nspm = _finite_nonneg("c_min_nspm", c_min_nspm)

    def __repr__(self) -> str:
        return (f"HybridController(beta={self.beta.tolist()}, c_sky_nspm={self.c_sky_nspm}, "
                f"c_grd_nspm={self.c_grd_nspm}, c_min_nspm={self.c_min_nspm})")

    def _beta_for(self, n_cases: int) -> np.ndarray:
        if self.beta.ndim == 0 or self.beta.size == 1:
            return self.beta.reshape(())
        if self.beta.size != n_cases:
            raise ParameterError(f"beta has {self.beta.size} values for {n_cases} cases")
        return self.beta

    def desired_forces_n(self, x: np.ndarray, cp: CaseParams) -> tuple[np.ndarray, np.ndarray]:
        """Front and rear force requests [N], shape ``(n_cases,)`` each."""
        beta = self._beta_for(cp.n_cases)
        v3, w, v1, v2 = x[:, 4], x[:, 5], x[:, 6], x[:, 7]
        f1 = hybrid_force_n(v3 + cp.l1_m * w, v1, beta, self.c_sky_nspm, self.c_grd_nspm, self.c_min_nspm)
        f2 = hybrid_force_n(v3 - cp.l2_m * w, v2, beta, self.c_sky_nspm, self.c_grd_nspm, self.c_min_nspm)
        return f1, f2

    def currents_a(self, x: np.ndarray, cp: CaseParams) -> tuple[np.ndarray, np.ndarray]:
        """Front and rear currents [A] within each case's range, shape ``(n_cases,)`` each."""
        f1, f2 = self.desired_forces_n(x, cp)
        v3, w, v1, v2 = x[:, 4], x[:, 5], x[:, 6], x[:, 7]
        i1 = cdc_inverse_current_a(f1, v3 + cp.l1_m * w - v1, cp.damper)
        i2 = cdc_inverse_current_a(f2, v3 - cp.l2_m * w - v2, cp.damper)
        return i1, i2

    def scalar_law(self, params: VehicleParams, case: int = 0) -> ScalarLaw:
        """Float law for one vehicle; ``case`` picks the weight when ``beta`` is per case."""
        beta = float(self.beta) if self.beta.ndim == 0 else float(self.beta.reshape(-1)[case if self.beta.size > 1 else 0])
        c_sky, c_grd, c_min = self.c_sky_nspm, self.c_grd_nspm, self.c_min_nspm
        one_minus = 1.0 - beta
        l1, l2 = params.l1_m, params.l2_m
        inverse = make_inverse_scalar(params.damper)

        def law(state: Sequence[float]) -> tuple[float, float]:
            v3, w, v1, v2 = state[4], state[5], state[6], state[7]
            c1 = v3 + l1 * w
            c2 = v3 - l2 * w
            d1 = c1 - v1
            d2 = c2 - v2
            s1 = c_sky * c1 if c1 * d1 >= 0.0 else c_min * d1
            g1 = -c_grd * v1 if v1 * d1 <= 0.0 else c_min * d1
            s2 = c_sky * c2 if c2 * d2 >= 0.0 else c_min * d2
            g2 = -c_grd * v2 if v2 * d2 <= 0.0 else c_min * d2
            return inverse(beta * s1 + one_minus * g1, d1), inverse(beta * s2 + one_minus * g2, d2)

        return law


class CombinedController:
    """Different controllers for different cases of one batch (e.g. passive and hybrid
    side by side, so a whole study table runs as one vectorised batch).

    Parameters
    ----------
    parts : sequence of (controller, case indices)
        Every case of the batch must appear exactly once.
    """

    def __init__(self, parts: Sequence[tuple[object, Sequence[int]]]) -> None:
        self.parts = [(ctrl, np.asarray(idx, dtype=np.int64)) for ctrl, idx in parts]
        all_idx = np.concatenate([idx for _, idx in self.parts]) if self.parts else np.array([], dtype=np.int64)
        if np.unique(all_idx).size != all_idx.size:
            raise ParameterError("CombinedController: a case index appears in more than one part")
        self._n_cases = int(all_idx.size)
        self._sub: tuple[CaseParams, list] | None = None

    def currents_a(self, x: np.ndarray, cp: CaseParams) -> tuple[np.ndarray, np.ndarray]:
        """Currents of every part's controller on its own cases."""
        from plant.model import take_cases

        if self._sub is None or self._sub[0] is not cp:
            covered = np.sort(np.concatenate([i for _, i in self.parts]))
            if not np.array_equal(covered, np.arange(cp.n_cases)):
                raise ParameterError(f"CombinedController must cover the cases 0..{cp.n_cases - 1} exactly once, "
                                     f"it covers {self._n_cases} cases")
            # Sub-batches are cut once per batch, not once per step.
            self._sub = (cp, [take_cases(cp, idx) for _, idx in self.parts])
        i1 = np.empty(cp.n_cases)
        i2 = np.empty(cp.n_cases)
        for (ctrl, idx), sub in zip(self.parts, self._sub[1]):
            a, b = ctrl.currents_a(x[idx], sub)
            i1[idx] = a
            i2[idx] = b
        return i1, i2
