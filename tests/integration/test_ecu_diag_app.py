"""The ECU app's diagnostic port: requests through can-isotp's protocol logic, DTCs from app faults.

The tester side is can-isotp's :class:`isotp.TransportLayerLogic` driven by hand (no bus,
no threads); the app runs on simulated time, one step per plant cycle.
"""

from __future__ import annotations

import isotp
import pytest

import dbc
from dbc.codec import RawCodec
from dbc.e2e import DATA_IDS, next_counter, protect
from dbc.frame import Frame
from ecu.app import EcuApp
from ecu.classifier.types import ClassifierOutput
from ecu.config import EcuConfig
from ecu.diag import dtc as D
from ecu.diag.security import key_for_seed

CYCLE_NS = 2_000_000
CODEC = RawCodec()
REQ, FUNC, RESP = (dbc.DIAG_IDS[n] for n in (dbc.MSG_DIAG_REQ_PHYS, dbc.MSG_DIAG_REQ_FUNC, dbc.MSG_DIAG_RESP))
SPEED_RAW = int(50 / 3.6 * 256)


class Classifier:
    def __init__(self):
        self.config = type("Cfg", (), {"sensor": "axle", "confirm_margin": 6.0})()
        self.n = 0
        self.resets = 0

    def reset(self):
        self.resets += 1

    def push_sample(self, acc, speed):
        self.n += 1
        if self.n % 100:
            return None
        return ClassifierOutput(level=2, error_q6=10, log_gd_q10=-5000, first_pass_level=2, sensor=0, valid=True,
                                fault_bits=0)


class Bench:
    """An EcuApp, a plant that can drop messages, and a can-isotp tester."""

    def __init__(self):
        self.app = EcuApp(EcuConfig(classifier_sensor="axle"), classifier=Classifier())
        self.ctr = {n: 0 for n in (dbc.MSG_ACCEL_AXLE, dbc.MSG_ACCEL_BODY, dbc.MSG_VEHICLE_SPEED)}
        self.cycle = 0
        self.t_ns = 0
        self.send_body = True
        self.inbox: list[isotp.CanMessage] = []
        self.tester_out: list[Frame] = []
        self.responses: list[Frame] = []
        self.tl = isotp.TransportLayerLogic(
            rxfn=lambda timeout: self.inbox.pop(0) if self.inbox else None,
            txfn=lambda m: self.tester_out.append(Frame(m.arbitration_id, bytes(m.data))),
            address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=REQ, rxid=RESP),
            params={"tx_padding": 0xCC, "tx_data_min_length": 8, "blocking_send": False})

    def _frame(self, name, **values):
        c = CODEC[name]
        buf = bytearray(c.encode_raw([values.get(n, 0) for n in c.signal_names]))
        protect(DATA_IDS[name], buf, self.ctr[name])
        self.ctr[name] = next_counter(self.ctr[name])
        return Frame(c.frame_id, bytes(buf))

    def step(self, extra=()):
        frames = [self._frame(dbc.MSG_ACCEL_AXLE, CycleCounter=self.cycle & 0xFFFF, AccAxleFront=100)]
        if self.send_body:
            frames.append(self._frame(dbc.MSG_ACCEL_BODY, AccBodyFront=10))
        if self.cycle % 10 == 0:
            frames.append(self._frame(dbc.MSG_VEHICLE_SPEED, VehicleSpeed=SPEED_RAW))
        self.tl.process()
        frames += self.tester_out + list(extra)
        self.tester_out = []
        out = self.app.step(self.t_ns, frames)
        for f in out:
            if f.can_id == RESP:
                assert len(f.data) == 8
                self.responses.append(f)
                self.inbox.append(isotp.CanMessage(arbitration_id=RESP, data=f.data))
        self.tl.process()
        self.cycle += 1
        self.t_ns += CYCLE_NS
        return out

    def run(self, n):
        for _ in range(n):
            self.step()

    def ask(self, hexstr: str, max_steps: int = 500) -> str:
        self.tl.send(bytes.fromhex(hexstr))
        for _ in range(max_steps):
            self.step()
            if self.tl.available():
                return self.tl.recv().hex().upper()
        raise AssertionError(f"no response to {hexstr}")


def status_of(bench, code):
    m = bench.app.diag.server.dtcs
    return m.records[m.index(code)].status


