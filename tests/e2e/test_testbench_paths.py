"""A library fault scenario run by the bench both ways, in one process and as processes: the
same verdicts, the same fault episodes, and the same bus.log byte for byte (the one-process
mode makes the processes' lockstep calls in their order, :mod:`tools.sil.inprocess`)."""

from __future__ import annotations

import json

import pytest

from fault_procs import kill_mentioning
from tools.testbench.library import library_dir
from tools.testbench.runner import run_test

pytestmark = pytest.mark.slow

#: a plant transmitter fault (stick a sensor signal) in lockstep: runs in one process by default
SCENARIO = "fault_stick_accaxlefront.toml"


def test_a_fault_scenario_has_the_same_verdicts_and_bus_log_either_way(tmp_path):
    path = library_dir() / SCENARIO
    try:
        fast = run_test(path, tmp_path / "one")
        slow = run_test(path, tmp_path / "processes", processes=True)
    finally:
        kill_mentioning(str(tmp_path))
    assert (fast.runner, slow.runner) == ("in-process", "processes")
    assert fast.error is None and slow.error is None, (fast.error, slow.error)
    assert fast.run_exit_code == slow.run_exit_code == 0
    assert fast.verdicts and fast.verdicts == slow.verdicts
    assert fast.passed and slow.passed
    episodes = [json.loads((tmp_path / d / "summary.json").read_text())["testbench"]["fault_episodes"]
                for d in ("one", "processes")]
    assert episodes[0] == episodes[1] and episodes[0][0]["kind"] == "stick"
    one, procs = ((tmp_path / d / "bus.log").read_bytes() for d in ("one", "processes"))
    assert one and one == procs


def test_the_bench_row_counts_the_scenarios_and_their_logged_frames(tmp_path):
    import argparse

    from tools.benchmarks import test as bench_test

    parser = argparse.ArgumentParser()
    bench_test.add_arguments(parser)
    figures = tmp_path / "bench.json"
    args = parser.parse_args([SCENARIO.removesuffix(".toml"), "--jobs", "1", "--no-processes", "--json", str(figures)])
    assert bench_test.run(args) == 0
    fig = json.loads(figures.read_text())
    chosen = fig["chosen"]
    assert (chosen["scenarios"], chosen["passed"], chosen["runners"]) == (1, 1, {"in-process": 1, "processes": 0})
    # 6 s of 2 ms cycles: at least the plant's axle frame (the cycle's clock) and the ECU's command each cycle
    assert chosen["frames"] >= 2 * 3000 and chosen["frames_per_s"] > 0
    assert "processes" not in fig
