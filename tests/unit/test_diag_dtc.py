"""Fault memory (ecu.diag.dtc): ISO 14229-1 status transitions, debounce, confirmation, snapshot;
the NVM image (ecu.diag.nvm) and SecurityAccess (ecu.diag.security)."""

from __future__ import annotations

import pytest

from ecu.diag import dtc as D
from ecu.diag.calibration import Calibration
from ecu.diag.dtc import DTCS, DtcManager, Snapshot, MonitorResult
from ecu.diag.errors import DiagError
from ecu.diag.nvm import decode_image, encode_image, image_size
from ecu.diag.security import SecurityAccess, SecurityConfig, SecurityResult, key_for_seed

F, P = MonitorResult.FAILED, MonitorResult.PASSED
LIVE = Snapshot(speed_uq8_8=20 * 256, level=2, i_front_ma=800, i_rear_ma=900)
MS = 1_000_000


def status(m: DtcManager, kind: str) -> int:
    return m.records[[s.kind for s in m.specs].index(kind)].status


def test_blank_memory_is_not_completed():
    m = DtcManager()
    assert all(r.status == D.NOT_COMPLETED_SINCE_CLEAR | D.NOT_COMPLETED_THIS_CYCLE for r in m.records)
    assert m.matching(0xFF) == [(s.code, 0x50) for s in DTCS]
    assert m.matching(D.CONFIRMED) == []


def test_failure_sets_failed_pending_and_snapshot_then_passing_clears_test_failed_only():
    m = DtcManager()
    m.report(0, "timeout_axle", F, LIVE)
    st = status(m, "timeout_axle")
    assert st == D.TEST_FAILED | D.TEST_FAILED_THIS_CYCLE | D.PENDING | D.FAILED_SINCE_CLEAR
    rec = m.records[0]
    assert rec.snapshot == LIVE and rec.occurrences == 1
    m.report(10 * MS, "timeout_axle", P, LIVE._replace(level=5))
    assert status(m, "timeout_axle") == D.TEST_FAILED_THIS_CYCLE | D.PENDING | D.FAILED_SINCE_CLEAR
    m.report(20 * MS, "timeout_axle", F, LIVE._replace(level=5))
    assert rec.snapshot == LIVE and rec.occurrences == 2  # snapshot of the first failure kept


def test_a_lasting_failure_confirms_a_short_one_does_not():
    m = DtcManager()
    spec = m.specs[0]
    for t in range(0, spec.confirm_ns, 2 * MS):
        m.report(t, spec.kind, F, LIVE)
    assert not status(m, spec.kind) & D.CONFIRMED
    m.report(spec.confirm_ns, spec.kind, F, LIVE)
    assert status(m, spec.kind) & D.CONFIRMED
    m.report(spec.confirm_ns + 2 * MS, spec.kind, P, LIVE)
    assert status(m, spec.kind) & D.CONFIRMED and not status(m, spec.kind) & D.TEST_FAILED


def test_a_failure_in_the_cycle_after_a_pending_one_confirms():
    m = DtcManager()
    m.report(0, "failsafe", F, LIVE)
    m.report(MS, "failsafe", P, LIVE)
    m.start_operation_cycle()
    st = status(m, "failsafe")
    assert st & D.PENDING and not st & D.TEST_FAILED_THIS_CYCLE and st & D.NOT_COMPLETED_THIS_CYCLE
    m.report(0, "failsafe", F, LIVE)
    assert status(m, "failsafe") & D.CONFIRMED


def test_a_cycle_without_failure_clears_pending():
    m = DtcManager()
    m.report(0, "failsafe", F, LIVE)
    m.start_operation_cycle()
    m.report(0, "failsafe", P, LIVE)
    m.start_operation_cycle()
    assert not status(m, "failsafe") & D.PENDING
    assert status(m, "failsafe") & D.FAILED_SINCE_CLEAR


def test_debounce_needs_several_bad_frames_close_together():
    m = DtcManager()
    m.report(0, "crc", F, LIVE)
    m.report(1, "crc", F, LIVE)
    assert not status(m, "crc") & D.TEST_FAILED  # 16 < 24
    m.report(2, "crc", P, LIVE)  # a good frame: jump down to 0, then -1
    m.report(50, "crc", F, LIVE)
    m.report(51, "crc", F, LIVE)
    assert not status(m, "crc") & D.TEST_FAILED
    m.report(52, "crc", F, LIVE)
    assert status(m, "crc") & D.TEST_FAILED
    for t in range(53, 53 + 23):
        m.report(t, "crc", P, LIVE)
    assert status(m, "crc") & D.TEST_FAILED  # 24 -> 0 -> -23: not passed yet
    m.report(200, "crc", P, LIVE)
    assert not status(m, "crc") & D.TEST_FAILED


def test_clear_one_and_all():
    m = DtcManager()
    m.report(0, "crc", F, LIVE)
    for _ in range(3):
        m.report(0, "timeout_body", F, LIVE)
    m.report(0, "failsafe", F, LIVE)
    m.clear(m.index(0x500100))
    assert status(m, "failsafe") == D.STATUS_AFTER_CLEAR and m.records[m.index(0x500100)].snapshot is None
    assert status(m, "timeout_body") & D.TEST_FAILED
    m.clear()
    assert m.matching(D.FAILED_SINCE_CLEAR) == []


def test_unknown_kind_and_bad_spec_raise():
    with pytest.raises(DiagError, match="kind"):
        DtcManager().report(0, "nope", F, LIVE)
    with pytest.raises(DiagError, match="fail_at"):
        D.DtcSpec(code=0x123456, kind="x", text="", fail_at=0)


