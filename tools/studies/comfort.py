"""The paper's comfort/handling studies: Table 3, Table 4 and the Figure 8 data (pure compute).

- Table 3: maximum suspension deflection per ISO level (A-F) and hybrid weight beta.
- Figure 8: ``Jacc = rms(th'') + rms(y3'')`` against ``Jhand = rms(d1) + rms(d2)`` per
  level and beta (the same runs as Table 3).
- Table 4: RMS of th'' and y3'' for passive (CDC held at 0.95 A) and hybrid (beta = 1) on
  class C, 50 km/h, 100 m, five seeds.

Each table is one :func:`plant.simulate.simulate_batch` call (all cases vectorised
together). The paper's figures are kept here as data so front-ends can print them side
by side; docs/model.md#reference-figures gives the bands an independent reconstruction reached.

The vehicle has bump and rebound stops by default (:data:`plant.params.NOMINAL`); the paper's
model has none (:data:`plant.params.NO_STOPS`, variant ``no_stops``). Where no run reaches a
stop the two give the same numbers to the bit; every result keeps the vehicle it ran.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from plant.params import NOMINAL, VehicleParams
from plant.reference_control import CombinedController, HybridController, PassiveController
from plant.road import LEVEL_NAMES, RoadSegment, temporal_road_inputs
from plant.simulate import DT_S, BatchResult, simulate_batch

#: Paper's study conditions (section 3): 50 km/h, 100 m.
SPEED_MPS = 50.0 / 3.6
LENGTH_M = 100.0
#: Hybrid weights of Table 3 / Figure 8.
TABLE3_BETAS = (0.0, 0.3, 0.6, 0.8, 1.0)
#: Levels of Table 3 (A..F).
TABLE3_LEVELS = (0, 1, 2, 3, 4, 5)
#: Seeds of the studies (the paper ran five simulations for Table 4).
DEFAULT_SEEDS = (1, 2, 3, 4, 5)
#: The "passive" reference current [A] (docs/model.md#comfort).
PASSIVE_CURRENT_A = 0.95

#: Paper Table 3: max deflection [cm] per level, for beta = 0, 0.3, 0.6, 0.8, 1.
PAPER_TABLE3_CM = {
    "A": (1.5, 1.2, 1.8, 2.2, 2.5),
    "B": (2.0, 2.0, 1.7, 2.0, 3.0),
    "C": (4.0, 3.2, 3.0, 3.5, 4.5),
    "D": (8.0, 7.0, 7.0, 15.0, 8.0),
    "E": (13.0, 14.0, 13.0, 20.0, 20.0),
    "F": (25.0, 25.0, 30.0, 40.0, 40.0),
}
#: Paper Table 4 rows: (rms th'' passive, hybrid [rad/s^2], rms y3'' passive, hybrid [m/s^2]).
PAPER_TABLE4 = (
    (0.99, 0.72, 1.23, 0.93),
    (0.98, 0.74, 0.95, 0.80),
    (1.00, 0.69, 0.95, 0.80),
    (1.02, 0.75, 1.14, 0.93),
    (1.07, 0.79, 1.17, 0.87),
)
#: docs/model.md#reference-figures, independent reconstruction with [0.3, 1.6] A (no stops): max deflection
#: ranges [cm] over beta for C, D, E, F.
RECONSTRUCTION_TABLE3_CM = {"C": (2.5, 3.6), "D": (5.4, 6.7), "E": (12.5, 15.0), "F": (34.0, 38.0)}
#: docs/model.md#reference-figures, independent reconstruction with [0.3, 1.6] A: Table 4 means
#: (th'' passive, th'' hybrid, y3'' passive, y3'' hybrid).
RECONSTRUCTION_TABLE4 = (1.22, 0.94, 1.07, 0.81)
#: The same with the wide current range [0, 2] A: rms th'' passive, hybrid (y3'' not given).
RECONSTRUCTION_TABLE4_WIDE_TH = (1.20, 0.71)


def rms(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """Root mean square along ``axis``."""
    return np.sqrt(np.mean(np.square(a), axis=axis))


@dataclass(frozen=True)
class CaseMetrics:
    """Per-case comfort and handling figures of a batch (arrays of shape ``(n_cases,)``)."""

    rms_y3_mps2: np.ndarray
    rms_th_radps2: np.ndarray
    rms_d1_m: np.ndarray
    rms_d2_m: np.ndarray
    max_abs_deflection_m: np.ndarray
    lift_off_fraction: np.ndarray
    stop_fraction: np.ndarray

    @property
    def jacc(self) -> np.ndarray:
        """``rms(th'') + rms(y3'')`` (units mixed as in the paper)."""
        return self.rms_th_radps2 + self.rms_y3_mps2

    @property
    def jhand_m(self) -> np.ndarray:
        """``rms(d1) + rms(d2)`` of the dynamic deflection [m]."""
        return self.rms_d1_m + self.rms_d2_m


def case_metrics(result: BatchResult) -> CaseMetrics:
    """Comfort/handling figures of every case of a batch, over all samples."""
    d = np.maximum(np.abs(result.d1_m).max(axis=1), np.abs(result.d2_m).max(axis=1))
    lift = (result.lift_off_front | result.lift_off_rear).mean(axis=1)
    stops = (result.on_stop_front | result.on_stop_rear).mean(axis=1)
    return CaseMetrics(rms_y3_mps2=rms(result.acc_y3_mps2), rms_th_radps2=rms(result.acc_th_radps2),
                       rms_d1_m=rms(result.d1_m), rms_d2_m=rms(result.d2_m), max_abs_deflection_m=d,
                       lift_off_fraction=lift, stop_fraction=stops)


def study_roads(levels: Sequence[int], seeds: Sequence[int], params: VehicleParams, speed_mps: float,
                length_m: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Front/rear inputs ``(len(levels)*len(seeds), n_steps + 1)`` in level-major order."""
    q1s, q2s = [], []
    for level in levels:
        for seed in seeds:
            _, q1, q2 = temporal_road_inputs(RoadSegment(length_m, level=level), speed_mps, dt_s, None, seed,
                                             params.wheelbase_m)
            q1s.append(q1)
            q2s.append(q2)
    return np.stack(q1s), np.stack(q2s)


