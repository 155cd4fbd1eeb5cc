"""The ECU's start and its recovery after a failsafe, in closed loop with the plant.

The plant app and the ECU app (shipped tables, default fused classifier, driven by the
lockstep driver as the node drives it) run cycle by cycle in one process, as the lockstep
nodes do over the bus. The verdicts come from what crosses the bus and from the plant's own
states: the commands are decoded from the ECU's ECU_DamperCmd frames, the true velocities
are the plant trace's states, and a sensor outage is made by dropping the PLANT_AccelAxle
and PLANT_AccelBody frames on their way to the ECU. The ECU's velocity estimates are not on
the bus: they are read from its control output (the quantity under test).

What is held (docs/model.md#velocity-estimation):

- after the first second, and from one second after a failsafe recovery, the estimated
  body-corner and damper velocities follow the plant's true ones (correlation and rms error,
  every seed);
- the share of the first 5 s with either command at the hard end (<= 310 mA) stays below
  10 % on a smooth (B, 90 km/h) and a rough (D, 50 km/h) road, and the same over the 5 s
  after a recovery from a sensor outage. (Before the estimator started from zero it was
  54-97 % on C and D: the DC blockers were seeded with an instantaneous acceleration.)
- on a very rough road (E, 40 km/h), where the law itself commands the hard end a fifth of
  the time, the first 5 s are no harder than the law's steady state on the same road.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

import dbc
from dbc.codec import RawCodec
from ecu.app import EcuApp
from ecu.classifier.tables import load_transfer_tables
from ecu.config import EcuConfig
from ecu.drive import LockstepDriver
from plant.app import PlantApp
from plant.scenario import scenario_from_mapping, vehicle_params_for

CYCLE_S = 0.002
#: "the hard end": either command within 10 mA of the 300 mA minimum
HARD_MA = 310
#: the issue's limit on the share of hard cycles in the first 5 s
HARD_SHARE_MAX = 0.10
WINDOW_S = 5.0
#: estimates are scored from this long after a start or a recovery [s]
SETTLE_S = 1.0
#: sensor outage: the ECU's acceleration frames are dropped for these cycles (6.0-6.1 s)
OUTAGE_CYCLES = range(3000, 3050)
RUN_S = 12.5
SEEDS = (1, 2, 3)
#: Estimates against the true velocities, per seed. Body-corner velocity: the leaky
#: integrator and DC blocker lead the 1 Hz body mode by ~14 deg (docs/model.md), which alone
#: costs ~25 % of the rms; measured 0.94-0.98 correlation, 0.2-0.35 relative rms error.
BODY_CORR_MIN = 0.9
BODY_REL_RMS_MAX = 0.45
#: Damper velocity: measured 0.95-0.99 correlation, 0.14-0.42 relative rms error. On the rough
#: road wheel hop (11 Hz) dominates it and the error is small; on the smooth road at 90 km/h
#: the body modes (1-1.3 Hz) do, and it inherits the body's phase lead. (Seeded with the first
#: sample, the estimator gave 0.2-0.9 correlation and errors of 5-20 times the signal.)
DAMPER_CORR_MIN = 0.93
DAMPER_REL_RMS_MAX = 0.5
#: very rough road: the first 5 s may be at most this much (share points) above the steady state
E_ROAD_MARGIN = 0.05

ROADS = {
    "smooth": [{"level": "B", "length_m": 320.0, "v_kmh": 90.0}],
    "rough": [{"level": "D", "length_m": 180.0, "v_kmh": 50.0}],
}


@dataclass
class LoopRun:
    """One closed-loop run: per-cycle decoded commands, ECU estimates and true velocities."""

    i_front_ma: np.ndarray    #: -1 in a cycle without a command (the outage)
    i_rear_ma: np.ndarray
    failsafe: np.ndarray      #: CmdStatus bit 0 of the cycle's command
    est_mps: np.ndarray       #: (n, 4): body front, body rear, wheel front, wheel rear; NaN if none
    true_mps: np.ndarray      #: the same from the plant's states

    def hard_share(self, t0_s: float, t1_s: float) -> float:
        """Share of the window's commands with either current at the hard end."""
        k0, k1 = int(round(t0_s / CYCLE_S)), int(round(t1_s / CYCLE_S))
        f, r = self.i_front_ma[k0:k1], self.i_rear_ma[k0:k1]
        sent = f >= 0
        assert sent.mean() > 0.99, "the window is missing commands"
        return float(np.mean((f[sent] <= HARD_MA) | (r[sent] <= HARD_MA)))

    def recovered_at_s(self) -> float:
        """Time of the first command after the outage without the failsafe bit [s]."""
        k_fs = np.flatnonzero(self.failsafe)
        assert k_fs.size, "the outage did not put the ECU into its failsafe"
        assert k_fs[0] >= OUTAGE_CYCLES[0]
        k = k_fs[-1] + 1
        assert k < self.failsafe.size and not self.failsafe[k:].any(), "the ECU did not recover"
        return k * CYCLE_S


_TABLES = None


