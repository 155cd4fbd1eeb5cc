"""A recorded lockstep SIL log replayed against golden ECU decisions (as opendbc replays drives).

The log (``data/sil_lockstep_12s.log``, made by :mod:`recording`: plant app and ECU app in
closed loop with injected bus faults) is replayed by ``cdc-sil replay``'s library; the test
holds

- the ECU frames the replay produces byte-identical, in order, to the ECU frames in the log;
- the decisions CSV identical to ``data/sil_lockstep_12s.golden-decisions.csv``;
- the replay counts identical to ``data/sil_lockstep_12s.golden-summary.json``.

A change to the ECU's arithmetic, its fault handling, the lockstep step rule or the decisions
format fails here. Regenerate only on purpose: ``pytest tests/regression --update-goldens``
(or ``CDC_SIL_UPDATE_GOLDENS=1``), then review the diff.
"""

from __future__ import annotations

import io
import json

import pytest

import recording

#: summary keys that do not depend on the machine (wall time and speed do)
STABLE_KEYS = ("frames_read", "frames_to_ecu", "steps", "ecu_frames_logged", "ecu_frames_replayed",
               "matches", "mismatches", "first_mismatch", "skipped", "decisions", "sim_time_s")


def _replay():
    from ecu.app import EcuApp
    from ecu.config import EcuConfig
    from ecu.classifier.tables import load_transfer_tables
    from tools.logs.replay import replay_log

    app = EcuApp(EcuConfig(), load_transfer_tables(recording.TABLES_PATH))
    buf = io.StringIO()
    res = replay_log(recording.LOG_PATH, app, decisions=buf)
    return res, buf.getvalue()


@pytest.fixture(scope="module")
def replayed(update_goldens: bool):
    if update_goldens:
        recording.record()
        res, text = _replay()
        recording.GOLDEN_DECISIONS.write_text(text, encoding="utf-8")
        summary = {k: res.summary()[k] for k in STABLE_KEYS}
        recording.GOLDEN_SUMMARY.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    if not recording.LOG_PATH.is_file():
        pytest.fail(f"{recording.LOG_PATH} missing: run pytest tests/regression --update-goldens")
    return _replay()


def test_the_recording_is_small() -> None:
    assert recording.LOG_PATH.stat().st_size < 1_000_000


def test_replay_reproduces_every_logged_ecu_frame(replayed) -> None:
    res, _ = replayed
    assert res.first_mismatch is None, res.first_mismatch.describe()
    assert res.identical and res.matches == res.ecu_frames_logged > 5000


def test_decisions_match_the_golden_file(replayed) -> None:
    _, text = replayed
    golden = recording.GOLDEN_DECISIONS.read_text(encoding="utf-8")
    if text != golden:
        got, want = text.splitlines(), golden.splitlines()
        k = next((i for i, (a, b) in enumerate(zip(got, want)) if a != b), min(len(got), len(want)))
        pytest.fail(f"decisions differ from {recording.GOLDEN_DECISIONS.name} at line {k + 1}: "
                    f"got {got[k] if k < len(got) else '<end>'!r}, golden {want[k] if k < len(want) else '<end>'!r} "
                    f"({len(got)} vs {len(want)} lines); intended? pytest tests/regression --update-goldens")


def test_counts_match_the_golden_summary(replayed) -> None:
    res, _ = replayed
    golden = json.loads(recording.GOLDEN_SUMMARY.read_text(encoding="utf-8"))
    assert {k: res.summary()[k] for k in STABLE_KEYS} == golden


def test_the_recording_exercises_the_fault_paths(replayed) -> None:
    """Guards against a regeneration that silently stops pinning the fault handling."""
    import csv

    _, text = replayed
    rows = list(csv.DictReader(io.StringIO(text)))
    status = [r for r in rows if r["frame"] == "status"]
    cmds = [r for r in rows if r["frame"] == "cmd"]
    last = status[-1]
    n_crc = len(recording.CORRUPT_BODY_CYCLES) + len(recording.CORRUPT_AXLE_CYCLES)
    assert int(last["crc_errors"]) == n_crc
    assert int(last["unknown_ids"]) == 1 and int(last["length_errors"]) == 1
    assert int(last["timeouts"]) > 0
    # the classifier reported a level while the road was clean, and lost it after the faults
    assert any(r["road_level"] != "15" for r in status) and status[-1]["road_level"] == "15"
    # the corrupted axle frame made one step answer two cycles (two commands, one step)
    echoes = [int(r["cycle_echo"]) for r in cmds]
    c = recording.CORRUPT_AXLE_CYCLES[0]
    assert echoes.count(c) == 1 and echoes.count(c + 1) == 1
    t_of = {int(r["cycle_echo"]): r["t_ns"] for r in cmds}
    assert t_of[c] == t_of[c + 1]
    # the lost plant cycles: no command echoes them
    assert not set(recording.LOST_PLANT_CYCLES) & set(echoes)
