"""A UDS tester (udsoncan over can-isotp) through the SIL hub against the ECU node process.

Real processes: the ECU node and the plant (lockstep and realtime), the fault injector;
the hub runs in this process on an ephemeral port; the tester is ``tools.diag.tester``'s
udsoncan client on the project's python-can ``cdcsil`` bus, and ``cdc-sil diag`` itself.
Every service and negative response the ECU gives, a fault scenario (``crc_storm``
from the fault injector) whose expectation is a confirmed DTC, clear, and an ECU restart
that keeps its fault memory (the NVM file).
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import can
import pytest
import udsoncan.exceptions as ux

import dbc
from ecu.diag import dtc as D
from fault_procs import ROOT, env, kill_mentioning, py_module, stop
from tools.diag.tester import open_client
from tools.hub import Hub
from waits import wait_until

pytestmark = pytest.mark.slow

CRC_DTC, FAILSAFE_DTC = 0xC40083, 0x500100
#: simulated drive of the plant [s] (the built-in road is 1500 m long); the tests stop it earlier
PLANT_S = 70


@pytest.fixture
def procs(tmp_path):
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        stop(p, sig=2)
    kill_mentioning(str(tmp_path))


def _ready(log: Path, text: str) -> bool:
    try:
        return text in log.read_text()
    except OSError:
        return False


def start_ecu(procs, tmp_path: Path, port: int, mode: str, name: str = "ecu") -> subprocess.Popen:
    log = tmp_path / f"{name}.err"
    p = py_module(["ecu", "--mode", mode, "--nvm", str(tmp_path / "ecu.nvm"), "--stats-file",
                   str(tmp_path / f"{name}.json"), "--hub", f"127.0.0.1:{port}"], log)
    procs.append(p)
    wait_until(lambda: _ready(log, "ecu: ready"), f"{name} ready")
    return p


def start_plant(procs, tmp_path: Path, port: int, mode: str, duration_s: float) -> subprocess.Popen:
    log = tmp_path / "plant.err"
    p = py_module(["plant", "--mode", mode, "--duration-s", str(duration_s), "--progress", "sparse",
                   "--stats-file", str(tmp_path / "plant.json"), "--hub", f"127.0.0.1:{port}"], log)
    procs.append(p)
    return p


def open_tester_bus(port: int) -> can.BusABC:
    return can.Bus(interface="cdcsil", channel="cdc0", host="127.0.0.1", port=port)


def status(client, code: int) -> int:
    for d in client.get_dtc_by_status_mask(0xFF).service_data.dtcs:
        if d.id == code:
            return d.status.get_byte_as_int()
    return 0


def wait_commands(bus: can.BusABC) -> None:
    """Until the ECU sends damper commands (it answers a tester once the plant steps it)."""
    cmd_id = dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]
    wait_until(lambda: (m := bus.recv(0.1)) is not None and m.arbitration_id == cmd_id, "ECU commands",
               timeout_s=60, poll_s=0)


def raw(client, hexstr: str) -> str:
    """A request udsoncan's client would not send, on its ISO-TP connection; the response."""
    client.conn.empty_rxqueue()
    client.conn.send(bytes.fromhex(hexstr))
    return client.conn.wait_frame(timeout=5, exception=True).hex().upper()


def nrc(call) -> int:
    with pytest.raises(ux.NegativeResponseException) as e:
        call()
    return e.value.response.code


