"""``cdc-sil run`` end to end: real processes (hub, logger, ECU, plant) on an ephemeral port.

A short three-segment scenario (C and B at 72 km/h around a rough D at 50 km/h, ~44 s
simulated; each segment holds the 180 m window plus a hop or two, so 2-3 windows lie wholly
inside it) keeps the runs short: it must classify every segment as its true level, keep a
comfort gain over the passive reference, give byte-identical logs when repeated (a second,
shorter run of the same scenario and seed, in the test's process, writes exactly the first
seconds of the processes' run's log), and write a log that cantools and can-utils read line by line. (A Ctrl-C in
the middle of a run: tests/e2e/test_log_completeness.py.)
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

SCENARIO = """
name = "e2e: C, D, B"
seed = 7
mode = "lockstep"

[[road]]
level = "C"
length_m = 260.0
v_kmh = 72.0

[[road]]
level = "D"
length_m = 250.0
v_kmh = 50.0

[[road]]
level = "B"
length_m = 260.0
v_kmh = 72.0

[speed]
ramp_mps2 = 3.0
"""


def run_cli(out: Path, scenario: Path, *extra: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-P", "-m", "tools", "run", "--scenario", str(scenario), "--out", str(out),
                           "--quiet", *extra], capture_output=True, text=True, timeout=timeout)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a zombie is dead for our purpose
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scn") / "two.toml"
    p.write_text(SCENARIO)
    return p


#: simulated time of the repeated run [s]: the determinism check needs no full scenario
REPEAT_S = 10.0


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory, scenario_file):
    """The whole scenario with plots and the passive reference (the processes' run), then its
    first REPEAT_S seconds in this process (tools.sil.inprocess: the same steps in the same
    order; that its log is a processes' run's byte for byte, and that two processes' runs of
    a seed give one log, is tests/e2e/test_inprocess.py's check). The second run's result
    stands in the pair with the report as its stdout."""
    from tools.sil.inprocess import run_in_process

    out = tmp_path_factory.mktemp("run0")
    res = run_cli(out, scenario_file)
    assert res.returncode == 0, res.stderr[-2000:] + res.stdout[-2000:]
    again = tmp_path_factory.mktemp("run1")
    short = run_in_process(scenario_file, out=again, duration_s=REPEAT_S, passive=False, plots=False)
    assert short.exit_code == 0, short.report[-2000:]
    return [(out, res), (again, subprocess.CompletedProcess([], short.exit_code, short.report, ""))]


def _lines_before(log: Path, t_s: float) -> list[str]:
    """The log's lines stamped before simulated ``t_s`` (candump -L: "(seconds.micros) ...",
    counted from the scenario's log epoch, the 2026 default here)."""
    from plant.scenario import DEFAULT_LOG_EPOCH_S

    return [ln for ln in log.read_text().splitlines() if float(ln[1:ln.index(")")]) - DEFAULT_LOG_EPOCH_S < t_s]


def test_run_classifies_and_beats_passive(two_runs) -> None:
    out, res = two_runs[0]
    s = json.loads((out / "summary.json").read_text())
    for key in ("sim_time_s", "wall_time_s", "real_time_factor", "mode", "frames", "deadline_misses", "windows",
                "classification_accuracy", "comfort", "faults"):
        assert key in s
    assert s["complete"] and s["mode"] == "lockstep" and s["deadline_misses"] == 0
    # per segment: true level, windows wholly inside it, their majority estimate, correct ones
    report = [(seg["true_level"], seg["windows"], seg["estimated_majority"], seg["correct_windows"])
              for seg in s["segments"]]
    assert [r[0] for r in report] == ["C", "D", "B"], report
    assert all(n >= 2 and est == true for true, n, est, _ in report), report
    assert s["comfort"]["jacc"] < s["comfort"]["passive"]["jacc"]
    assert {"levels.png", "psd_last_window.png", "response.png", "currents.png"} <= set(s["plots"])
    assert "road level" in res.stdout and "comfort" in res.stdout
    # every frame the nodes sent is in the log
    for name, f in s["frames"].items():
        assert f["logged"] == f.get("sent_by_plant", f.get("sent_by_ecu")), name
    for pinfo in s["processes"].values():
        assert pinfo["returncode"] is not None and not alive(pinfo["pid"])


def test_one_command_per_plant_cycle_from_the_bus_log(two_runs) -> None:
    """Counted from the decoded log (ECU_DamperCmd per CycleEcho): every plant cycle answered once."""
    from tools.faults.fuzz_report import commands_per_cycle

    for out, _res in two_runs:
        per = commands_per_cycle(out / "bus.log")
        assert per["max_per_cycle"] == 1 and per["axle_cycles_without_command"] == 0, per
        assert per["cycles_answered"] >= REPEAT_S / 0.002 - 1, per


def test_lockstep_runs_give_byte_identical_logs(two_runs) -> None:
    """Same scenario, same seed, another run (the processes' and the in-process one): the same
    frames in the same order with the same simulated stamps, up to the last cycle of the
    shorter run (its shutdown is its own)."""
    (a, _), (b, _) = two_runs
    t_end = REPEAT_S - 0.1
    first, again = _lines_before(a / "bus.log", t_end), _lines_before(b / "bus.log", t_end)
    assert len(again) > 2 * REPEAT_S / 0.002 and again == first  # three frames a cycle and more


def test_cantools_and_log2long_read_every_line(two_runs) -> None:
    out, _ = two_runs[1]  # the shorter log: every line of it, the same kinds of lines
    log = out / "bus.log"
    n_lines = sum(1 for _ in log.open())
    cantools = shutil.which("cantools") or str(Path(sys.executable).with_name("cantools"))
    from dbc import default_dbc_path

    res = subprocess.run([cantools, "decode", default_dbc_path()], stdin=log.open(), capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0
    decoded = res.stdout.count(" ::")
    assert decoded == n_lines
    assert "Unknown frame" not in res.stdout
    if shutil.which("log2long") is None:
        pytest.skip("can-utils log2long not installed")
    res = subprocess.run(["log2long"], stdin=log.open(), capture_output=True, text=True, timeout=60)
    assert res.returncode == 0
    assert len(res.stdout.splitlines()) == n_lines



def test_tracking_is_the_verdict_on_the_runs_own_bus_log(two_runs) -> None:
    """summary.json's tracking section is what tools.verdicts.tracking reads from bus.log (the
    ECU's status frames against the plant's truth frames), and the report prints it."""
    from tools.logs.table import read_bus_log
    from tools.verdicts.tracking import track_bus_log

    out, res = two_runs[0]
    tr = json.loads((out / "summary.json").read_text())["tracking"]
    expected = track_bus_log(read_bus_log(out / "bus.log")).as_dict()
    assert tr["source"] == "bus_log"
    assert {k: tr[k] for k in expected} == expected
    assert [(c["from"], c["to"]) for c in tr["changes"]] == [("C", "D"), ("D", "B")]
    assert all(c["delay_m"] != "never" for c in tr["changes"])
    assert "road level (from bus.log): right over" in res.stdout
