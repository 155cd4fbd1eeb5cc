"""The compiled kernels change no bit: a one-process lockstep run (the loop of
:func:`tools.sil.inprocess.run_loop`) with the ECU app on the pure kernels and on the
compiled ones writes the same bus.log byte for byte, and each run's ecu.json names its kernels.

16 s of the built-in scenario, seed 1: the classifier fills its window and confirms a
level (checked, so the comparison covers the hops and the beta schedule too).
"""

from __future__ import annotations

import json
from argparse import Namespace

import pytest

pytest.importorskip("numba")


def _run(tmp_path, monkeypatch, kernels: str):
    from ecu.__main__ import build_app as build
    from tools.commands import ecu_node
    from tools.sil.inprocess import run_in_process

    def build_with_kernels(args, nvm=None):
        return build(Namespace(**{**vars(args), "kernels": kernels}), nvm)

    # run_loop builds the app through tools.commands.ecu_node.build_app: the kernels choice there
    monkeypatch.setattr(ecu_node, "build_app", build_with_kernels)
    out = tmp_path / kernels
    res = run_in_process(seed=1, out=out, duration_s=16.0, passive=False, plots=False)
    return res, (out / "bus.log").read_bytes(), json.loads((out / "ecu.json").read_text())


def test_pure_and_compiled_lockstep_logs_are_byte_identical(tmp_path, monkeypatch) -> None:
    import dbc

    pure, log_pure, ecu_pure = _run(tmp_path, monkeypatch, "pure")
    comp, log_comp, ecu_comp = _run(tmp_path, monkeypatch, "compiled")
    assert ecu_pure["kernels"] == "pure" and ecu_comp["kernels"] == "compiled"
    assert pure.exit_code == comp.exit_code
    assert len(log_pure) > 100_000
    assert log_pure == log_comp
    # not a vacuous run: the ECU confirmed a road level (classifier hops, beta schedule)
    db = dbc.load_database()
    status = db.get_message_by_name(dbc.MSG_ECU_STATUS)
    levels = set()
    for line in log_pure.splitlines():
        ident, data = line.split()[2].split(b"#")
        if int(ident, 16) == status.frame_id:
            levels.add(status.decode(bytes.fromhex(data.decode()), decode_choices=False)["RoadLevel"])
    assert levels - {15}, levels
