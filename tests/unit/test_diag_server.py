"""UDS server (ecu.diag.server): every service, every negative response, sessions and S3."""

from __future__ import annotations

import pytest

from ecu.diag import dids
from ecu.diag.calibration import Calibration
from ecu.diag.dtc import CONFIRMED, MonitorResult, Snapshot
from ecu.diag.security import key_for_seed
from ecu.diag.server import Action, ServerConfig, Session, UdsServer

CAL = Calibration.from_physical((1.0, 1.0, 1.0, 0.6, 0.6, 0.3, 0.3, 0.3), 6.0)
LIVE = Snapshot(5120, 2, 800, 900)
S = 1_000_000_000


def server(**kw) -> UdsServer:
    return UdsServer(ServerConfig(**kw), CAL)


def ask(s: UdsServer, hexstr: str, t_ns: int = 0, functional: bool = False) -> str | None:
    r = s.handle(t_ns, bytes.fromhex(hexstr), functional=functional)
    return None if r is None else r.hex().upper()


def unlock(s: UdsServer, t_ns: int = 0) -> None:
    assert ask(s, "1003", t_ns).startswith("5003")
    seed = int(ask(s, "2701", t_ns)[4:], 16)
    assert ask(s, "2702" + f"{key_for_seed(seed):08X}", t_ns) == "6702"


def test_session_control_and_tester_present():
    s = server()
    assert ask(s, "1001") == "5001003201F4"
    assert ask(s, "1003") == "5003003201F4" and s.session is Session.EXTENDED
    assert ask(s, "3E00") == "7E00"
    assert ask(s, "3E80") is None  # suppressPosRspMsgIndicationBit


@pytest.mark.parametrize("req,nrc", [
    ("1002", "22"),  # programming refused: conditionsNotCorrect
    ("1005", "12"), ("10", "13"), ("100300", "13"),
    ("3E01", "12"), ("3E0000", "13"),
    ("1102", "12"), ("110100", "13"),
    ("22", "13"), ("22F1", "13"), ("221234", "31"), ("22F195F1", "13"), ("22" + "0101" * 9, "13"),
    ("1903", "12"), ("1902", "13"), ("1904C11087", "13"), ("1904C1108702", "31"), ("1904123456" + "01", "31"),
    ("190A00", "13"),
    ("14FFFF", "13"), ("14123456", "31"),
    ("85", "11"), ("BA0102", "11"),
])
def test_negative_responses_in_the_default_session(req, nrc):
    sid = req[:2]
    assert ask(server(), req) == "7F" + sid + nrc


@pytest.mark.parametrize("req", ["2E0201" + "8000" * 8, "2701", "27020000", "31010202"])
def test_extended_only_services_are_refused_in_the_default_session(req):
    assert ask(server(), req) == "7F" + req[:2] + "7F"  # serviceNotSupportedInActiveSession


def test_read_identification_calibration_and_live_dids():
    s = server(software_version="sw 1.2", calibration_id="TT-v1")
    assert ask(s, "22F195") == "62F195" + b"sw 1.2".ljust(16, b"\0").hex().upper()
    assert ask(s, "22F1A1") == "62F1A1" + f"{CAL.checksum():08X}"
    s.live = dids.LiveData(level=3, log_gd_q10=-5 * 1024, beta_q15=19661, i_front_ma=700, i_rear_ma=1200,
                           speed_uq8_8=20 * 256, fault_counts=(1, 2, 3, 4, 5, 6, 7, 70000))
    r = ask(s, "2201010102010301040105")
    assert r == "620101" "03" "0102" "EC00" "0103" "4CCD" "0104" "02BC04B0" "0105" "1400"
    assert ask(s, "220106") == "620106" "0001000200030004000500060007FFFF"
    assert ask(s, "220201") == "620201" + "".join(f"{b:04X}" for b in CAL.beta_q15)
    assert ask(s, "220202") == "6202020180"


def test_write_calibration_needs_extended_session_and_security():
    s = server()
    ask(s, "1003")
    assert ask(s, "2E0202" + "0200") == "7F2E33"  # locked: securityAccessDenied
    unlock(s)
    s.take_nvm_change()
    assert ask(s, "2E0202" + "0200") == "6E0202"
    assert s.calibration.confirm_margin_q6 == 0x200 and s.take_nvm_change()
    assert ask(s, "2E0201" + "8000" * 7 + "4000") == "6E0201"
    assert s.calibration.beta_q15[-1] == 0x4000
    assert ask(s, "220201")[-4:] == "4000"


@pytest.mark.parametrize("req,nrc", [
    ("2E0202" + "1901", "31"),  # 6401 > 100 decade^2: out of range
    ("2E0201" + "8001" + "8000" * 7, "31"),  # beta > 1
    ("2E0202" + "01", "13"), ("2E020201", "13"), ("2E0202", "13"), ("2E01010100", "31"),  # read-only DID
    ("2EF19500", "31"),
])
def test_write_negative_responses(req, nrc):
    s = server()
    unlock(s)
    assert ask(s, req) == "7F2E" + nrc
    assert s.calibration == CAL