@dataclass(frozen=True)
class Table3Result:
    """Table 3 and Figure 8 data; arrays indexed ``[level, beta, seed]``.

    Attributes
    ----------
    levels : tuple of int
    betas : tuple of float
    seeds : tuple of int
    max_deflection_m : numpy.ndarray
        max over time and both corners of |d_i| [m].
    jacc, jhand_m : numpy.ndarray
        Figure 8 axes.
    lift_off_fraction : numpy.ndarray
        Share of samples with a wheel off the road.
    stop_fraction : numpy.ndarray
        Share of samples with a corner on its bump or rebound stop.
    params : VehicleParams
        The vehicle (with or without stops: ``params.describe_stops()``).
    """

    levels: tuple[int, ...]
    betas: tuple[float, ...]
    seeds: tuple[int, ...]
    max_deflection_m: np.ndarray
    jacc: np.ndarray
    jhand_m: np.ndarray
    lift_off_fraction: np.ndarray
    stop_fraction: np.ndarray
    params: VehicleParams

    @property
    def mean_max_deflection_m(self) -> np.ndarray:
        """``[level, beta]``: mean over seeds of the maximum deflection [m]."""
        return self.max_deflection_m.mean(axis=2)


def run_table3(*, params: VehicleParams = NOMINAL, levels: Sequence[int] = TABLE3_LEVELS,
               betas: Sequence[float] = TABLE3_BETAS, seeds: Sequence[int] = DEFAULT_SEEDS,
               speed_mps: float = SPEED_MPS, length_m: float = LENGTH_M, dt_s: float = DT_S,
               progress: Callable[[float], None] | None = None) -> Table3Result:
    """Max deflection, Jacc and Jhand for every level x beta x seed, in one batch."""
    levels, betas, seeds = tuple(levels), tuple(float(b) for b in betas), tuple(seeds)
    nl, nb, ns = len(levels), len(betas), len(seeds)
    q1, q2 = study_roads(levels, seeds, params, speed_mps, length_m, dt_s)  # (nl*ns, T)
    # Case order [level, beta, seed]; every beta sees the same roads.
    q1 = np.repeat(q1.reshape(nl, 1, ns, -1), nb, axis=1).reshape(nl * nb * ns, -1)
    q2 = np.repeat(q2.reshape(nl, 1, ns, -1), nb, axis=1).reshape(nl * nb * ns, -1)
    beta = np.tile(np.repeat(np.array(betas), ns), nl)
    result = simulate_batch(params, q1, q2, HybridController(beta), dt_s=dt_s, progress=progress)
    m = case_metrics(result)
    shape = (nl, nb, ns)
    return Table3Result(levels=levels, betas=betas, seeds=seeds,
                        max_deflection_m=m.max_abs_deflection_m.reshape(shape), jacc=m.jacc.reshape(shape),
                        jhand_m=m.jhand_m.reshape(shape), lift_off_fraction=m.lift_off_fraction.reshape(shape),
                        stop_fraction=m.stop_fraction.reshape(shape), params=params)