def test_every_service_and_negative_response_in_lockstep(procs, tmp_path):
    with Hub("127.0.0.1", 0) as hub:
        start_ecu(procs, tmp_path, hub.port, "lockstep")
        start_plant(procs, tmp_path, hub.port, "lockstep", PLANT_S)
        bus = open_tester_bus(hub.port)
        try:
            wait_commands(bus)
            with open_client(bus, timeout_s=5) as c:
                # identification and live data (the first answer comes once the plant runs)
                v = c.read_data_by_identifier([0xF195, 0xF1A0, 0xF1A1]).service_data.values
                assert v[0xF195] == "cdc-sil 0.1.0" and v[0xF1A0] == "TT-v1" and v[0xF1A1] > 0
                v = c.read_data_by_identifier([0x0101, 0x0102, 0x0103, 0x0104, 0x0105, 0x0106]).service_data.values
                assert v[0x0101] in (*range(8), 15) and (v[0x0102] == -32768 or -20 * 1024 < v[0x0102] < 0)
                assert 0 < v[0x0103] <= 32768
                assert 10 / 3.6 * 256 < v[0x0105] < 150 / 3.6 * 256  # a valid speed, UQ8.8 m/s
                assert v[0x0106][0] == 0 and v[0x0106][7] == 0  # no unknown IDs, no internal errors
                assert c.tester_present() is not None
                # wrong session, locked, bad length, out of range, unknown identifier, conditions
                assert nrc(lambda: c.write_data_by_identifier(0x0202, 256)) == 0x7F
                assert nrc(lambda: c.unlock_security_access(1)) == 0x7F
                assert nrc(lambda: c.change_session(2)) == 0x22
                assert raw(c, "221234") == "7F2231"  # unknown identifier (udsoncan's client would refuse it)
                c.change_session(3)
                assert nrc(lambda: c.write_data_by_identifier(0x0202, 256)) == 0x33
                assert nrc(lambda: c.start_routine(0x0201)) == 0x33
                assert nrc(lambda: c.start_routine(0x0999)) == 0x31
                assert nrc(lambda: c.get_dtc_snapshot_by_dtc_number(0x123456, record_number=1)) == 0x31
                c.unlock_security_access(1)
                assert nrc(lambda: c.write_data_by_identifier(0x0202, 6401)) == 0x31
                assert raw(c, "22F1") == "7F2213"  # bad length
                assert raw(c, "1901") == "7F1913"
                # write calibration (segmented request), routines, clear, reset
                table = (32768, 32768, 32768, 19661, 19661, 9830, 9830, 6554)
                c.write_data_by_identifier(0x0201, table)
                assert c.read_data_by_identifier(0x0201).service_data.values[0x0201] == table
                assert c.start_routine(0x0202).service_data.routine_status_record == b"\x00"
                assert c.get_routine_result(0x0202).service_data.routine_status_record == b"\x00"
                c.start_routine(0x0201)
                c.clear_dtc()
                assert c.get_number_of_dtc_by_status_mask(0x2F).service_data.dtc_count == 0
                c.ecu_reset(1)
                assert nrc(lambda: c.write_data_by_identifier(0x0202, 256)) == 0x7F  # back in default
                assert c.read_data_by_identifier(0x0201).service_data.values[0x0201] == table
        finally:
            bus.shutdown()


def test_fault_scenario_confirms_its_dtc_clear_and_restart_keep_memory(procs, tmp_path):
    schedule = tmp_path / "faults.json"
    schedule.write_text(json.dumps([{"kind": "crc_storm", "start_s": 2.0, "end_s": 4.0}]))
    with Hub("127.0.0.1", 0) as hub:
        ecu = start_ecu(procs, tmp_path, hub.port, "lockstep")
        inj = py_module(["tools.faults.injector", "--schedule", str(schedule), "--idle-exit-s", "30",
                         "--hub", f"127.0.0.1:{hub.port}"], tmp_path / "injector.err")
        procs.append(inj)
        wait_until(lambda: hub.raw_clients() >= 2, "ECU and injector on the hub")
        start_plant(procs, tmp_path, hub.port, "lockstep", PLANT_S)
        bus = open_tester_bus(hub.port)
        try:
            wait_commands(bus)
            with open_client(bus, timeout_s=5) as c:
                assert status(c, CRC_DTC) & D.CONFIRMED == 0
                st = wait_until(lambda: status(c, CRC_DTC) & D.CONFIRMED and status(c, CRC_DTC),
                                "the CRC DTC confirmed", timeout_s=120, poll_s=0.2)
                assert st & D.FAILED_SINCE_CLEAR
                wait_until(lambda: status(c, FAILSAFE_DTC) & D.CONFIRMED, "the failsafe DTC confirmed",
                           timeout_s=60, poll_s=0.2)
                snap = c.get_dtc_snapshot_by_dtc_number(CRC_DTC, record_number=1).service_data.dtcs[0]
                dids = {s.did: s.data for s in snap.snapshots}
                assert set(dids) == {0x0105, 0x0101, 0x0104}
                assert 10 / 3.6 * 256 < dids[0x0105] < 150 / 3.6 * 256  # the speed at the first failure
                # the storm ends: testFailed clears, confirmed stays
                wait_until(lambda: not status(c, CRC_DTC) & D.TEST_FAILED, "the CRC test passing again",
                           timeout_s=60, poll_s=0.2)
                assert status(c, CRC_DTC) & D.CONFIRMED
                wait_until(lambda: not status(c, FAILSAFE_DTC) & D.TEST_FAILED, "the failsafe ending",
                           timeout_s=60, poll_s=0.2)
                c.clear_dtc(FAILSAFE_DTC)
                # cleared, and since then tested and passed: no bit left
                assert status(c, FAILSAFE_DTC) & ~(D.NOT_COMPLETED_SINCE_CLEAR | D.NOT_COMPLETED_THIS_CYCLE) == 0
            # restart: the memory is written at stop and read at start
            assert stop(ecu, sig=2) == 128 + 2  # stopped by SIGINT (the node exits 128 + signal)
            image = (tmp_path / "ecu.nvm").read_bytes()
            assert len(image) > 0
            start_ecu(procs, tmp_path, hub.port, "lockstep", name="ecu2")
            wait_commands(bus)
            with open_client(bus, timeout_s=5) as c:
                st = status(c, CRC_DTC)
                assert st & D.CONFIRMED and st & D.FAILED_SINCE_CLEAR and not st & D.TEST_FAILED_THIS_CYCLE
                assert status(c, FAILSAFE_DTC) & D.FAILED_SINCE_CLEAR == 0  # cleared before the restart
                assert c.get_dtc_snapshot_by_dtc_number(CRC_DTC, record_number=1).service_data.dtcs[0].snapshots
        finally:
            bus.shutdown()


