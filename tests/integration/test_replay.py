"""``cdc-sil replay`` against a log made by the real node code path.

The plant node, the ECU node (the real :class:`ecu.app.EcuApp`) and a logger that stamps
frames as ``tools/sil/logger.py`` does in lockstep run on python-can's in-process ``virtual``
bus; the plant's bus corrupts a few frames on the way out (CRC of some body frames and of one
axle frame), so the node's rule for corrupt triggers is in the log too. Then:

- the replay reproduces every ECU frame of that log, byte for byte and in order, with as many
  app steps as the node took;
- the same log converted to ``.asc`` and ``.blf`` by python-can gives the same decisions;
- a corrupted line is reported with its line number; the CLI's exit codes: 0 identical,
  1 mismatch (with the first difference), 2 unreadable input.
"""

from __future__ import annotations

import io
import signal
import threading
import uuid
from pathlib import Path

import can
import pytest

import dbc
from dbc.frame import Frame
from ecu.app import EcuApp
from ecu.config import EcuConfig
from ecu.node import EcuNode
from plant.app import PlantApp
from plant.node import PlantNode
from plant.scenario import scenario_from_mapping, vehicle_params_for
from tools.cli import main as cli_main
from tools.logs.replay import ReplayError, replay_log
from tools.sil.logger import LOG_CHANNEL, SimTimeStamper

AXLE_ID = dbc.FRAME_IDS[dbc.MSG_ACCEL_AXLE]
BODY_ID = dbc.FRAME_IDS[dbc.MSG_ACCEL_BODY]
CMD_ID = dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]
#: plant cycles whose frames the plant's bus corrupts (by the n-th frame of that ID sent)
CORRUPT_BODY = {150, 151, 152}
CORRUPT_AXLE = {400}


def flat_tables():
    """Flat (log10 H = 0) tables of both sensors: the default ECU classifier is the fused one."""
    import numpy as np

    from ecu.classifier.calib import assemble_tables
    from ecu.classifier.config import band_plan, default_config

    cfgs = {s: default_config(s) for s in ("axle", "body")}
    h = {(s, b.index, lvl): np.zeros(b.bin_hi - b.bin_lo + 1)
         for s, ccfg in cfgs.items() for b in band_plan(ccfg) for lvl in range(8)}
    return assemble_tables(cfgs, h, {}, {})


def virtual(channel: str):
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False, ignore_config=True)


class CorruptingBus:
    """The plant's bus: flips the CRC byte of chosen body/axle frames; records ECU-bound sends."""

    def __init__(self, bus) -> None:
        self._bus = bus
        self.n = {AXLE_ID: 0, BODY_ID: 0}

    def send(self, msg, timeout=None):
        k = self.n.get(msg.arbitration_id)
        if k is not None:
            self.n[msg.arbitration_id] = k + 1
            if (msg.arbitration_id == BODY_ID and k in CORRUPT_BODY) or \
                    (msg.arbitration_id == AXLE_ID and k in CORRUPT_AXLE):
                msg = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                                  data=bytes([msg.data[0] ^ 0xA5]) + bytes(msg.data[1:]))
        self._bus.send(msg, timeout)

    def recv(self, timeout=None):
        return self._bus.recv(timeout)

    def shutdown(self):
        self._bus.shutdown()


class SentRecorder:
    def __init__(self, bus) -> None:
        self._bus = bus
        self.sent: list[Frame] = []

    def send(self, msg, timeout=None):
        self.sent.append(Frame(msg.arbitration_id, bytes(msg.data)))
        self._bus.send(msg, timeout)

    def recv(self, timeout=None):
        return self._bus.recv(timeout)

    def shutdown(self):
        self._bus.shutdown()