def run_loop(road: list[dict], seed: int, duration_s: float, outage: range | None = None) -> LoopRun:
    """Plant app and ECU app in lockstep; the ECU's frames decoded, the plant's states traced."""
    global _TABLES
    if _TABLES is None:
        _TABLES = load_transfer_tables()
    sc = scenario_from_mapping({"seed": seed, "mode": "lockstep", "duration_s": duration_s, "road": road,
                                "sensors": {"sigma_mps2": 0.05, "bias_mps2": 0.0}})
    params = vehicle_params_for(sc)
    plant = PlantApp(sc, params)
    app = EcuApp(EcuConfig(), _TABLES)
    driver = LockstepDriver(app)
    codec = RawCodec()
    cmd_id = dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]
    acc_ids = (dbc.FRAME_IDS[dbc.MSG_ACCEL_AXLE], dbc.FRAME_IDS[dbc.MSG_ACCEL_BODY])
    n = plant.n_cycles
    cmds = np.full((n, 3), -1, dtype=np.int64)
    est = np.full((n, 4), np.nan)
    while not plant.done:
        k = plant.cycle
        sent = plant.begin_cycle()
        plant.integrate()
        if outage is not None and k in outage:
            sent = [f for f in sent if f.can_id not in acc_ids]
        replies = []
        for f in sent:
            replies.extend(driver.push(f) or ())
        plant.end_cycle(replies)
        mine = [f for f in replies if f.can_id == cmd_id]
        assert len(mine) <= 1
        if mine:
            d = codec.decode(cmd_id, mine[0].data).values
            cmds[k] = (d.I_Front_mA, d.I_Rear_mA, d.CmdStatus)
            v = app.last_output.velocities
            if v is not None:
                est[k] = np.array((v.vb_front, v.vb_rear, v.vw_front, v.vw_rear)) * 2.0 ** -24
    # the lockstep ECU answers every cycle but the outage's (no trigger frame: no command)
    missing = np.flatnonzero(cmds[:, 0] < 0)
    assert set(missing.tolist()) <= set(outage or ()), missing[:10]
    tr = plant.trace()
    v3, w = tr["y3_mps"].astype(float), tr["th_radps"].astype(float)
    true = np.stack([v3 + params.l1_m * w, v3 - params.l2_m * w, tr["y1_mps"], tr["y2_mps"]], axis=1)
    return LoopRun(i_front_ma=cmds[:, 0], i_rear_ma=cmds[:, 1], failsafe=(cmds[:, 2] & 1).astype(bool),
                   est_mps=est, true_mps=true)


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, int], LoopRun]:
    return {(name, seed): run_loop(road, seed, RUN_S, OUTAGE_CYCLES) for name, road in ROADS.items()
            for seed in SEEDS}


def _score(run: LoopRun, t0_s: float, t1_s: float) -> dict[str, tuple[float, float]]:
    """(correlation, rms error / rms true) of body-corner and damper velocities, both axles."""
    k0, k1 = int(round(t0_s / CYCLE_S)), int(round(t1_s / CYCLE_S))
    e, t = run.est_mps[k0:k1], run.true_mps[k0:k1]
    ok = ~np.isnan(e[:, 0])
    assert ok.mean() > 0.99  # every cycle of the window ran the estimator
    e, t = e[ok], t[ok]
    out = {}
    for name, ei, ti in (("body_front", e[:, 0], t[:, 0]), ("body_rear", e[:, 1], t[:, 1]),
                         ("damper_front", e[:, 0] - e[:, 2], t[:, 0] - t[:, 2]),
                         ("damper_rear", e[:, 1] - e[:, 3], t[:, 1] - t[:, 3])):
        rel = float(np.sqrt(np.mean((ei - ti) ** 2)) / np.sqrt(np.mean(ti ** 2)))
        out[name] = (float(np.corrcoef(ei, ti)[0, 1]), rel)
    return out


def _check_scores(scores: dict[str, tuple[float, float]], where: str) -> None:
    for name, (corr, rel) in scores.items():
        body = name.startswith("body")
        assert corr >= (BODY_CORR_MIN if body else DAMPER_CORR_MIN), (where, name, corr)
        assert rel <= (BODY_REL_RMS_MAX if body else DAMPER_REL_RMS_MAX), (where, name, rel)


@pytest.mark.parametrize("road", sorted(ROADS))
def test_estimates_follow_the_true_velocities_after_start_and_recovery(runs, road) -> None:
    for seed in SEEDS:
        run = runs[(road, seed)]
        start = _score(run, SETTLE_S, OUTAGE_CYCLES[0] * CYCLE_S)
        rec = run.recovered_at_s()
        after = _score(run, rec + SETTLE_S, RUN_S)
        print(f"\n{road} seed {seed}: " + ", ".join(f"{k} {c:.3f}/{r:.2f}" for k, (c, r) in start.items())
              + f" | after recovery at {rec:.2f} s: "
              + ", ".join(f"{k} {c:.3f}/{r:.2f}" for k, (c, r) in after.items()))
        _check_scores(start, f"{road} seed {seed} after the start")
        _check_scores(after, f"{road} seed {seed} after the recovery")


@pytest.mark.parametrize("road", sorted(ROADS))
def test_first_five_seconds_are_not_locked_hard(runs, road) -> None:
    for seed in SEEDS:
        run = runs[(road, seed)]
        rec = run.recovered_at_s()
        first, after = run.hard_share(0.0, WINDOW_S), run.hard_share(rec, rec + WINDOW_S)
        print(f"\n{road} seed {seed}: hard share first 5 s {first:.3f}, 5 s after the recovery at "
              f"{rec:.2f} s {after:.3f}")
        assert first < HARD_SHARE_MAX, (road, seed, first)
        assert after < HARD_SHARE_MAX, (road, seed, after)


def test_very_rough_road_starts_like_its_steady_state() -> None:
    """On E at 40 km/h the law commands the hard end ~20 % of the time in steady state (the
    groundhook share of beta 0.6): the first 5 s must be no harder than that."""
    run = run_loop([{"level": "E", "length_m": 230.0, "v_kmh": 40.0}], seed=1, duration_s=20.0)
    first, steady = run.hard_share(0.0, WINDOW_S), run.hard_share(WINDOW_S, 20.0)
    print(f"\nE 40 km/h: hard share first 5 s {first:.3f}, 5-20 s {steady:.3f}")
    assert first <= steady + E_ROAD_MARGIN, (first, steady)
