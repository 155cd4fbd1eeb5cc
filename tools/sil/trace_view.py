"""What the end of a run reads of the plant's trace, a block of cycles at a time.

A trace is either a mapping of equally long arrays (``PlantApp.trace()``, a test's dict) or
a :class:`plant.app.trace_file.TraceFile` on ``trace.npz``; every function here reads both
through :func:`blocks`, so a long run's trace is never in memory whole:

- :func:`values_at`: one signal at given cycles (the classifier windows' positions);
- :func:`largest_abs`: the cycle of the largest ``max(|a|, |b|)`` (the deflection verdict);
- :func:`envelope`: a signal for a plot, at most ``max_points`` points: the whole signal
  when it is that short, else the minimum and the maximum of each of ``max_points / 2``
  equal buckets of cycles, in time order (what a line plot of every point shows at a
  figure's resolution).
"""

from __future__ import annotations

import math
from typing import Iterator, Mapping, Sequence

import numpy as np

from plant.app.trace_file import BLOCK_CYCLES, TraceFile

#: points of a plotted signal before :func:`envelope` reduces it (100 s of 2 ms cycles)
PLOT_POINTS = 50_000


def open_trace(path) -> TraceFile | dict:
    """The trace file at ``path`` (read lazily), or an empty dict when it is missing or unreadable."""
    import zipfile

    try:
        return TraceFile(path)
    except (OSError, ValueError, zipfile.BadZipFile):
        return {}


def length(trace) -> int:
    """Cycles in ``trace``."""
    if isinstance(trace, TraceFile):
        return trace.n
    return len(next(iter(trace.values()))) if trace else 0


def blocks(trace, names: Sequence[str], block_cycles: int = BLOCK_CYCLES) -> Iterator[dict[str, np.ndarray]]:
    """``{name: values}`` for consecutive blocks of ``trace`` (see the module doc)."""
    if isinstance(trace, TraceFile):
        yield from trace.blocks(names, block_cycles)
        return
    arrays = {n: np.asarray(trace[n]) for n in names}
    n = min((len(a) for a in arrays.values()), default=0)
    for k0 in range(0, n, block_cycles):
        yield {name: a[k0:k0 + block_cycles] for name, a in arrays.items()}


def values_at(trace, name: str, cycles: Sequence[int]) -> np.ndarray:
    """``trace[name][cycles]`` (float64), read block by block; ``cycles`` within the trace."""
    idx = np.asarray(cycles, dtype=np.int64)
    out = np.zeros(idx.shape)
    k0 = 0
    for b in blocks(trace, (name,)):
        v = b[name]
        sel = (idx >= k0) & (idx < k0 + len(v))
        out[sel] = v[idx[sel] - k0]
        k0 += len(v)
    return out


def largest_abs(trace, a: str, b: str) -> tuple[int, float] | None:
    """``(cycle, value)`` of the largest ``max(|a|, |b|)`` as ``np.argmax`` finds it (the first
    maximum, the first NaN if any); None for an empty trace."""
    best: tuple[int, float] | None = None
    k0 = 0
    for blk in blocks(trace, (a, b)):
        d = np.maximum(np.abs(blk[a]), np.abs(blk[b]))
        if d.size:
            i = int(np.argmax(d))
            v = float(d[i])
            if best is None or (not math.isnan(best[1]) and (math.isnan(v) or v > best[1])):
                best = (k0 + i, v)
        k0 += d.size
    return best


def envelope(trace, name: str, max_points: int = PLOT_POINTS, time: str = "t_s") -> tuple[np.ndarray, np.ndarray]:
    """``(t, values)`` of ``name`` for a plot, at most ``max_points`` points (module doc)."""
    n = length(trace)
    buckets = max(1, max_points // 2)
    if n <= max_points:
        parts = list(blocks(trace, (time, name)))
        if not parts:
            return np.zeros(0), np.zeros(0)
        return np.concatenate([p[time] for p in parts]), np.concatenate([p[name] for p in parts])
    size = -(-n // buckets)
    ts, ys = [], []
    for blk in blocks(trace, (time, name), block_cycles=size * max(1, BLOCK_CYCLES // size)):
        t, y = blk[time], blk[name]
        for j0 in range(0, len(y), size):
            seg = y[j0:j0 + size]
            lo, hi = int(np.argmin(seg)), int(np.argmax(seg))
            for j in sorted({lo, hi}):
                ts.append(t[j0 + j])
                ys.append(seg[j])
    return np.asarray(ts, dtype=np.float64), np.asarray(ys)


def has(trace: Mapping | TraceFile, *names: str) -> bool:
    """True when every one of ``names`` is in ``trace``."""
    return all(n in trace for n in names)
