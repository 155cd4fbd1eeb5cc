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


def _local(cases: Sequence[Case], jobs: int) -> Iterator[tuple[Case, object]]:
    if jobs == 1:
        for c in cases:
            yield c, run_case(c)
        return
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

    from tools.studies.sweep import _dask_client

    client = _dask_client(address, timeout_s)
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