def test_no_diagnostic_frame_without_a_request_and_the_command_comes_first():
    b = Bench()
    for _ in range(300):
        out = b.step()
        assert all(f.can_id != RESP for f in out)
    b.tl.send(bytes.fromhex("22F195"))
    for _ in range(5):
        out = b.step()
        ids = [f.can_id for f in out]
        if RESP in ids:
            assert ids.index(RESP) > ids.index(dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD])
            break
    else:
        raise AssertionError("no response")


def test_read_live_dids_and_a_segmented_response():
    b = Bench()
    b.run(400)
    r = b.ask("2201010105")
    assert r == "620101" "02" "0105" f"{SPEED_RAW:04X}"
    r = b.ask("22F195F1A0")  # 39 bytes: first frame + consecutive frames
    assert r.startswith("62F195") and bytes.fromhex(r[6:38]).rstrip(b"\0") == b"cdc-sil 0.1.0"
    # the ECU paces its consecutive frames by 10 ms whatever the tester's STmin (0 here)
    segs = [f for f in b.responses if f.data[0] >> 4 in (1, 2)]
    assert len(segs) >= 6


def test_a_body_outage_sets_pending_then_confirms_with_its_snapshot_and_clears():
    b = Bench()
    b.run(200)
    assert b.ask("190209") == "59027F"  # nothing failed
    b.send_body = False
    b.run(30)  # the deadline (10 cycles of 2 ms) passes: testFailed, pending
    st = status_of(b, 0xC11187)
    assert st & D.TEST_FAILED and st & D.PENDING and not st & D.CONFIRMED
    b.run(300)  # 0.5 s more: confirmed
    r = b.ask("190208")
    assert "C11187" in r and int(r[r.index("C11187") + 6:][:2], 16) & D.CONFIRMED
    snap = b.ask("1904C1118701")
    assert snap.startswith("5904C11187") and f"0105{SPEED_RAW:04X}" in snap and "010102" in snap
    b.send_body = True
    b.run(50)
    assert not status_of(b, 0xC11187) & D.TEST_FAILED and status_of(b, 0xC11187) & D.CONFIRMED
    assert b.ask("14FFFFFF") == "54"
    assert b.ask("190208") == "59027F"


def test_corrupt_frames_set_the_crc_dtc():
    b = Bench()
    b.run(100)
    for _ in range(5):
        bad = bytearray(b._frame(dbc.MSG_ACCEL_BODY, AccBodyFront=1).data)
        bad[0] ^= 0xFF
        b.step([Frame(dbc.FRAME_IDS[dbc.MSG_ACCEL_BODY], bytes(bad))])
    assert status_of(b, 0xC40083) & D.TEST_FAILED


def test_write_beta_table_applies_at_ecu_reset_and_classifier_reset_routine():
    b = Bench()
    b.run(50)
    assert b.ask("1003").startswith("5003")
    seed = int(b.ask("2701")[4:], 16)
    assert b.ask("2702" + f"{key_for_seed(seed):08X}") == "6702"
    table = (32768, 32768, 16384, 16384, 16384, 8192, 8192, 0)
    assert b.ask("2E0201" + "".join(f"{v:04X}" for v in table)) == "6E0201"
    assert b.app.config.beta_by_level[2] == 1.0  # not before the reset
    resets = b.app.classifier.resets
    assert b.ask("31010201") == "71010201"
    assert b.app.classifier.resets == resets + 1
    assert b.ask("1101") == "5101"
    b.run(5)
    assert b.app.config.beta_by_level[2] == 0.5 and b.app.config.beta_by_level[7] == 0.0
    assert b.app.diag.server.session == 1 and not b.app.diag.server.security.unlocked
    assert b.ask("220201") == "620201" + "".join(f"{v:04X}" for v in table)


def test_functional_tester_present_and_session():
    b = Bench()
    b.run(20)
    out = b.step([Frame(FUNC, bytes([0x02, 0x3E, 0x80]) + bytes([0xCC] * 5))])
    assert all(f.can_id != RESP for f in out)
    b.step([Frame(FUNC, bytes([0x02, 0x10, 0x03]) + bytes([0xCC] * 5))])
    b.run(3)
    assert b.app.diag.server.session == 3
    assert b.responses and b.responses[-1].data[:3] == bytes([0x06, 0x50, 0x03])


