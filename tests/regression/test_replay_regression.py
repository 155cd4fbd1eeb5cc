"""A recorded lockstep SIL log replayed against golden ECU decisions (as opendbc replays drives).

The recording (made by :mod:`recording`: plant app and the shipped ECU app, fused classifier
on the packaged transfer tables, in closed loop with injected bus faults) is replayed by
``cdc-sil replay``'s library; the test holds

- the ECU frames the replay produces byte-identical, in order, to the ECU frames in the log;
- the recording itself identical to the one the goldens were made from (its SHA-256);
- the status decisions (level, estimate, beta, fault bits and counters every 100 ms)
  identical to ``data/fused_33s.golden-status.csv``;
- the fused classifier's output of every hop (confirmed and raw level, which sensors it
  used, estimate, cost, fault bits) identical to ``data/fused_33s.golden-outputs.csv``;
- the command decisions identical, second by second, to the digests of
  ``data/fused_33s.golden-commands.csv``;
- the replay counts identical to ``data/fused_33s.golden-summary.json``.

A change to the ECU's arithmetic, its classifier, its fault handling, the lockstep step rule
or the decisions format fails here. Regenerate only on purpose: ``pytest tests/regression
--update-goldens`` (or ``CDC_SIL_UPDATE_GOLDENS=1``), then review the diff.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json

import pytest

import recording

pytestmark = pytest.mark.slow  # the recording is made again: 33 s simulated, then replayed
#: summary keys that do not depend on the machine (wall time and speed do)
STABLE_KEYS = ("frames_read", "frames_to_ecu", "steps", "ecu_frames_logged", "ecu_frames_replayed",
               "matches", "mismatches", "first_mismatch", "skipped", "decisions", "sim_time_s")
LEVELS = "ABCDEFGH"
USED = {0: "axle", 1: "body", 2: "both"}
OUTPUT_COLUMNS = ("t_ns", "level", "raw_level", "used", "valid", "log_gd_q10", "error_q6", "n_segments", "band",
                  "fault_bits", "held_permille", "clipped_permille")
COMMAND_COLUMNS = ("second", "rows", "first_echo", "last_echo", "i_front_sum_ma", "i_rear_sum_ma", "i_min_ma",
                   "i_max_ma", "status_or", "sha256_16")


class _Watched:
    """The ECU app, with every new classifier output it takes noted (a replay's app)."""

    def __init__(self, app) -> None:
        self.app, self.config, self.outputs = app, app.config, []

    def step(self, t_ns: int, frames):
        before = self.app.last_classifier
        out = self.app.step(t_ns, frames)
        c = self.app.last_classifier
        if c is not None and c is not before:
            self.outputs.append((t_ns, c))
        return out


def _level(k: int) -> str:
    return LEVELS[k] if 0 <= k < 8 else "?"


def _outputs_csv(outputs) -> str:
    lines = [",".join(OUTPUT_COLUMNS)]
    for t_ns, c in outputs:
        lines.append(",".join(str(v) for v in (
            t_ns, _level(c.level), _level(c.raw_level), USED[c.sensor] if c.valid else "-", int(c.valid),
            c.log_gd_q10, c.error_q6, c.n_segments, c.band, c.fault_bits, c.held_permille, c.clipped_permille)))
    return "\n".join(lines) + "\n"


def _split(decisions: str) -> tuple[str, list[str]]:
    """(the header and status rows as CSV text, the command rows)."""
    lines = decisions.splitlines()
    status = [lines[0]] + [ln for ln in lines[1:] if ln.split(",", 2)[1] == "status"]
    return "\n".join(status) + "\n", [ln for ln in lines[1:] if ln.split(",", 2)[1] == "cmd"]


def _commands_csv(cmd_rows: list[str]) -> str:
    """One digest line per simulated second of command rows."""
    by_s: dict[int, list[str]] = {}
    for ln in cmd_rows:
        by_s.setdefault(int(ln.split(",", 1)[0]) // 1_000_000_000, []).append(ln)
    lines = [",".join(COMMAND_COLUMNS)]
    for s, rows in sorted(by_s.items()):
        f = [r.split(",") for r in rows]
        i_f, i_r = [int(x[3]) for x in f], [int(x[4]) for x in f]
        st = 0
        for x in f:
            st |= int(x[5])
        digest = hashlib.sha256("\n".join(rows).encode()).hexdigest()[:16]
        lines.append(",".join(str(v) for v in (s, len(rows), f[0][2], f[-1][2], sum(i_f), sum(i_r),
                                               min(i_f + i_r), max(i_f + i_r), st, digest)))
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module", params=["pure", "compiled"])
def replayed(request: pytest.FixtureRequest, update_goldens: bool, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The recording made and replayed with the ECU on the pure and on the compiled kernels
    (ecu.kernels): the same goldens hold both, the recording's hash included."""
    from tools.logs.replay import replay_log

    kernels = request.param
    if kernels == "compiled":
        pytest.importorskip("numba")
    log = tmp_path_factory.mktemp("regression") / f"{recording.NAME}.log"
    counts = recording.record(log, kernels)
    app = _Watched(recording.ecu_app(kernels))
    assert app.app.kernels == kernels
    buf = io.StringIO()
    res = replay_log(log, app, decisions=buf)
    status, cmd_rows = _split(buf.getvalue())
    got = {"res": res, "counts": counts, "status": status, "cmd_rows": cmd_rows, "commands": _commands_csv(cmd_rows),
           "outputs": _outputs_csv(app.outputs), "sha256": hashlib.sha256(log.read_bytes()).hexdigest(),
           "summary": {k: res.summary()[k] for k in STABLE_KEYS}}
    got["summary"].update(recording_sha256=got["sha256"], recording_lines=counts["lines"],
                          plant_deadline_misses=counts["deadline_misses"])
    if update_goldens:
        recording.DATA.mkdir(parents=True, exist_ok=True)
        recording.GOLDEN_STATUS.write_text(status, encoding="utf-8")
        recording.GOLDEN_COMMANDS.write_text(got["commands"], encoding="utf-8")
        recording.GOLDEN_OUTPUTS.write_text(got["outputs"], encoding="utf-8")
        recording.GOLDEN_SUMMARY.write_text(json.dumps(got["summary"], indent=2) + "\n", encoding="utf-8")
    for p in (recording.GOLDEN_STATUS, recording.GOLDEN_COMMANDS, recording.GOLDEN_OUTPUTS, recording.GOLDEN_SUMMARY):
        if not p.is_file():
            pytest.fail(f"{p} missing: run pytest tests/regression --update-goldens")
    return got


def _same_text(got: str, path) -> None:
    golden = path.read_text(encoding="utf-8")
    if got != golden:
        a, b = got.splitlines(), golden.splitlines()
        k = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
        pytest.fail(f"differs from {path.name} at line {k + 1}: got {a[k] if k < len(a) else '<end>'!r}, golden "
                    f"{b[k] if k < len(b) else '<end>'!r} ({len(a)} vs {len(b)} lines); intended? "
                    f"pytest tests/regression --update-goldens")


def test_the_goldens_are_small() -> None:
    """Only what must be stored is: the recording is made again by the test."""
    sizes = {p.name: p.stat().st_size for p in recording.DATA.iterdir()}
    assert sum(sizes.values()) < 64_000, sizes
    assert not [n for n in sizes if n.endswith((".log", ".asc", ".blf"))], sizes


def test_the_recording_is_the_one_the_goldens_were_made_from(replayed) -> None:
    golden = json.loads(recording.GOLDEN_SUMMARY.read_text(encoding="utf-8"))
    assert replayed["sha256"] == golden["recording_sha256"], (
        "the recording itself changed (plant, scenario, codec or fault injection, or the ECU's frames in it): "
        "the decision tests below then compare another input; intended? pytest tests/regression --update-goldens")


def test_replay_reproduces_every_logged_ecu_frame(replayed) -> None:
    res = replayed["res"]
    assert res.first_mismatch is None, res.first_mismatch.describe()
    assert res.identical and res.matches == res.ecu_frames_logged > 15_000


def test_status_decisions_match_the_golden_file(replayed) -> None:
    _same_text(replayed["status"], recording.GOLDEN_STATUS)


def test_fused_classifier_outputs_match_the_golden_file(replayed) -> None:
    _same_text(replayed["outputs"], recording.GOLDEN_OUTPUTS)


def test_command_decisions_match_the_golden_digests(replayed) -> None:
    _same_text(replayed["commands"], recording.GOLDEN_COMMANDS)


def test_counts_match_the_golden_summary(replayed) -> None:
    golden = json.loads(recording.GOLDEN_SUMMARY.read_text(encoding="utf-8"))
    assert replayed["summary"] == golden


def _outputs(replayed) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(replayed["outputs"])))


def test_the_recording_pins_fused_decisions(replayed) -> None:
    """Guards against a regeneration that silently stops pinning the fused classifier."""
    from ecu.config import EcuConfig

    assert EcuConfig().classifier_sensor == "fused"
    v_mps = recording.SPEED_KMH / 3.6
    t_full_ns = 360.0 / v_mps * 1e9           # the body window has seen 360 m of road
    t_change_ns = recording.CHANGE_M / v_mps * 1e9
    t_faults_ns = recording.FIRST_FAULT_CYCLE * recording.CYCLE_S * 1e9
    rows = [r | {"t": int(r["t_ns"])} for r in _outputs(replayed)]
    before, after = [r for r in rows if r["t"] < t_change_ns], [r for r in rows if t_change_ns <= r["t"] < t_faults_ns]
    # C confirmed on the C road, from both sensors once the body window is full, never another level
    assert {r["level"] for r in before if r["valid"] == "1"} == {"C"}
    assert any(r["used"] == "both" and r["level"] == "C" for r in before if r["t"] >= t_full_ns)
    # E confirmed after the change: first from the axle alone (the body's window still holds C,
    # or refills after the axle's change detection), then from both; on the way only C and the
    # level between (D: a window holding both roads), never back down, and no chattering once
    # E is confirmed (the first hop whose segment reaches the E road may already confirm it)
    levels = [r["level"] for r in after if r["valid"] == "1"]
    k = levels.index("E")
    assert set(levels[:k]) <= {"C", "D"} and levels[:k] == sorted(levels[:k])
    assert set(levels[k:]) == {"E"}
    first_e = [r for r in after if r["valid"] == "1"][k]
    assert first_e["used"] == "axle", first_e
    assert any(r["used"] == "both" and r["level"] == "E" for r in after)
    # the faults made the level unknown, and E is confirmed again before the road ends
    late = [r for r in rows if r["t"] >= t_faults_ns]
    k = next(i for i, r in enumerate(late) if r["level"] == "?")
    assert late[-1]["level"] == "E" and any(r["level"] == "E" and r["valid"] == "1" for r in late[k:])


def test_the_recording_exercises_the_fault_paths(replayed) -> None:
    """Guards against a regeneration that silently stops pinning the fault handling."""
    status = list(csv.DictReader(io.StringIO(replayed["status"])))
    cmds = [ln.split(",") for ln in replayed["cmd_rows"]]
    last = status[-1]
    n_crc = len(recording.CORRUPT_BODY_CYCLES) + len(recording.CORRUPT_AXLE_CYCLES)
    assert int(last["crc_errors"]) == n_crc
    assert int(last["unknown_ids"]) == 1 and int(last["length_errors"]) == 1
    assert int(last["timeouts"]) > 0
    # the classifier reported a level while the road was clean, lost it in the faults, found it again
    t_faults = recording.FIRST_FAULT_CYCLE * recording.CYCLE_S * 1e9
    assert any(r["road_level"] != "15" for r in status if int(r["t_ns"]) < t_faults)
    assert any(r["road_level"] == "15" for r in status if int(r["t_ns"]) > t_faults)
    assert status[-1]["road_level"] == "4"
    # the corrupted axle frame made one step answer two cycles (two commands, one step)
    echoes = [int(r[2]) for r in cmds]
    c = recording.CORRUPT_AXLE_CYCLES[0]
    assert echoes.count(c) == 1 and echoes.count(c + 1) == 1
    t_of = {int(r[2]): r[0] for r in cmds}
    assert t_of[c] == t_of[c + 1]
    # the lost plant cycles: no command echoes them
    assert not set(recording.LOST_PLANT_CYCLES) & set(echoes)
