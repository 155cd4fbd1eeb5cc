"""Run a list of independent cases in parallel: local processes by default, Dask on request.

A *case* is any picklable object and ``func(case)`` a module-level function that computes
its result; the engine only decides where ``func`` runs. Three engines give identical
results because nothing a case computes depends on where or in which order it runs:

- ``serial``: in this process, in case order (``jobs=1``, or a single chunk);
- ``process``: :class:`concurrent.futures.ProcessPoolExecutor` on the local cores (the
  default, standard library only), workers started by the ``forkserver`` method so that a
  caller with threads (a Dask client, a GUI) cannot deadlock a forked child;
- ``dask``: a running Dask distributed scheduler given by its address
  (``tcp://127.0.0.1:8786``), through :class:`dask.distributed.Client`. Dask is an optional
  extra (``pip install 'cdc-sil[dask]'``), imported only when a scheduler is given.

Seeds belong to the case, never to the worker: :func:`case_seed` and
:func:`case_seed_sequence` turn a case's stable identity (its key parts, e.g.
``("table5", "kt-40", seed_index)``) into a seed with SHA-256 and
:class:`numpy.random.SeedSequence`, so the same case draws the same random numbers on any
engine, any worker count and any chunking. Python's ``hash()`` is salted per process and
must not be used for this.

Cases should be coarse (a vectorised batch of several seeds, or a ``chunksize`` of small
cases), so that process start-up and pickling stay small beside the work. Results come
back in case order; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Callable, Sequence, TypeVar

import numpy as np

from tools.errors import CliError, UsageError

C = TypeVar("C")
R = TypeVar("R")

ENGINES = ("serial", "process", "dask")
#: Seconds a Dask client waits for the scheduler before giving up.
DEFAULT_CONNECT_TIMEOUT_S = 10.0
#: Modules the local workers' fork server imports once (missing ones are skipped).
_PRELOAD = ("numpy", "scipy.signal", "tools.studies.sweep", "plant.simulate", "ecu.classifier.classifiers")
#: Shortest interval between two progress lines [s] (the last case always prints).
PROGRESS_INTERVAL_S = 1.0


class SweepError(CliError):
    """A sweep could not run: unknown engine, Dask missing, scheduler unreachable."""


# --------------------------------------------------------------------------- seeds
def _key_bytes(parts: Sequence[Any]) -> bytes:
    # Canonical JSON: ints, floats (repr-exact), strings, bools, None and nested lists
    # serialise identically in every process and on every platform.
    try:
        return json.dumps(list(parts), sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    except (TypeError, ValueError) as exc:
        raise UsageError(f"case key parts must be JSON scalars or lists, got {parts!r}: {exc}") from None


def case_seed_sequence(*key_parts: Any, root_seed: int = 0) -> np.random.SeedSequence:
    """A :class:`numpy.random.SeedSequence` derived from a case's identity.

    Parameters
    ----------
    *key_parts
        The case's stable identity (strings, ints, floats; e.g. ``"road", 2, 50.0, 3``).
    root_seed : int
        The study's seed (``--seed``); different root seeds give independent streams.

    Returns
    -------
    numpy.random.SeedSequence
        Entropy = the first 128 bits of SHA-256 of the canonical JSON of
        ``[root_seed, *key_parts]``; the same key gives the same sequence everywhere.
    """
    if isinstance(root_seed, bool) or not isinstance(root_seed, int) or root_seed < 0:
        raise UsageError(f"root_seed must be an int >= 0, got {root_seed!r}")
    digest = hashlib.sha256(_key_bytes([root_seed, *key_parts])).digest()
    return np.random.SeedSequence(int.from_bytes(digest[:16], "little"))


def case_seed(*key_parts: Any, root_seed: int = 0) -> int:
    """A 63-bit int seed from a case's identity (for APIs that take an int seed).

    Same derivation as :func:`case_seed_sequence`; ``0 <= seed < 2**63``.
    """
    words = case_seed_sequence(*key_parts, root_seed=root_seed).generate_state(2, np.uint32)
    return (int(words[0]) | (int(words[1]) << 32)) & ((1 << 63) - 1)


def case_rng(*key_parts: Any, root_seed: int = 0) -> np.random.Generator:
    """``numpy.random.Generator(PCG64)`` seeded from a case's identity."""
    return np.random.Generator(np.random.PCG64(case_seed_sequence(*key_parts, root_seed=root_seed)))