def test_one_dtc_per_kind_with_distinct_codes():
    assert len({s.code for s in DTCS}) == len(DTCS) == len(set(D.DTC_KINDS))
    assert {"timeout_axle", "timeout_body", "timeout_speed", "crc", "counter", "implausible", "failsafe",
            "calibration", "masquerade"} == set(D.DTC_KINDS)


# ------------------------------------------------------------------ NVM image
CAL = Calibration((32768,) * 3 + (19661,) * 2 + (9830,) * 3, 384)


def test_image_round_trips_the_fault_memory_attempts_and_calibration():
    m = DtcManager()
    m.report(0, "timeout_speed", F, LIVE)
    m.report(0, "failsafe", F, LIVE)
    img = encode_image(m.specs, m.records, 2, CAL)
    assert len(img) == image_size(len(DTCS))
    c = decode_image(m.specs, img)
    assert c.image_ok and c.calibration_ok and c.calibration == CAL and c.failed_attempts == 2
    assert c.records == m.records


@pytest.mark.parametrize("corrupt", ["none", "flip", "short", "magic"])
def test_a_missing_or_corrupt_image_loads_blank(corrupt):
    m = DtcManager()
    m.report(0, "failsafe", F, LIVE)
    img = bytearray(encode_image(m.specs, m.records, 0, CAL))
    data = {"none": None, "flip": bytes(img[:10]) + bytes([img[10] ^ 1]) + bytes(img[11:]), "short": bytes(img[:20]),
            "magic": b"XXXX" + bytes(img[4:])}[corrupt]
    c = decode_image(m.specs, data)
    assert not c.image_ok and c.notes
    assert all(r.status == D.STATUS_AFTER_CLEAR for r in c.records)
    assert c.calibration is None


def test_a_wrong_calibration_checksum_keeps_the_fault_memory_but_not_the_calibration():
    import struct
    import zlib

    m = DtcManager()
    m.report(0, "failsafe", F, LIVE)
    img = bytearray(encode_image(m.specs, m.records, 0, CAL))
    img[-6] ^= 0xFF  # a byte of the calibration CRC
    img[-4:] = struct.pack(">I", zlib.crc32(bytes(img[:-4])))
    c = decode_image(m.specs, bytes(img))
    assert c.image_ok and not c.calibration_ok and c.calibration is None
    assert c.records == m.records


def test_an_unwritten_calibration_is_not_loaded():
    m = DtcManager()
    c = decode_image(m.specs, encode_image(m.specs, m.records, 0, CAL, calibration_written=False))
    assert c.image_ok and c.calibration_ok and c.calibration is None


def test_calibration_range_and_checksum():
    assert Calibration.from_physical((1.0, 1.0, 1.0, 0.6, 0.6, 0.3, 0.3, 0.3), 6.0) == CAL
    assert Calibration.from_bytes(CAL.to_bytes()) == CAL
    assert CAL.checksum() != Calibration(CAL.beta_q15, 385).checksum()
    with pytest.raises(DiagError, match=r"beta_q15\[0\]"):
        Calibration((32769,) + (0,) * 7, 0)
    with pytest.raises(DiagError, match="confirm_margin_q6"):
        Calibration((0,) * 8, 6401)


# ------------------------------------------------------------------ SecurityAccess
def test_seed_and_key_unlock():
    s = SecurityAccess()
    res, seed = s.request_seed(123)
    assert res is SecurityResult.OK and seed != 0
    assert s.send_key(124, key_for_seed(seed)) is SecurityResult.OK and s.unlocked
    assert s.request_seed(125) == (SecurityResult.OK, 0)  # already unlocked: zero seed
    s.lock()
    assert not s.unlocked


def test_seeds_differ_and_a_key_without_seed_is_a_sequence_error():
    s = SecurityAccess()
    seeds = {s.request_seed(t)[1] for t in range(1, 50)}
    assert len(seeds) == 49
    s2 = SecurityAccess()
    assert s2.send_key(0, 0) is SecurityResult.SEQUENCE_ERROR


def test_wrong_keys_are_counted_then_delayed():
    s = SecurityAccess(SecurityConfig(max_attempts=3, delay_ns=1000))
    for k, expect in enumerate([SecurityResult.INVALID_KEY, SecurityResult.INVALID_KEY,
                                SecurityResult.EXCEEDED_ATTEMPTS]):
        _, seed = s.request_seed(k)
        assert s.send_key(k, key_for_seed(seed) ^ 1) is expect
    assert s.request_seed(500)[0] is SecurityResult.DELAY_NOT_EXPIRED
    res, seed = s.request_seed(1002)
    assert res is SecurityResult.OK
    assert s.send_key(1003, key_for_seed(seed)) is SecurityResult.OK and s.failed_attempts == 0


def test_power_on_with_attempts_exceeded_starts_with_the_delay():
    s = SecurityAccess(SecurityConfig(max_attempts=3, delay_ns=1000), failed_attempts=3)
    assert s.request_seed(5)[0] is SecurityResult.DELAY_NOT_EXPIRED
    assert s.request_seed(1006)[0] is SecurityResult.OK


def test_key_function_is_the_documented_one():
    seed = 0x11223344
    x = seed ^ 0x5A3C96E1
    x = ((x << 7) | (x >> 25)) & 0xFFFFFFFF
    assert key_for_seed(seed) == (x + 0x1F2E3D4C) & 0xFFFFFFFF
