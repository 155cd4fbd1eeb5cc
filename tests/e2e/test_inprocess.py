"""The one-process lockstep mode (``cdc-sil run --in-process``, :mod:`tools.sil.inprocess`)
against the processes' lockstep run of the same scenario and seed: the same bus.log byte
for byte, the same exit code and the same verdicts; and what the mode refuses.

A short fault-free scenario (B then D, ~4 s simulated with the ramp between them) keeps the
processes' runs short; two seeds, since a seed changes every frame of the road and noise.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCENARIO = """
name = "e2e: in-process B, D"
seed = 3
mode = "lockstep"
duration_s = 4.0

[[road]]
level = "B"
length_m = 40.0
v_kmh = 72.0

[[road]]
level = "D"
length_m = 60.0
v_kmh = 50.0

[speed]
ramp_mps2 = 3.0
"""


def _cli(*argv: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-P", "-m", "tools", "run", "--quiet", "--no-plots", *argv],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scn") / "short.toml"
    p.write_text(SCENARIO)
    return p


def _verdicts(summary: dict) -> dict:
    """What a run is judged by: its result, the log's integrity counts, the level tracking."""
    integ = summary["integrity"]
    return {"result": summary["result"], "complete": summary["complete"],
            "deadline_misses": summary["deadline_misses"], "failures": integ["failures"],
            "commands": integ["commands"], "frames": integ["frames"]["by_message"],
            "log_frames": integ["log"]["frames"],
            "tracking": {k: v for k, v in summary["tracking"].items() if k != "bus_log"},
            "windows": summary["windows"], "comfort": summary["comfort"], "events": summary["events"]}


#: the plant's transmitter faults that leave every cycle answered (no wall-clock wait in the
#: processes' run): a corrupt speed CRC, a biased body signal, body frames held back 3 cycles
FRAME_FAULTS = [
    {"kind": "corrupt_crc", "message": "PLANT_VehicleSpeed", "start_cycle": 100, "end_cycle": 400},
    {"kind": "bias", "message": "PLANT_AccelBody", "signal": "AccBodyCoM", "bias": 2.0,
     "start_cycle": 500, "end_cycle": 900},
    {"kind": "delay", "message": "PLANT_AccelBody", "delay_cycles": 3, "start_cycle": 1000, "end_cycle": 1200},
]


@pytest.mark.slow
@pytest.mark.parametrize("seed, log, faults", [(3, "bus.log", False), (11, "bus.log", False), (3, "bus.asc", False),
                                               (5, "bus.log", True)])
def test_in_process_log_is_the_processes_log_byte_for_byte(tmp_path, scenario_file, seed, log, faults):
    runs = {}
    extra_faults: tuple[str, ...] = ()
    if faults:
        (tmp_path / "faults.json").write_text(json.dumps(FRAME_FAULTS))
        extra_faults = ("--frame-faults", str(tmp_path / "faults.json"))
    for name, extra in (("procs", ()), ("one", ("--in-process",))):
        runs[name] = _cli("--scenario", str(scenario_file), "--seed", str(seed), "--out", str(tmp_path / name),
                          "--log", str(tmp_path / name / log), *extra_faults, *extra)
    procs, inproc = runs["procs"], runs["one"]
    assert procs.returncode == 0, procs.stderr[-2000:]
    assert inproc.returncode == procs.returncode, inproc.stderr[-2000:]
    a = (tmp_path / "procs" / log).read_bytes()
    b = (tmp_path / "one" / log).read_bytes()
    assert a.count(b"\n") > 6000  # ~4 s of cycles: the comparison is about a real log
    assert b == a
    sa = json.loads((tmp_path / "procs" / "summary.json").read_text())
    sb = json.loads((tmp_path / "one" / "summary.json").read_text())
    assert sb["runner"] == "in-process" and "runner" not in sa
    assert _verdicts(sb) == _verdicts(sa)
    for name in ("plant.json", "ecu.json", "logger.json", "trace.npz"):
        assert (tmp_path / "one" / name).is_file(), name


def test_run_in_process_function_returns_the_run_folder(tmp_path, scenario_file):
    from plant.scenario import load_scenario
    from tools.sil.inprocess import run_in_process

    res = run_in_process(load_scenario(scenario_file), 5, tmp_path / "run", duration_s=1.0, plots=False,
                         passive=False)
    assert res.exit_code == 0
    assert res.out == tmp_path / "run"
    assert res.summary == json.loads((res.out / "summary.json").read_text())
    assert res.summary["seed"] == 5 and res.summary["sim_time_s"] == 1.0
    assert res.summary["result"]["state"] == "OK"
    assert "result: OK (exit 0)" in res.report
    lines = (res.out / "bus.log").read_text().splitlines()
    assert len(lines) == res.summary["integrity"]["log"]["frames"]
    assert res.summary["integrity"]["commands"]["plant_cycles"] == 500  # 1 s of 2 ms cycles
    assert res.summary["integrity"]["commands"]["answered_in_time"] == 500
    # the same call with the file's path and the seed again: the same log
    again = run_in_process(scenario_file, 5, tmp_path / "again", duration_s=1.0, plots=False, passive=False)
    assert (again.out / "bus.log").read_bytes() == (res.out / "bus.log").read_bytes()


@pytest.mark.parametrize("extra, said", [
    (["--mode", "realtime"], "lockstep only"),
    (["-i", "socketcan", "-c", "vcan0"], "no bus"),
    (["--ecu-bus", "-i socketcan -c vcan0"], "--ecu-bus"),
    (["--rt-priority", "5"], "--rt-priority"),
])
def test_in_process_refuses_what_it_cannot_do(tmp_path, extra, said):
    res = _cli("--out", str(tmp_path / "r"), "--in-process", "--duration-s", "0.1", *extra, timeout=60.0)
    assert res.returncode == 2, res.stderr
    assert said in res.stderr
    assert not (tmp_path / "r" / "bus.log").exists()


def test_in_process_stopped_by_sigterm_writes_the_run_so_far(tmp_path, scenario_file):
    """SIGTERM mid-run: the loop stops at a cycle's end, the log is whole up to there, the
    summary says interrupted and the exit code is 130 (as the processes' run)."""
    import signal

    long = tmp_path / "long.toml"
    long.write_text(scenario_file.read_text().replace("duration_s = 4.0", "duration_s = 60.0")
                    .replace("length_m = 60.0", "length_m = 1200.0"))
    proc = subprocess.Popen([sys.executable, "-P", "-m", "tools", "run", "--no-plots", "--no-passive", "--in-process",
                             "--scenario", str(long), "--out", str(tmp_path / "r")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:  # the first progress line: the loop runs
            if line.startswith("plant:"):
                break
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err[-2000:]
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["interrupted"] and not s["complete"] and s["result"]["state"] == "INTERRUPTED"
    assert 0 < s["sim_time_s"] < 60.0
    integ = s["integrity"]
    assert integ["frames"]["missing_total"] == 0 and integ["commands"]["deadline_misses"] == 0
    assert (tmp_path / "r" / "bus.log").read_text().endswith("\n")
