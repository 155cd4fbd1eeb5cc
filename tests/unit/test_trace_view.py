"""tools.sil.trace_view: the run's end reads the trace block by block, as whole arrays would give it."""

from __future__ import annotations

import numpy as np

from plant.app.trace_file import TraceFile
from tools.sil import trace_view as tv


def _trace(n: int, seed: int = 3) -> dict:
    rng = np.random.default_rng(seed)
    return {"t_s": np.arange(n) * 0.002, "x_m": np.cumsum(rng.random(n)).astype(np.float32),
            "d1_m": rng.normal(size=n).astype(np.float32), "d2_m": rng.normal(size=n).astype(np.float32)}


def test_largest_abs_is_numpys_argmax_across_blocks_nan_first(tmp_path):
    tr = _trace(200_003)
    d = np.maximum(np.abs(tr["d1_m"]), np.abs(tr["d2_m"]))
    i = int(np.argmax(d))
    tr["d2_m"][i + 70_000] = d[i]  # a tie in a later block: the first one wins
    np.savez_compressed(tmp_path / "t.npz", **tr)
    for trace in (tr, TraceFile(tmp_path / "t.npz")):
        assert tv.largest_abs(trace, "d1_m", "d2_m") == (i, float(d[i]))
    tr["d1_m"][150_000] = np.nan
    assert tv.largest_abs(tr, "d1_m", "d2_m")[0] == int(np.argmax(np.maximum(np.abs(tr["d1_m"]),
                                                                           np.abs(tr["d2_m"]))))
    assert tv.largest_abs({"d1_m": np.zeros(0), "d2_m": np.zeros(0)}, "d1_m", "d2_m") is None


def test_values_at_and_a_short_envelope_are_the_arrays_themselves(tmp_path):
    tr = _trace(140_000)
    np.savez_compressed(tmp_path / "t.npz", **tr)
    tf = TraceFile(tmp_path / "t.npz")
    ks = [0, 65_535, 65_536, 139_999, 7]
    assert np.array_equal(tv.values_at(tf, "x_m", ks), tr["x_m"][ks].astype(float))
    t, y = tv.envelope(tf, "x_m", max_points=200_000)
    assert np.array_equal(t, tr["t_s"]) and np.array_equal(y, tr["x_m"])


def test_a_long_envelope_keeps_every_buckets_extremes_in_time_order():
    tr = _trace(100_001)
    t, y = tv.envelope(tr, "d1_m", max_points=1000)
    assert len(y) <= 1000 and np.all(np.diff(t) > 0)
    assert y.max() == tr["d1_m"].max() and y.min() == tr["d1_m"].min()
    size = -(-100_001 // 500)
    k = np.rint(t / 0.002).astype(int)
    for b in (0, 17, 326, 100_000 // size):  # each bucket's points are its minimum and maximum
        seg = tr["d1_m"][b * size:(b + 1) * size]
        got = y[(k >= b * size) & (k < (b + 1) * size)]
        assert sorted(got.tolist()) == sorted({float(seg.min()), float(seg.max())})