@pytest.mark.parametrize("data", [b"", b"\x10", bytes(8), bytes([0x21] * 8), bytes([0x10, 0xFF] + [0] * 6)])
def test_garbage_on_the_diagnostic_ids_never_raises(data):
    b = Bench()
    b.run(5)
    b.step([Frame(REQ, data), Frame(FUNC, data), Frame(REQ, data, is_extended_id=True)])
    b.run(5)
    assert b.app.faults["internal"] == 0


def test_cdc_sil_diag_without_an_ecu_is_one_line_and_exit_1(capsys):
    from tools import cli
    from tools.hub import Hub

    with Hub("127.0.0.1", 0) as hub:
        rc = cli.main(["diag", "--hub", f"127.0.0.1:{hub.port}", "--timeout-s", "0.3", "read", "speed"])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and err == "cdc-sil diag: no response from the ECU within 0.3 s"
    # refused before any bus is opened (the hub port is closed by now)
    assert cli.main(["diag", "--hub", f"127.0.0.1:{hub.port}", "read", "0x1234", "speed"]) == 2
    assert "read DID 0x1234 alone" in capsys.readouterr().err
    assert cli.main(["diag", "--hub", f"127.0.0.1:{hub.port}", "write", "beta-table", "2,0,0,0,0,0,0,0"]) == 2
    assert "expected 8 betas in [0, 1]" in capsys.readouterr().err


def test_every_count_a_dtc_judges_is_one_the_app_keeps():
    from ecu.app import FAULT_KINDS
    from ecu.diag.monitors import COUNTED_KINDS

    assert {kind for kind, _ in COUNTED_KINDS} <= set(D.DTC_KINDS)
    assert {count for _, count in COUNTED_KINDS} <= set(FAULT_KINDS)


def test_a_masquerade_sets_the_masquerade_dtc():
    b = Bench()
    b.run(50)
    assert status_of(b, 0xC40081) == 0  # tested (the app counts masquerades) and passed
    cmd = CODEC[dbc.MSG_DAMPER_CMD]
    buf = bytearray(cmd.encode_raw([0] * len(cmd.signal_names)))
    protect(DATA_IDS[dbc.MSG_DAMPER_CMD], buf, 0)  # a CRC-valid command: only the ECU sends it
    b.step([Frame(cmd.frame_id, bytes(buf))])
    st = status_of(b, 0xC40081)
    assert b.app.faults["own_id"] == 1
    assert st & D.TEST_FAILED and st & D.PENDING and st & D.FAILED_SINCE_CLEAR
    b.run(5)  # no new masquerade: the test passes again, the DTC stays pending this cycle
    st = status_of(b, 0xC40081)
    assert not st & D.TEST_FAILED and st & D.PENDING
    assert "C40081" in b.ask("190204")  # the tester reads it pending
    # a diagnostic response on the ECU's ID from another node is a masquerade too
    b.step([Frame(RESP, bytes([0x03, 0x7F, 0x22, 0x31]) + b"\xcc" * 4)])
    assert b.app.faults["own_id"] == 2 and status_of(b, 0xC40081) & D.TEST_FAILED
    assert b.app.faults["internal"] == 0


def test_the_apps_diag_key_is_the_key_of_its_observation():
    """The key the diagnostic port skips quiet steps on (EcuApp.diag_key) is
    observation_key(diag_observation()) in every step: outages, corrupt frames, recovery."""
    from ecu.diag.monitors import observation_key

    b = Bench()
    app = b.app
    assert app.diag_key() == observation_key(app.diag_observation())
    for i in range(600):
        b.send_body = not 150 <= i < 260
        extra = []
        if 300 <= i < 304:  # corrupt body frames: the crc count goes up
            bad = bytearray(b._frame(dbc.MSG_ACCEL_BODY, AccBodyFront=1).data)
            bad[0] ^= 0xFF
            extra.append(Frame(dbc.FRAME_IDS[dbc.MSG_ACCEL_BODY], bytes(bad)))
        b.step(extra)
        assert app.diag_key() == observation_key(app.diag_observation()), i
    assert app.faults["crc"] > 0 and app.faults["timeout"] > 0