# --------------------------------------------------------------------------- options
@dataclass(frozen=True)
class SweepOptions:
    """Where a sweep runs.

    Attributes
    ----------
    jobs : int or None
        Local worker processes; None = the usable cores; 1 = serial in this process.
    scheduler : str or None
        Dask scheduler address; when given, the cases run there and ``jobs`` is ignored.
    progress : bool
        Progress lines on stderr.
    connect_timeout_s : float
        How long to wait for the Dask scheduler [s].
    """

    jobs: int | None = None
    scheduler: str | None = None
    progress: bool = True
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S

    def __post_init__(self) -> None:
        if self.jobs is not None and (isinstance(self.jobs, bool) or not isinstance(self.jobs, int)
                                      or self.jobs < 1):
            raise UsageError(f"jobs must be an int >= 1 (or None for all cores), got {self.jobs!r}")
        if self.scheduler is not None and (not isinstance(self.scheduler, str) or not self.scheduler.strip()):
            raise UsageError(f"scheduler must be an address like tcp://127.0.0.1:8786, got {self.scheduler!r}")
        if not (isinstance(self.connect_timeout_s, (int, float)) and self.connect_timeout_s > 0):
            raise UsageError(f"connect_timeout_s must be > 0, got {self.connect_timeout_s!r}")

    @property
    def engine(self) -> str:
        """``"dask"``, ``"serial"`` or ``"process"`` (before looking at the number of chunks)."""
        if self.scheduler:
            return "dask"
        return "serial" if self.resolved_jobs() == 1 else "process"

    def resolved_jobs(self) -> int:
        """Local worker count: ``jobs`` or the cores this process may use."""
        if self.jobs is not None:
            return self.jobs
        return usable_cores()