def test_security_access_sequence_attempts_and_delay():
    s = server()
    ask(s, "1003")
    assert ask(s, "270212345678") == "7F2724"  # key before seed: requestSequenceError
    assert ask(s, "2703") == "7F2712"
    assert ask(s, "270100") == "7F2713"
    for k, nrc in enumerate(["35", "35", "36"]):
        seed = int(ask(s, "2701", k)[4:], 16)
        assert ask(s, "2702" + f"{key_for_seed(seed) ^ 1:08X}", k) == "7F27" + nrc
    assert ask(s, "2701", 2 * S) == "7F2737"  # requiredTimeDelayNotExpired
    seed = int(ask(s, "2701", 11 * S)[4:], 16)
    assert ask(s, "2702" + f"{key_for_seed(seed):08X}", 11 * S) == "6702"
    assert ask(s, "2701", 11 * S) == "670100000000"  # unlocked: zero seed


def test_session_change_and_s3_timeout_relock():
    s = server()
    unlock(s)
    assert s.security.unlocked
    ask(s, "1003", 1 * S)
    assert not s.security.unlocked
    unlock(s, 2 * S)
    s.tick(6 * S)
    assert s.session is Session.EXTENDED
    ask(s, "3E00", 6 * S)  # TesterPresent keeps the session
    s.tick(int(10.9 * S))
    assert s.session is Session.EXTENDED
    s.tick(12 * S)
    assert s.session is Session.DEFAULT and not s.security.unlocked


def test_read_dtc_information_and_snapshot():
    s = server()
    assert ask(s, "190108") == "59017F010000"
    for t in range(0, S, 10_000_000):
        s.dtcs.report(t, "timeout_speed", MonitorResult.FAILED, LIVE)
    assert ask(s, "190108") == "59017F010001"
    assert ask(s, "190208") == "59027F" "C12087" "2F"
    r = ask(s, "1904C1208701")
    assert r == "5904C120872F" "01" "03" "0105" "1400" "0101" "02" "0104" "0320" "0384"
    assert ask(s, "1904C1108701") == "5904C1108750"  # no failure yet: no record
    assert ask(s, "190A").startswith("590A7F") and len(ask(s, "190A")) == 6 + 8 * 9


def test_clear_one_or_all():
    s = server()
    s.dtcs.report(0, "failsafe", MonitorResult.FAILED, LIVE)
    s.dtcs.report(0, "timeout_axle", MonitorResult.FAILED, LIVE)
    assert ask(s, "14500100") == "54"
    assert ask(s, "190201") == "59027F" "C11087" "27"
    assert ask(s, "14FFFFFF") == "54"
    assert ask(s, "190201") == "59027F"


def test_ecu_reset_queues_the_action():
    s = server()
    assert ask(s, "1101") == "5101" and s.actions == [Action.HARD_RESET]
    assert ask(s, "1183") is None and s.actions[-1] is Action.SOFT_RESET


def test_routines():
    s = server()
    ask(s, "1003")
    assert ask(s, "31030202") == "7F3124"  # results before a start
    assert ask(s, "31010202") == "7101020200"
    s.dtcs.report(0, "timeout_axle", MonitorResult.FAILED, LIVE)
    assert ask(s, "31010202") == "7101020202"
    assert ask(s, "31030202") == "7103020202"
    assert ask(s, "31010201") == "7F3133"  # classifier reset needs security
    unlock(s)
    assert ask(s, "31010201") == "71010201" and Action.CLASSIFIER_RESET in s.actions
    assert ask(s, "31020201") == "7F3112" and ask(s, "31010999") == "7F3131" and ask(s, "310102") == "7F3113"


def test_functional_requests_suppress_unsupported_negatives():
    s = server()
    assert ask(s, "3E80", functional=True) is None
    assert ask(s, "85", functional=True) is None
    assert ask(s, "221234", functional=True) is None
    assert ask(s, "1002", functional=True) == "7F1022"  # other NRCs are still answered


def test_nvm_survives_a_new_server_and_failed_attempts_persist():
    s = server()
    for t in range(0, S, 10_000_000):
        s.dtcs.report(t, "failsafe", MonitorResult.FAILED, LIVE)
    ask(s, "1003")
    ask(s, "2701")
    assert ask(s, "270200000000") == "7F2735"
    img = s.nvm_image()
    s2 = UdsServer(ServerConfig(), CAL, img)
    assert s2.dtcs.records[s2.dtcs.index(0x500100)].status & CONFIRMED
    assert s2.security.failed_attempts == 1
    assert s2.dtcs.records[s2.dtcs.index(0x500100)].snapshot == LIVE


def test_corrupt_calibration_uses_defaults_and_reports_it():
    s = server()
    unlock(s)
    ask(s, "2E02020200")
    img = bytearray(s.nvm_image())
    img[-6] ^= 1
    import struct
    import zlib
    img[-4:] = struct.pack(">I", zlib.crc32(bytes(img[:-4])))
    s2 = UdsServer(ServerConfig(), CAL, bytes(img))
    assert s2.calibration_fault and s2.calibration == CAL and not s2.calibration_written
    s3 = UdsServer(ServerConfig(), CAL, s.nvm_image())
    assert s3.calibration_written and s3.calibration.confirm_margin_q6 == 0x200


def test_budget_has_the_diagnostic_rows_and_the_ecu_still_fits():
    from tools.commands.budget import RAM_TARGET_BYTES, ROM_TARGET_BYTES, compute_budget

    b = compute_budget()
    rows = {c.name: c for c in b.components}
    assert {"diag_isotp", "diag_dtc", "diag_server"} <= set(rows)
    assert rows["diag_dtc"].ram == 22 * 9 and rows["diag_isotp"].ram > 64
    assert b.ram <= RAM_TARGET_BYTES and b.rom <= ROM_TARGET_BYTES
