"""`cdc-sil budget` / `cdc-sil bench ecu`: counting integers, the budget's figures, exit codes."""

from __future__ import annotations

import json

import pytest

from ecu.config import EcuConfig
from ecu.controller import HybridControllerQ, SensorSampleQ
from tools.cli import main
from tools.commands.budget import (RAM_TARGET_BYTES, ROM_TARGET_BYTES, CountingInt, _ACTIVE, _Counts,
                                   compute_budget, control_cycle_ops)


def test_counting_int_counts_each_operation() -> None:
    c = _Counts()
    _ACTIVE.append(c)
    try:
        a = CountingInt(7)
        r = ((a * 3 + 5) >> 1) - (2 & a)
        ok = r > 0
    finally:
        _ACTIVE.pop()
    assert r == 11 and type(r) is CountingInt and ok is True
    assert c.n == {"mul": 1, "add": 2, "shift": 1, "div": 0, "logic": 1, "cmp": 1}


def test_control_path_is_integer_only_and_counted() -> None:
    ctrl = HybridControllerQ(EcuConfig())
    for k in range(50):
        o = ctrl.step(k * 2_000_000, SensorSampleQ(900 - 40 * k, -300 + 20 * k, 150 - 7 * k, -60 + 3 * k), 3)
    state = [*ctrl.estimator._v, *ctrl.estimator._dc, *ctrl._prev_ma, o.i_front_ma, o.beta_q15]
    assert all(type(x) is int for x in state), [type(x) for x in state]
    ops = control_cycle_ops(EcuConfig(), cycles=60)
    # a few hundred integer operations per cycle: 4 integrators, 2 laws, 2 inverse maps
    assert 100 < ops["mean"] <= ops["max"] < 1000
    assert ops["max_by_kind"]["div"] >= 4  # two divisions per corner in the inverse map


def test_budget_within_targets() -> None:
    b = compute_budget()
    names = [c.name for c in b.components]
    assert names == ["velocity_estimator", "damper_map", "controller_logic", "app_io", "diag_isotp", "diag_dtc",
                     "diag_server", "classifier_axle", "classifier_body",
                     "classifier_fusion"]   # the default classifier is fused
    assert b.ram <= RAM_TARGET_BYTES and b.rom <= ROM_TARGET_BYTES
    assert b.components[1].rom >= 4 * 385
    assert b.classifier_ops["per_window_at_50kmh"] > b.classifier_ops["per_hop"] > 0


def test_budget_command_exit_codes(capsys) -> None:
    assert main(["budget"]) == 0
    out = capsys.readouterr().out
    assert "total" in out and "OK:" in out
    assert main(["budget", "--ram-kib", "1"]) == 1
    assert "FAIL: RAM" in capsys.readouterr().out
    assert main(["budget", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["ram_bytes"] == sum(c["ram"] for c in d["components"])
    assert main(["budget", "--ram-kib", "0"]) == 2


@pytest.mark.slow
def test_bench_ecu_runs(capsys) -> None:
    assert main(["bench", "ecu", "--cycles", "1200", "--calls", "200", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    # the figures themselves are the benchmark's to print, not a test's to bound
    assert d["app_internal_faults"] == 0
    assert d["app_step_full_cycle"]["n"] == d["controller_step"]["n"] == 1200 - 10  # all but the warm-up
    assert set(d["frame_path_us"]) == {"encode_raw", "decode_raw", "raw_codec_decode", "e2e_protect", "e2e_check"}
    assert main(["bench", "ecu", "--calls", "0"]) == 2


def test_fused_budget_shares_the_fft_scratch_and_fits() -> None:
    from ecu.classifier.config import default_config
    from ecu.classifier.budget import SHARED_RAM
    from tools.commands.budget import classifier_figures

    b = compute_budget(EcuConfig(classifier_sensor="fused"))
    comps = {c.name: c for c in b.components}
    assert list(comps)[-3:] == ["classifier_axle", "classifier_body", "classifier_fusion"]
    assert b.ram <= RAM_TARGET_BYTES and b.rom <= ROM_TARGET_BYTES
    body_alone, _o, _n = classifier_figures(default_config("body"))
    shared = sum(int(p.split()[-1]) for p in body_alone.detail.split("; ROM")[0][4:].split(", ")
                 if p.split()[0] in SHARED_RAM)
    assert shared == 12 * 512 and comps["classifier_body"].ram == body_alone.ram - shared
    # staggered hops: the worst cycle runs one hop, not two
    assert b.classifier_ops["per_hop"] == max(b.classifier_ops["per_hop"], b.classifier_ops["body"]["per_hop"])
