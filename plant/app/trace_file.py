"""The plant's per-cycle trace on disk, written and read a chunk of cycles at a time.

A run's trace (:class:`plant.app.records.CycleRecords`: 14 float32 signals per 2 ms cycle,
about 100 MB for an hour) never has to be in memory whole:

- :class:`TraceWriter` appends each full chunk of cycles (``(n_fields, chunk_cycles)``
  float32, C order) to a spool file beside the destination (``NAME.spool``), then
  :meth:`TraceWriter.close` turns the spool into the ``.npz`` the readers know (what
  ``numpy.savez_compressed`` writes: one deflated ``NAME.npy`` member per signal, ``t_s``
  float64 first, then the signals in their order, float32), one signal at a time through a
  buffer of one chunk, and removes the spool. The ``.npz`` appears whole or not at all.
- :class:`TraceFile` reads such a ``.npz`` (or any ``.npz`` of 1-D arrays of one length) in
  blocks of cycles: :meth:`TraceFile.blocks` never holds more than a block of each signal
  asked for.

Memory: one chunk while the run goes, one chunk (writing) or one block (reading) at the end,
whatever the run's length.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

#: cycles per block when a whole signal is read or copied through memory
BLOCK_CYCLES = 65_536
#: the time axis's name and dtype in the file (the cycles' start times [s])
TIME_FIELD = "t_s"


def time_block(k0: int, n: int, cycle_ns: int) -> np.ndarray:
    """Start times [s] of cycles ``k0 .. k0 + n - 1`` (float64, as ``arange(k) * cycle_s``)."""
    return np.arange(k0, k0 + n) * (cycle_ns * 1e-9)


def _header(dtype: np.dtype, n: int) -> dict:
    return {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False, "shape": (n,)}


class TraceWriter:
    """A trace streamed to ``path`` (.npz) in chunks of ``chunk_cycles`` cycles (module doc).

    Parameters
    ----------
    path : str or Path
        The ``.npz`` to write at :meth:`close`.
    fields : sequence of str
        The signals, in the order of a chunk's rows.
    chunk_cycles : int
        Cycles per chunk (every chunk in the spool is this long; the last one is cut at close).
    cycle_ns : int
        The control cycle [ns] (for ``t_s``).
    """

    def __init__(self, path: str | Path, fields: Sequence[str], chunk_cycles: int, cycle_ns: int) -> None:
        self.path = Path(path)
        self.fields = tuple(fields)
        self.chunk_cycles = int(chunk_cycles)
        self.cycle_ns = int(cycle_ns)
        self.spool_path = self.path.with_name(self.path.name + ".spool")
        self._spool = open(self.spool_path, "wb")
        self.chunks = 0

    def append(self, chunk: np.ndarray) -> None:
        """One chunk of ``(len(fields), chunk_cycles)`` float32 values (cycles not run are zero)."""
        if chunk.shape != (len(self.fields), self.chunk_cycles) or chunk.dtype != np.float32:
            raise ValueError(f"a chunk is ({len(self.fields)}, {self.chunk_cycles}) float32, "
                             f"got {chunk.shape} {chunk.dtype}")
        self._spool.write(np.ascontiguousarray(chunk).data)
        self.chunks += 1

    def close(self, n_cycles: int) -> Path:
        """Write the ``.npz`` of the first ``n_cycles`` cycles from the spool; remove the spool."""
        self._spool.close()
        n = max(0, min(int(n_cycles), self.chunks * self.chunk_cycles))
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            with open(self.spool_path, "rb") as spool, \
                    zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
                self._write_time(zf, n)
                for i, name in enumerate(self.fields):
                    self._write_field(zf, spool, i, name, n)
            os.replace(tmp, self.path)
        finally:
            tmp.unlink(missing_ok=True)
            self.spool_path.unlink(missing_ok=True)
        return self.path

    def discard(self) -> None:
        """Close and remove the spool without writing the ``.npz``."""
        self._spool.close()
        self.spool_path.unlink(missing_ok=True)

    def _write_time(self, zf: zipfile.ZipFile, n: int) -> None:
        with zf.open(TIME_FIELD + ".npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_1_0(fh, _header(np.float64, n))
            for k0 in range(0, n, BLOCK_CYCLES):
                fh.write(time_block(k0, min(BLOCK_CYCLES, n - k0), self.cycle_ns).data)

    def _write_field(self, zf: zipfile.ZipFile, spool, i: int, name: str, n: int) -> None:
        cc, item = self.chunk_cycles, np.dtype(np.float32).itemsize
        with zf.open(name + ".npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_1_0(fh, _header(np.float32, n))
            for c in range(-(-n // cc)):
                spool.seek((c * len(self.fields) + i) * cc * item)
                want = min(cc, n - c * cc)
                fh.write(spool.read(want * item))


class TraceFile:
    """A trace ``.npz`` read in blocks of cycles (module doc). The file is opened for each
    read and closed after it: nothing to close.

    Attributes
    ----------
    fields : tuple of str
        The signals in the file (``t_s`` among them).
    n : int
        Cycles (the length of every signal).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._members: dict[str, tuple[str, np.dtype]] = {}
        lengths = set()
        with zipfile.ZipFile(self.path) as zf:
            for member in zf.namelist():
                if not member.endswith(".npy"):
                    continue
                with zf.open(member) as fh:
                    shape, dtype = self._read_header(fh)
                if len(shape) != 1:
                    raise ValueError(f"{self.path}: {member} is not 1-D (shape {shape})")
                lengths.add(shape[0])
                self._members[member[:-4]] = (member, dtype)
        if len(lengths) > 1:
            raise ValueError(f"{self.path}: the signals differ in length ({sorted(lengths)})")
        self.fields = tuple(self._members)
        self.n = lengths.pop() if lengths else 0

    @staticmethod
    def _read_header(fh) -> tuple[tuple[int, ...], np.dtype]:
        version = np.lib.format.read_magic(fh)
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = read(fh)
        if fortran and len(shape) > 1:
            raise ValueError("a Fortran-ordered array is not a trace signal")
        return shape, dtype

    def __contains__(self, name: object) -> bool:
        return name in self._members

    def __len__(self) -> int:
        return self.n

    def __bool__(self) -> bool:  # a trace file, even of no cycles, is a trace (unlike {})
        return True

    def blocks(self, names: Sequence[str], block_cycles: int = BLOCK_CYCLES) -> Iterator[dict[str, np.ndarray]]:
        """``{name: values}`` for consecutive blocks of at most ``block_cycles`` cycles, in order."""
        missing = [n for n in names if n not in self._members]
        if missing:
            raise KeyError(f"{self.path} has no signal {', '.join(missing)} (it has {', '.join(self.fields)})")
        with zipfile.ZipFile(self.path) as zf:
            handles = {}
            try:
                for name in names:
                    fh = zf.open(self._members[name][0])
                    handles[name] = fh
                    self._read_header(fh)
                for k0 in range(0, self.n, block_cycles):
                    m = min(block_cycles, self.n - k0)
                    out = {}
                    for name, fh in handles.items():
                        dtype = self._members[name][1]
                        out[name] = np.frombuffer(fh.read(m * dtype.itemsize), dtype=dtype, count=m)
                    yield out
            finally:
                for fh in handles.values():
                    fh.close()

    def read(self, name: str) -> np.ndarray:
        """One whole signal (in memory: for a short trace, or one the caller needs whole)."""
        parts = [b[name] for b in self.blocks((name,))]
        return np.concatenate(parts) if parts else np.zeros(0, self._members[name][1])
