"""Test scenarios run side by side: local worker processes, or a Dask cluster, results as they come.

The engines are the studies' (:mod:`tools.studies.sweep`): ``--jobs N`` local processes
started by the ``forkserver`` method (bounded by the usable CPUs, :func:`tools.outputs.check_jobs`),
or ``--scheduler ADDR`` on a running Dask distributed scheduler. Each case is one scenario
file and its run folder; :func:`tools.testbench.runner.run_test` computes its verdicts from
its own bus log wherever it runs, so the verdicts are the same on every engine. Unlike a
study, a suite hands back each result as it completes, for the table printed as it goes.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence


@dataclass(frozen=True)
class Case:
    """One scenario of a suite: its file (or TestSpec) and its run folder."""

    index: int
    spec: object
    out: str
    plots: bool = False
    #: the multi-process path even where one process would do (``cdc-sil test --processes``)
    processes: bool = False


def run_case(case: Case):
    """Worker entry point: :func:`tools.testbench.runner.run_test` of one case."""
    from tools.testbench.runner import run_test

    return run_test(case.spec, case.out, plots=case.plots, processes=case.processes)


def measures_time(case: Case) -> bool:
    """True for a realtime scenario: its verdicts depend on the wall clock, so it runs alone."""
    from tools.testbench.spec import load_test

    spec = load_test(case.spec) if isinstance(case.spec, (str, Path)) else case.spec
    return spec.scenario.mode == "realtime"


def _local(cases: Sequence[Case], jobs: int) -> Iterator[tuple[Case, object]]:
    """With ``jobs`` > 1 the lockstep cases run side by side, then each realtime case alone:
    a realtime ECU beside another scenario's processes on a 2-core machine misses its
    deadlines for the neighbour's sake, which is no verdict on the ECU."""
    if jobs > 1:
        alone = [c for c in cases if measures_time(c)]
        together = [c for c in cases if c not in alone]
    else:
        alone, together = list(cases), []
    if together:
        yield from _pool(together, jobs)
    for c in alone:
        yield c, run_case(c)


def _pool(cases: Sequence[Case], jobs: int) -> Iterator[tuple[Case, object]]:
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["numpy", "tools.testbench.runner"])
    with ProcessPoolExecutor(max_workers=min(jobs, len(cases)), mp_context=ctx) as pool:
        pending = {pool.submit(run_case, c): c for c in cases}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield pending.pop(fut), fut.result()
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def _dask(cases: Sequence[Case], address: str, timeout_s: float) -> Iterator[tuple[Case, object]]:
    from dask.distributed import as_completed

    from tools.studies.sweep import dask_client

    client = dask_client(address, timeout_s)
    try:
        futures = {client.submit(run_case, c, key=f"cdc-sil-test-{c.index}-{id(c)}", pure=False): c for c in cases}
        for fut in as_completed(list(futures), loop=client.loop):
            yield futures[fut], fut.result()
    finally:
        client.close()


def run_suite(cases: Sequence[Case], *, jobs: int = 1, scheduler: str | None = None,
              connect_timeout_s: float = 10.0, on_start: Callable[[str], None] | None = None
              ) -> Iterator[tuple[Case, object]]:
    """``(case, TestResult)`` for every case, in the order they finish."""
    if scheduler:
        if on_start:
            on_start(f"Dask at {scheduler}")
        yield from _dask(cases, scheduler, connect_timeout_s)
        return
    if on_start:
        on_start("this process" if jobs == 1 else f"{min(jobs, len(cases))} local process(es)")
    yield from _local(cases, jobs)