def _diag_here(port: int, *argv: str) -> subprocess.CompletedProcess:
    """``cdc-sil diag`` through its entry point in this process (tools.cli.main: the same parser,
    command, exit codes and error lines on stderr as the executable, without an interpreter
    start-up per call). Its stdout is not caught here (the command prints to the stream it
    bound at import), so calls whose stdout is checked go through the executable."""
    from tools import cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(["diag", "--hub", f"127.0.0.1:{port}", "--timeout-s", "5", *argv])
        except SystemExit as e:  # argparse's refusals
            rc = e.code
    return subprocess.CompletedProcess(argv, rc, out.getvalue(), err.getvalue())


def test_cdc_sil_diag_in_realtime(procs, tmp_path):
    def diag_process(*argv: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-P", "-m", "tools.cli", "diag", "--hub", f"127.0.0.1:{hub.port}",
                               "--timeout-s", "5", *argv], cwd=str(ROOT), env=env(), capture_output=True,
                              text=True, timeout=60)

    def diag(*argv: str) -> subprocess.CompletedProcess:
        return _diag_here(hub.port, *argv)

    with Hub("127.0.0.1", 0) as hub:
        start_ecu(procs, tmp_path, hub.port, "realtime")
        start_plant(procs, tmp_path, hub.port, "realtime", PLANT_S)
        wait_until(lambda: diag("read", "speed").returncode == 0, "the ECU answering", timeout_s=60, poll_s=0.5)
        # the executable where its stdout is checked, the entry point in this process elsewhere
        r = diag_process("read", "sw-version", "speed", "currents", "beta-table")
        assert r.returncode == 0, r.stderr
        assert "cdc-sil 0.1.0" in r.stdout and "km/h" in r.stdout and "front" in r.stdout
        r = diag("session", "programming")
        assert r.returncode == 1 and r.stderr.strip() == (
            "cdc-sil diag: DiagnosticSessionControl refused: ConditionsNotCorrect (NRC 0x22)")
        r = diag("read", "0x1234")
        assert r.returncode == 1 and "RequestOutOfRange (NRC 0x31)" in r.stderr
        r = diag_process("write", "confirm-margin", "5.5")
        assert r.returncode == 0 and "5.5000 decade^2" in r.stdout, r.stderr
        assert "5.5000" in diag_process("read", "confirm-margin").stdout
        assert diag("unlock").returncode == 0
        r = diag_process("routine", "self-test")  # realtime on a loaded machine may be in failsafe: exit 1 then
        assert (r.returncode, r.stdout.startswith("self-test passed")) in ((0, True), (1, False)), r.stdout + r.stderr
        # which faults a realtime run on a loaded machine meets (late frames, a failsafe) is up
        # to the machine: the lockstep fault scenario above pins a DTC; here the read must work
        r = diag_process("read-dtc", "--mask", "FF", "--snapshot")
        assert r.returncode == 0, r.stderr
        first = r.stdout.splitlines()[0]
        assert first == "no DTC matches status mask 0xFF" or re.match(r"[0-9A-F]{6}  status 0x[0-9A-F]{2}  ", first), r.stdout
        assert "  ?" not in r.stdout, r.stdout  # every DTC reported is one the ECU defines
        assert diag("clear").returncode == 0
        assert diag("reset").returncode == 0
        assert diag("write", "beta-table", "2,0,0,0,0,0,0,0").returncode == 2  # refused before the bus
        assert diag("read", "nope").returncode == 2


def test_a_lockstep_run_with_a_tester_replays_byte_for_byte(procs, tmp_path, capsys):
    out = tmp_path / "run"
    with Hub("127.0.0.1", 0) as hub:
        run = subprocess.Popen([sys.executable, "-P", "-m", "tools.cli", "run", "--hub", f"127.0.0.1:{hub.port}",
                                "--duration-s", "6", "--no-passive", "--no-plots", "--quiet", "--out", str(out)],
                               cwd=str(ROOT), env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        procs.append(run)
        bus = open_tester_bus(hub.port)
        answered = 0
        try:
            wait_commands(bus)
            with open_client(bus, timeout_s=3) as c:
                while run.poll() is None and answered < 200:
                    try:
                        c.read_data_by_identifier([0xF195, 0x0101, 0x0105])  # a segmented response
                        c.get_dtc_by_status_mask(0xFF)
                    except ux.TimeoutException:  # the run ended under the request
                        break
                    answered += 2
        finally:
            bus.shutdown()
        assert run.wait(240) == 0, run.stderr.read()
    assert answered >= 20
    log = (out / "bus.log").read_text()
    assert log.count(" 7E8#") >= answered
    from tools import cli

    capsys.readouterr()
    rc = cli.main(["replay", str(out / "bus.log")])  # cdc-sil replay's entry point, in this process
    err = capsys.readouterr().err
    assert rc == 0 and "compare identical" in err, err