@dataclass(frozen=True)
class Table4Result:
    """Table 4: per-seed RMS of th'' [rad/s^2] and y3'' [m/s^2], passive and hybrid."""

    seeds: tuple[int, ...]
    rms_th_passive_radps2: np.ndarray
    rms_th_hybrid_radps2: np.ndarray
    rms_y3_passive_mps2: np.ndarray
    rms_y3_hybrid_mps2: np.ndarray
    passive_current_a: float
    beta: float
    level: int
    params: VehicleParams
    #: per case (passive seeds, then hybrid seeds): share of samples with a corner on a stop
    stop_fraction: np.ndarray | None = None

    def means(self) -> tuple[float, float, float, float]:
        """Means over seeds in the paper's column order (th'' P, th'' H, y3'' P, y3'' H)."""
        return (float(self.rms_th_passive_radps2.mean()), float(self.rms_th_hybrid_radps2.mean()),
                float(self.rms_y3_passive_mps2.mean()), float(self.rms_y3_hybrid_mps2.mean()))


def run_table4(*, params: VehicleParams = NOMINAL, seeds: Sequence[int] = DEFAULT_SEEDS, level: int = 2,
               speed_mps: float = SPEED_MPS, length_m: float = LENGTH_M,
               passive_current_a: float = PASSIVE_CURRENT_A, beta: float = 1.0, dt_s: float = DT_S,
               progress: Callable[[float], None] | None = None) -> Table4Result:
    """Passive vs hybrid on the same roads, all cases in one batch."""
    seeds = tuple(seeds)
    ns = len(seeds)
    q1, q2 = study_roads((level,), seeds, params, speed_mps, length_m, dt_s)
    ctrl = CombinedController([(PassiveController(passive_current_a), range(ns)),
                               (HybridController(beta), range(ns, 2 * ns))])
    result = simulate_batch(params, np.concatenate([q1, q1]), np.concatenate([q2, q2]), ctrl, dt_s=dt_s,
                            progress=progress)
    m = case_metrics(result)
    return Table4Result(seeds=seeds, rms_th_passive_radps2=m.rms_th_radps2[:ns],
                        rms_th_hybrid_radps2=m.rms_th_radps2[ns:], rms_y3_passive_mps2=m.rms_y3_mps2[:ns],
                        rms_y3_hybrid_mps2=m.rms_y3_mps2[ns:], passive_current_a=float(passive_current_a),
                        beta=float(beta), level=int(level), params=params, stop_fraction=m.stop_fraction)


def level_name(level: int) -> str:
    """ISO letter of a level index."""
    return LEVEL_NAMES[level]


def pareto_mask(jhand: np.ndarray, jacc: np.ndarray) -> np.ndarray:
    """True for points no other point beats in both Jhand and Jacc (both minimised)."""
    jh, ja = np.asarray(jhand), np.asarray(jacc)
    out = np.ones(jh.size, dtype=bool)
    for k in range(jh.size):
        dominated = (jh <= jh[k]) & (ja <= ja[k]) & ((jh < jh[k]) | (ja < ja[k]))
        out[k] = not dominated.any()
    return out