def _logger(bus, path: Path, done: threading.Event) -> None:
    stamper = SimTimeStamper()
    writer = can.Logger(str(path))
    try:
        while True:
            msg = bus.recv(0.05)
            if msg is None:
                if done.is_set():
                    break
                continue
            for m in stamper.push(msg):
                m.channel = LOG_CHANNEL
                writer(m)
        for m in stamper.flush():
            m.channel = LOG_CHANNEL
            writer(m)
    finally:
        writer.stop()


@pytest.fixture(scope="module")
def tables_file(tmp_path_factory) -> Path:
    from ecu.classifier.tables import save_transfer_tables

    path = tmp_path_factory.mktemp("tables") / "flat_tables.json"
    save_transfer_tables(flat_tables(), path)
    return path


@pytest.fixture(scope="module")
def node_log(tmp_path_factory):
    """A lockstep run of the real nodes on a virtual bus, logged; (path, ecu stats, ecu sent)."""
    sc = scenario_from_mapping({
        "seed": 5, "mode": "lockstep", "duration_s": 2.0,
        "road": [{"level": "D", "length_m": 100.0, "v_kmh": 90.0}],
        "plant": {"valve_tau_s": 0.012, "default_current_a": 0.95, "command_timeout_s": 0.1},
    })
    path = tmp_path_factory.mktemp("replay") / "bus.log"
    ch = f"replay-{uuid.uuid4().hex}"
    lbus = virtual(ch)
    ebus = SentRecorder(virtual(ch))
    pbus = CorruptingBus(virtual(ch))
    done = threading.Event()
    lth = threading.Thread(target=_logger, args=(lbus, path, done), daemon=True)
    lth.start()
    enode = EcuNode(ebus, EcuApp(EcuConfig(), flat_tables()), mode="lockstep")
    eth = threading.Thread(target=enode.run, daemon=True)
    eth.start()
    try:
        pstats = PlantNode(pbus, PlantApp(sc, vehicle_params_for(sc))).run()  # default timeout: no miss under load
    finally:
        enode.stop.signum = signal.SIGTERM
        eth.join(5.0)
        done.set()
        lth.join(5.0)
        for b in (pbus, ebus, lbus):
            b.shutdown()
    assert not eth.is_alive() and not lth.is_alive()
    assert pstats["complete"]
    estats = enode.stats()
    # the run must not contain wall-clock steps (plant lost), which no log can hold
    assert estats["self_steps"] == 0, estats["peer_events"]
    return path, estats, ebus.sent


def _replay(path, tables_file, **kw):
    from ecu.classifier.tables import load_transfer_tables

    buf = io.StringIO()
    res = replay_log(path, EcuApp(EcuConfig(), load_transfer_tables(tables_file)), decisions=buf, **kw)
    return res, buf.getvalue()


def _convert(src: Path, dst: Path) -> Path:
    with can.LogReader(str(src)) as reader, can.Logger(str(dst)) as writer:
        for msg in reader:
            writer(msg)
    return dst


def test_replay_reproduces_the_node_log(node_log, tables_file) -> None:
    path, estats, sent = node_log
    res, text = _replay(path, tables_file)
    assert res.first_mismatch is None, res.first_mismatch.describe()
    assert res.identical
    assert res.ecu_frames_logged == len(sent) == res.matches
    assert res.steps == estats["steps"]
    # the corrupted axle frame: no step of its own, the next step answers both cycles
    assert res.steps == 1000 - len(CORRUPT_AXLE)
    echoes = [int(line.split(",")[2]) for line in text.splitlines()[1:] if ",cmd," in line]
    assert echoes == list(range(1000))


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_asc_and_blf_give_the_same_decisions(node_log, tables_file, tmp_path, suffix) -> None:
    path, _, _ = node_log
    res_log, text_log = _replay(path, tables_file)
    other = _convert(path, tmp_path / f"bus{suffix}")
    res, text = _replay(other, tables_file)
    assert text == text_log
    assert res.identical and res.matches == res_log.matches and res.steps == res_log.steps


