"""A whole one-process lockstep run (plant, integer ECU, bus logger) on the pure and on the
compiled plant path: the bus.log byte for byte the same, and plant.json says which path ran.

A rough road at speed, so that the run goes through the stops as well as the free travel.
"""

from __future__ import annotations

import json

import pytest

pytest.importorskip("numba")

SCENARIO = """
name = "plant kernels: D then E"
seed = 11
mode = "lockstep"
duration_s = 3.0

[[road]]
level = "D"
length_m = 30.0
v_kmh = 90.0

[[road]]
level = "E"
length_m = 60.0
v_kmh = 90.0
"""


def _run(tmp_path, kernels: str):
    from tools.sil.inprocess import run_in_process

    scenario = tmp_path / "rough.toml"
    scenario.write_text(SCENARIO)
    res = run_in_process(scenario, None, tmp_path / kernels, plots=False, passive=False, kernels=kernels)
    return res.out


@pytest.mark.slow
def test_pure_and_compiled_plant_give_the_same_bus_log(tmp_path):
    pure = _run(tmp_path, "pure")
    compiled = _run(tmp_path, "compiled")
    log = (pure / "bus.log").read_bytes()
    assert len(log.splitlines()) > 3000  # 1500 cycles of frames and commands
    assert (compiled / "bus.log").read_bytes() == log
    stats = {k: json.loads((d / "plant.json").read_text()) for k, d in (("pure", pure), ("compiled", compiled))}
    assert stats["pure"]["kernels"] == "pure" and stats["compiled"]["kernels"] == "compiled"
    assert stats["pure"]["app"] == stats["compiled"]["app"]  # counters, comfort, model range, events
    mr = stats["pure"]["app"]["model_range"]
    assert mr["time_at_bump_stop_s"] > 0 and mr["time_at_rebound_stop_s"] > 0 and mr["lift_off_cycles"] > 0
