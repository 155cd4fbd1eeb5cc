"""The sweep engine: serial, local processes and a local Dask cluster give identical results.

The case is real work of the kind the studies run (a small seeded plant batch with sensor
noise), so "identical" covers numpy, the plant and the seed derivation, not a toy sum.
Seeds come from the case's key, never from the worker, so the worker count, chunking and
engine must not change a single bit.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from plant.params import NOMINAL
from plant.reference_control import HybridController
from plant.road import RoadSegment, temporal_road_inputs
from plant.sensors import axle_config, measure
from plant.simulate import simulate_batch
from plant.uncertainty import scaled_params
from tools.errors import UsageError
from tools.studies.sweep import SweepError, SweepOptions, case_rng, case_seed, case_seed_sequence, run_cases

SPEED_MPS = 50.0 / 3.6
DURATION_S = 0.3
#: (mass %, tyre %) of the cases; each case simulates two road seeds in one batch
VEHICLES = [(0.0, 0.0), (15.0, -20.0), (30.0, 40.0), (0.0, 20.0), (15.0, 0.0)]


def plant_case(case: tuple[float, float, int]) -> dict[str, object]:
    """One coarse case: a batch of 2 road seeds for one vehicle, axle sensor with noise."""
    mass, tyre, root = case
    params = scaled_params(mass, tyre, NOMINAL)
    q1s, q2s = [], []
    for s in range(2):
        seed = case_seed("road", s, root_seed=root)  # same road for every vehicle
        _, q1, q2 = temporal_road_inputs(RoadSegment(length_m=10.0, level=2), SPEED_MPS, 1e-3,
                                         DURATION_S, seed, NOMINAL.wheelbase_m)
        q1s.append(q1)
        q2s.append(q2)
    res = simulate_batch(params, np.array(q1s), np.array(q2s), HybridController(0.8))
    rng = case_rng("noise", mass, tyre, root_seed=root)
    acc = measure(res.acc_y1_mps2, axle_config(0.05), rng)
    return {"key": (mass, tyre), "acc": acc, "rms": float(np.sqrt(np.mean(acc ** 2)))}


def failing_case(n: int) -> int:
    if n == 2:
        raise ValueError("case two is bad")
    return n


CASES = [(m, t, 7) for m, t in VEHICLES]


@pytest.fixture(scope="module")
def serial_results():
    return run_cases(plant_case, CASES, SweepOptions(jobs=1, progress=False))


def _same(a, b) -> None:
    assert [r["key"] for r in a] == [r["key"] for r in b]
    for ra, rb in zip(a, b):
        assert np.array_equal(ra["acc"], rb["acc"])
        assert ra["rms"] == rb["rms"]


def test_seed_derivation_is_stable_and_keyed():
    # pinned value: a change of the derivation (SHA-256 of the canonical JSON key) would
    # silently change every study's numbers
    assert case_seed("road", 2, 50.0, 3, root_seed=0) == 8166279801305089609
    assert case_seed("road", 2, 50.0, 3) != case_seed("road", 2, 50.0, 4)
    assert case_seed("road", 1) != case_seed("road", 1, root_seed=1)
    assert 0 <= case_seed("x") < 2 ** 63
    a = case_seed_sequence("a", 1).generate_state(4)
    assert np.array_equal(a, case_seed_sequence("a", 1).generate_state(4))
    assert case_rng("a").standard_normal() == case_rng("a").standard_normal()
    with pytest.raises(UsageError):
        case_seed(object())
    with pytest.raises(UsageError):
        case_seed("a", root_seed=-1)


def test_results_in_case_order_and_cases_differ(serial_results):
    assert [r["key"] for r in serial_results] == [(m, t) for m, t in VEHICLES]
    rms = [r["rms"] for r in serial_results]
    assert len(set(rms)) == len(rms)  # the vehicles really differ


@pytest.mark.parametrize("jobs,chunksize", [(2, 1), (2, 2), (3, 4)])
def test_local_processes_match_serial(serial_results, jobs, chunksize, capsys):
    got = run_cases(plant_case, CASES, SweepOptions(jobs=jobs), chunksize=chunksize, label="t-sweep")
    _same(serial_results, got)
    err = capsys.readouterr().err
    assert "t-sweep:" in err and f"{len(CASES)}/{len(CASES)} cases" in err


def test_case_exception_propagates_with_a_note():
    with pytest.raises(ValueError, match="case two is bad") as info:
        run_cases(failing_case, [0, 1, 2, 3], SweepOptions(jobs=2, progress=False), label="bad")
    assert any("sweep 'bad'" in n for n in getattr(info.value, "__notes__", []))


def test_bad_options_are_usage_errors():
    with pytest.raises(UsageError, match="jobs"):
        SweepOptions(jobs=0)
    with pytest.raises(UsageError, match="chunksize"):
        run_cases(failing_case, [0], SweepOptions(jobs=1), chunksize=0)
    assert run_cases(failing_case, [], SweepOptions(jobs=2)) == []


def test_dask_local_cluster_matches_serial(serial_results):
    import cloudpickle
    import distributed  # in the test extra: a hard dependency of the suite

    # the workers are fresh processes that cannot import this test module by name
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=40) as cluster:
        got = run_cases(plant_case, CASES, SweepOptions(scheduler=cluster.scheduler_address, progress=False),
                        label="t-dask")
        _same(serial_results, got)
        with pytest.raises(ValueError, match="case two is bad"):
            run_cases(failing_case, [1, 2], SweepOptions(scheduler=cluster.scheduler_address, progress=False))


def test_unreachable_scheduler_is_a_sweep_error():
    with pytest.raises(SweepError, match="cannot reach"):
        run_cases(failing_case, [1], SweepOptions(scheduler="tcp://127.0.0.1:9", connect_timeout_s=1.0,
                                                  progress=False))