def test_a_corrupted_line_is_named(node_log, tables_file, tmp_path, capsys) -> None:
    path, _, _ = node_log
    lines = path.read_text().splitlines(keepends=True)
    lines[56] = "(0.104000) cdc0 110#F7010100360Z BF00 R\n"  # line 57
    bad = tmp_path / "bad.log"
    bad.write_text("".join(lines))
    with pytest.raises(ReplayError, match=r"bad\.log:57: not a candump -L frame line"):
        _replay(bad, tables_file)
    rc = cli_main(["replay", str(bad), "--tables", str(tables_file), "--out", str(tmp_path / "d.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and ":57:" in err[0] and err[0].startswith("cdc-sil replay: error:")


def test_cli_exit_codes(node_log, tables_file, tmp_path, capsys) -> None:
    path, _, _ = node_log
    tables = ["--tables", str(tables_file)]
    out = tmp_path / "dec.csv"
    assert cli_main(["replay", str(path), *tables, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "frames/s" in err and "compare identical" in err
    assert out.read_text().startswith("t_ns,frame,cycle_echo")
    # the decisions file exists now: not overwritten without --force, before any work
    assert cli_main(["replay", str(path), *tables, "--out", str(out)]) == 2
    assert "exists: give another file, or --force" in capsys.readouterr().err
    # stdout output
    assert cli_main(["replay", str(path), *tables, "--out", "-", "-q"]) == 0
    assert capsys.readouterr().out == out.read_text()
    # one logged command altered: a mismatch, exit 1, the first difference named
    lines = path.read_text().splitlines(keepends=True)
    k = next(i for i, s in enumerate(lines) if " 100#" in s and i > 300)
    head, data = lines[k].rsplit("#", 1)
    lines[k] = head + "#" + data[:6] + ("0" if data[6] != "0" else "1") + data[7:]
    tampered = tmp_path / "tampered.log"
    tampered.write_text("".join(lines))
    assert cli_main(["replay", str(tampered), *tables, "--out", str(out), "--force"]) == 1
    err = capsys.readouterr().err
    assert "MISMATCH" in err and f"log frame {k + 1}" in err and "first difference" in err
    assert cli_main(["replay", str(tampered), *tables, "--out", str(out), "--force", "--no-compare", "-q"]) == 0
    # a log without ECU frames: nothing to compare, decisions still written
    plant_only = tmp_path / "plant_only.log"
    plant_only.write_text("".join(s for s in lines if not any(f" {i}#" in s for i in ("100", "300", "301", "302"))))
    assert cli_main(["replay", str(plant_only), *tables, "--out", str(out), "--force", "-q"]) == 0
    assert out.read_text() == _replay(path, tables_file)[1]
    assert cli_main(["replay", str(plant_only), *tables, "--out", str(out), "--force", "--compare", "-q"]) == 1
    capsys.readouterr()
    # unreadable inputs: one line, exit 2
    for argv in (["replay", str(tmp_path / "missing.log"), *tables],
                 ["replay", str(path), "--tables", str(tmp_path / "missing.json")]):
        assert cli_main(argv + ["--out", str(out), "--force"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error" in err[0]
    blf = _convert(path, tmp_path / "bus.blf")
    truncated = tmp_path / "truncated.blf"
    truncated.write_bytes(blf.read_bytes()[:-3000])
    # cut: replayed to its last whole frame, said so with the count; --strict makes it an error
    assert cli_main(["replay", str(truncated), *tables, "--out", str(out), "--force"]) == 0
    err = capsys.readouterr().err
    assert "warning: the file ended early (the BLF header announces" in err and " frames read" in err
    assert cli_main(["replay", str(truncated), *tables, "--out", str(out), "--force", "--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ended early" in err[0] and "frames read" in err[0]
    garbage = tmp_path / "garbage.asc"
    garbage.write_text("date Sat Dec 13 08:00:00 am 2026\nbase hex timestamps absolute\nnot a frame\n")
    assert cli_main(["replay", str(garbage), *tables, "--out", str(out), "--force"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
