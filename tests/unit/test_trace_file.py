"""The plant's trace streamed to disk: the same arrays as in memory, in a bounded buffer.

:class:`plant.app.records.CycleRecords` keeps one chunk of cycles; streamed
(:meth:`plant.app.PlantApp.stream_trace`), every full chunk goes to the spool and the
``.npz`` written at the end holds what :meth:`PlantApp.trace` gives for the same run.
"""

from __future__ import annotations

import numpy as np
import pytest

from plant.app import PlantApp
from plant.app.records import CycleRecords
from plant.app.trace_file import TraceFile, TraceWriter
from plant.scenario import load_default_scenario, vehicle_params_for, with_overrides


class _Sample:
    def __init__(self, k: int) -> None:
        self.state = np.arange(8, dtype=float) + k
        self.acc_y3_mps2 = 0.1 * k
        self.acc_th_radps2 = -0.2 * k
        self.d1_m = 0.001 * k
        self.d2_m = -0.002 * k


def _fill(rec: CycleRecords, ks) -> None:
    for k in ks:
        rec.record(k, 0, float(k), 10.0, _Sample(k), 1.0, 1.1, 1.2, 1.3)


def test_the_buffer_stays_one_chunk_over_a_run_of_many_chunks(tmp_path):
    rec = CycleRecords(100_000, 1, chunk_cycles=64)
    rec.stream_to(tmp_path / "t.npz", 2_000_000)
    most = 0
    for k in range(64 * 50 + 17):
        _fill(rec, [k])
        most = max(most, rec.buffered_cycles)
    assert rec.chunks_done == 50 and rec.buffered_cycles == 17
    assert most < 64  # a full chunk leaves memory at once
    assert (tmp_path / "t.npz.spool").exists() and not (tmp_path / "t.npz").exists()
    rec.close(64 * 50 + 17)
    assert not (tmp_path / "t.npz.spool").exists()
    with np.load(tmp_path / "t.npz") as z:
        assert z["x_m"].shape == (64 * 50 + 17,)
        assert np.array_equal(z["x_m"], np.arange(64 * 50 + 17, dtype=np.float32))
        assert np.array_equal(z["y2_mps"], (np.arange(64 * 50 + 17) + 7.0).astype(np.float32))


def test_gaps_are_zero_and_a_cycle_again_replaces_its_values():
    rec = CycleRecords(40, 1, chunk_cycles=8)
    _fill(rec, [0, 1, 2, 2, 13, 14])  # 2 twice; 3..12 never recorded
    tr = rec.arrays(15, 2_000_000)
    x = tr["x_m"]
    assert x.shape == (15,) and np.array_equal(x[:3], [0, 1, 2]) and not x[3:13].any()
    assert np.array_equal(x[13:], [13, 14])
    with pytest.raises(ValueError, match="already handed on"):
        _fill(rec, [5])


def test_a_streamed_run_writes_the_trace_of_the_same_run_in_memory(tmp_path):
    sc = with_overrides(load_default_scenario(), duration_s=9.0)

    def run(stream: bool):
        app = PlantApp(sc, vehicle_params_for(sc), fixed_current_a=0.95, emit_frames=False)
        if stream:
            app.stream_trace(tmp_path / "trace.npz")
        while not app.done:
            app.begin_cycle()
            app.integrate()
            app.end_cycle(())
        return app

    ref = run(False).trace()
    app = run(True)
    with pytest.raises(ValueError, match="streams to"):
        app.trace()
    app.close_trace()
    with np.load(tmp_path / "trace.npz") as z:
        assert list(z.files) == list(ref)
        for name in ref:
            assert z[name].dtype == ref[name].dtype and np.array_equal(z[name], ref[name]), name
    tf = TraceFile(tmp_path / "trace.npz")
    assert len(tf) == len(ref["t_s"]) and "d1_m" in tf
    parts = list(tf.blocks(("t_s", "d1_m"), block_cycles=1000))
    assert max(len(p["d1_m"]) for p in parts) == 1000
    assert np.array_equal(np.concatenate([p["d1_m"] for p in parts]), ref["d1_m"])
    assert np.array_equal(tf.read("t_s"), ref["t_s"])


def test_a_writer_refuses_a_chunk_of_another_shape(tmp_path):
    w = TraceWriter(tmp_path / "t.npz", ("a", "b"), 4, 2_000_000)
    with pytest.raises(ValueError, match="float32"):
        w.append(np.zeros((2, 3), np.float32))
    w.discard()
    assert not (tmp_path / "t.npz.spool").exists() and not (tmp_path / "t.npz").exists()
