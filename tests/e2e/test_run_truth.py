"""``cdc-sil run`` tells the truth: a process that dies, frames that are lost, an ECU that is gone.

Real runs (hub, logger, ECU, plant on an ephemeral port) with one child SIGKILLed mid-run.
Each must end with the exit code the rule of ``cdc-sil run --help`` gives (3: a process
died), say on stderr what happened in one line per reason, put the counts read from the bus
log in its report ("unknown" for a count whose file is missing, never 0) and leave no
process behind. A dead hub or logger ends the run at once: within a deadline that holds at
a load average of 8 on 2 cores and that a run waiting for its nodes' reconnects (minutes)
would miss by far.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from fault_procs import cdc_sil, kill_mentioning, pid_of, wait_none_left, wait_text
from tools.sil.report import EXIT_PROCESS_FAILED
from waits import file_size, wait_until

pytestmark = pytest.mark.slow

RUN_TIMEOUT_S = 180
#: a run whose hub or logger died must be over this soon after the kill [s] (loaded machine)
END_AFTER_FATAL_S = 30.0


@pytest.fixture
def out(tmp_path):
    d = tmp_path / "run"
    yield d
    kill_mentioning(str(tmp_path))


def _run_and_kill(out: Path, stats_name: str, module: str, *extra: str) -> tuple[int, str, str, float]:
    """Start a run, SIGKILL its child ``module`` mid-run; (exit code, stdout, stderr, s from kill to exit)."""
    p = cdc_sil(["run", "--out", str(out), "--no-passive", "--no-plots", "--quiet", *extra])
    try:
        assert wait_text(out / "logs" / "plant.stderr", "plant: ready"), "the plant never started"
        wait_until(lambda: file_size(out / "bus.log") >= 16 << 10, "the run's log to reach 16 KiB")
        os.kill(pid_of(out, stats_name, module), signal.SIGKILL)
        t_kill = time.monotonic()
        so, se = p.communicate(timeout=RUN_TIMEOUT_S)
        return p.returncode, so, se, time.monotonic() - t_kill
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail(f"cdc-sil run did not end within {RUN_TIMEOUT_S} s of the kill")


def _reasons(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("cdc-sil run:")]


def test_a_killed_logger_ends_the_run_and_the_loss_is_reported(out: Path) -> None:
    rc, so, se, after = _run_and_kill(out, "logger.json", "tools.sil.logger", "--duration-s", "40")
    assert rc == EXIT_PROCESS_FAILED, se[-2000:]
    assert after <= END_AFTER_FATAL_S
    reasons = _reasons(se)
    assert any("the logger died during the run: stopping the run" in ln for ln in reasons), reasons
    assert any("the logger exited with code -9" in ln for ln in reasons), reasons
    s = json.loads((out / "summary.json").read_text())
    integ = s["integrity"]
    # the log is the truth: what the nodes sent after the kill is missing from it
    assert integ["frames"]["missing_total"] > 0 and any("frames lost" in ln for ln in reasons)
    assert integ["nodes"]["logger_received"] is None  # logger.json never written: unknown
    assert "logger received unknown" in so and "all sent frames logged" not in so
    assert s["result"]["exit_code"] == rc and not s["complete"]
    assert wait_none_left(str(out)) == []


def test_a_killed_hub_ends_the_run_within_seconds(out: Path) -> None:
    rc, so, se, after = _run_and_kill(out, "hub.json", "tools.hub", "--duration-s", "60")
    assert rc == EXIT_PROCESS_FAILED, se[-2000:]
    assert after <= END_AFTER_FATAL_S, f"the run took {after:.1f} s to end after its hub died"
    reasons = _reasons(se)
    assert any("the hub died during the run: stopping the run" in ln for ln in reasons), reasons
    assert "Traceback" not in se
    s = json.loads((out / "summary.json").read_text())
    assert s["processes"]["hub"]["died"] and not s["complete"]
    assert s["result"]["state"] == "FAILED"
    assert wait_none_left(str(out)) == []


def test_a_killed_ecu_is_reported_and_its_missing_commands_counted(out: Path) -> None:
    """The plant runs on alone (its failsafe path is what such a run is for) to the end; the run
    then exits 3 and counts, from the log, the cycles that got no command."""
    rc, so, se, _after = _run_and_kill(out, "ecu.json", "ecu", "--duration-s", "8", "--lockstep-timeout-s", "0.3")
    assert rc == EXIT_PROCESS_FAILED, se[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"]  # the plant reached the end
    cm = s["integrity"]["commands"]
    assert cm["missing"] > 0 and cm["plant_cycles"] == cm["answered_in_time"] + cm["missing"] + cm["late"]
    reasons = _reasons(se)
    assert any("the ecu exited with code -9" in ln for ln in reasons)
    assert any("plant cycles without their command in time" in ln for ln in reasons), reasons
    assert s["integrity"]["nodes"]["ecu_steps"] is None  # ecu.json never written
    assert wait_none_left(str(out)) == []


def test_the_printed_hub_address_lets_python_can_attach_during_the_run(out: Path, tmp_path: Path) -> None:
    """``cdc-sil run`` prints how to attach to its hub; that exact ``python -m can.logger``
    command logs the run's frames while it goes (can.logger writes its file on SIGINT)."""
    import shlex
    import sys

    from fault_procs import ROOT, env, stop

    p = cdc_sil(["run", "--out", str(out), "--no-passive", "--no-plots", "--duration-s", "20"])
    live = tmp_path / "live.log"
    logger = None
    try:
        line = ""
        while "attach with:" not in line:
            line = p.stderr.readline()
            assert line, "the run ended without printing its hub's address"
        cmd = shlex.split(line.split("attach with: ", 1)[1].split(" (or ", 1)[0])
        assert cmd[:3] == ["python", "-m", "can.logger"] and cmd[-2:] == ["-f", "live.log"]
        logger = subprocess.Popen([sys.executable, *cmd[1:-1], str(live)], cwd=str(ROOT), env=env(),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        wait_until(lambda: file_size(out / "bus.log") >= 64 << 10, "the run's own log to reach 64 KiB")
        stop(logger, signal.SIGINT)
        so, se = p.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if logger is not None:
            stop(logger)
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, se[-2000:]
    lines = live.read_text().splitlines()
    assert len(lines) > 100 and any(" 110#" in ln for ln in lines) and any(" 100#" in ln for ln in lines)
    assert wait_none_left(str(out)) == []