def usable_cores() -> int:
    """Cores this process may run on (CPU affinity where the OS reports it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """``--jobs N``, ``--scheduler ADDR`` and ``--quiet`` for commands that run sweeps."""
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="local worker processes (default: all usable cores; 1 = serial)")
    parser.add_argument("--scheduler", default=None, metavar="ADDR",
                        help="run the cases on a Dask distributed scheduler, e.g. tcp://127.0.0.1:8786 "
                             "(needs the optional extra: pip install 'cdc-sil[dask]')")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def options_from_args(args: argparse.Namespace) -> SweepOptions:
    """:class:`SweepOptions` from the arguments of :func:`add_sweep_arguments`."""
    return SweepOptions(jobs=getattr(args, "jobs", None), scheduler=getattr(args, "scheduler", None),
                        progress=not getattr(args, "quiet", False))


# --------------------------------------------------------------------------- progress
class _Progress:
    def __init__(self, label: str, total: int, enabled: bool) -> None:
        self.label, self.total, self.enabled = label, total, enabled
        self.t0 = time.perf_counter()
        self.last = -math.inf
        self.done = 0

    def start(self, where: str) -> None:
        if self.enabled:
            print(f"{self.label}: {self.total} case(s) on {where}", file=sys.stderr, flush=True)

    def add(self, n: int) -> None:
        self.done += n
        now = time.perf_counter()
        if not self.enabled or (now - self.last < PROGRESS_INTERVAL_S and self.done < self.total):
            return
        self.last = now
        el = now - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else float("nan")
        print(f"{self.label}: {self.done}/{self.total} cases ({100.0 * self.done / self.total:.0f} %), "
              f"{el:.1f} s elapsed, ~{eta:.0f} s left", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- engines
def _run_chunk(func: Callable[[Any], Any], chunk: Sequence[Any]) -> list[Any]:
    """Worker entry point: the results of one chunk of cases, in order."""
    return [func(c) for c in chunk]


def _chunks(cases: Sequence[C], chunksize: int) -> list[list[C]]:
    return [list(cases[i:i + chunksize]) for i in range(0, len(cases), chunksize)]


def _serial(func, chunks, prog: _Progress) -> list[list[Any]]:
    prog.start("serial (this process)")
    out = []
    for ch in chunks:
        out.append(_run_chunk(func, ch))
        prog.add(len(ch))
    return out


def _process(func, chunks, workers: int, prog: _Progress) -> list[list[Any]]:
    ctx = multiprocessing.get_context("forkserver")
    # The fork server imports these once (when it first starts, i.e. on the first pool of
    # the process); every worker forked from it then starts with numpy, scipy (2 s to
    # import here) and the case's module already loaded instead of importing them again.
    mod = getattr(func, "__module__", None)
    ctx.set_forkserver_preload([*_PRELOAD, *([mod] if mod and mod != "__main__" else [])])
    results: list[list[Any] | None] = [None] * len(chunks)
    n_workers = min(workers, len(chunks))
    prog.start(f"{n_workers} local process(es)")
    with ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx) as pool:
        pending = {pool.submit(_run_chunk, func, ch): i for i, ch in enumerate(chunks)}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    results[i] = fut.result()
                    prog.add(len(chunks[i]))
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
    return results  # type: ignore[return-value]


def dask_client(address: str, timeout_s: float):
    try:
        from dask.distributed import Client
    except ImportError:
        raise SweepError("--scheduler needs Dask distributed, which is not installed: "
                         "pip install 'cdc-sil[dask]'") from None
    try:
        return Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {address}: {exc}") from None


def _dask(func, chunks, address: str, timeout_s: float, label: str, prog: _Progress) -> list[list[Any]]:
    from dask.distributed import as_completed

    client = dask_client(address, timeout_s)
    try:
        prog.start(f"Dask at {address} ({sum(client.nthreads().values())} worker thread(s))")
        token = hashlib.sha256(f"{label}-{time.time_ns()}-{os.getpid()}".encode()).hexdigest()[:12]
        futures = [client.submit(_run_chunk, func, ch, key=f"{label}-{token}-{i}", pure=False)
                   for i, ch in enumerate(chunks)]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[list[Any] | None] = [None] * len(chunks)
        for fut in as_completed(futures, loop=client.loop):
            i = index[fut.key]
            results[i] = fut.result()
            prog.add(len(chunks[i]))
        return results  # type: ignore[return-value]
    finally:
        client.close()


def run_cases(func: Callable[[C], R], cases: Sequence[C], options: SweepOptions | None = None, *,
              chunksize: int = 1, label: str = "sweep") -> list[R]:
    """Run ``func`` over ``cases`` and return the results in case order.

    Parameters
    ----------
    func : callable
        A module-level function (it is pickled by reference to the worker processes or the
        Dask workers, which must be able to import its module).
    cases : sequence
        Picklable cases; each carries everything ``func`` needs, including its seed key.
    options : SweepOptions, optional
        Engine and worker count; default all local cores.
    chunksize : int
        Cases per task (>= 1): raise it when single cases are small.
    label : str
        Name in progress lines and Dask task keys.

    Returns
    -------
    list
        ``[func(c) for c in cases]``, whatever the engine.

    Raises
    ------
    SweepError
        Dask requested but not installed, or its scheduler unreachable.
    Exception
        The first exception a case raised, re-raised here with a note naming the chunk.
    """
    opts = options or SweepOptions()
    if isinstance(chunksize, bool) or not isinstance(chunksize, int) or chunksize < 1:
        raise UsageError(f"chunksize must be an int >= 1, got {chunksize!r}")
    cases = list(cases)
    if not cases:
        return []
    chunks = _chunks(cases, chunksize)
    engine = opts.engine
    if engine == "process" and len(chunks) == 1:
        engine = "serial"
    prog = _Progress(label, len(cases), opts.progress)
    try:
        if engine == "serial":
            parts = _serial(func, chunks, prog)
        elif engine == "process":
            parts = _process(func, chunks, opts.resolved_jobs(), prog)
        else:
            parts = _dask(func, chunks, opts.scheduler, opts.connect_timeout_s, label, prog)
    except SweepError:
        raise
    except Exception as exc:
        exc.add_note(f"raised by a case of sweep {label!r} on the {engine} engine")
        raise
    return [r for part in parts for r in part]
