"""E2E profile 11: published vectors, an independent CRC model, and the receiver state machine."""

from __future__ import annotations

import e2e as autosar_e2e
import pytest
from crccheck.crc import Crc8SaeJ1850
from hypothesis import given, settings
from hypothesis import strategies as st

import dbc
from dbc.e2e import (COUNTER_MAX, DATA_IDS, E2EConfig, E2EReceiver, E2EState, E2EStatus, check_crc,
                     data_id_of, integrity, next_counter, protect, protected, receiver_for)
from dbc.errors import CodecError

CYCLE_NS = 2_000_000

# --- published vectors ----------------------------------------------------------------------
# CRC-8 SAE J1850 check values of the AUTOSAR "Specification of CRC Routines" (SWS CRC
# Library, 8-bit SAE J1850 CRC calculation, table of example results; start 0xFF, final XOR
# 0xFF), as also used by the autosar-e2e package's own tests (zariiii9003/autosar-e2e,
# test/test_crc.py) and the CRC catalogue check value 0x4B for "123456789".
CRC8_SAE_J1850_VECTORS = [
    (bytes.fromhex("00000000"), 0x59),
    (bytes.fromhex("F20183"), 0x37),
    (bytes.fromhex("0FAA0055"), 0x79),
    (bytes.fromhex("00FF5511"), 0xB8),
    (bytes.fromhex("332255AABBCCDDEEFF"), 0xCB),
    (bytes.fromhex("926B55"), 0x8C),
    (bytes.fromhex("FFFFFFFF"), 0x74),
    (b"123456789", 0x4B),
]
# E2E profile 11 examples of the AUTOSAR PRS E2E Protocol ("E2E Profile 11 protocol
# examples": 8-byte data, CRC at bit 0, counter at bit 8, Data ID 0x123; variant 11A = mode
# BOTH, variant 11C = mode NIBBLE). Taken as reproduced in autosar-e2e's test/test_p11.py
# (zariiii9003/autosar-e2e; profile 1 with the same layout gives the same BOTH values in
# test/test_p01.py); the AUTOSAR PDF itself was not at hand offline to re-read.
# (counter, expected protected payload)
P11_BOTH_0x123 = [(0, bytes.fromhex("cc00000000000000")), (1, bytes.fromhex("9101000000000000"))]
P11_NIBBLE_0x123 = [(0, bytes.fromhex("2a10000000000000")), (1, bytes.fromhex("7711000000000000"))]
# autosar-e2e's own "long example (e.g. SOME/IP)": 16 bytes, header at byte 8 (not an AUTOSAR value)
P11_NIBBLE_0x123_LONG = [(0, bytes.fromhex("00" * 8 + "7d10" + "00" * 6))]


@pytest.mark.parametrize("data, crc", CRC8_SAE_J1850_VECTORS)
def test_crc8_sae_j1850_autosar_vectors(data, crc):
    assert autosar_e2e.crc.calculate_crc8(data) == crc
    assert Crc8SaeJ1850.calc(data) == crc  # the independent implementation agrees


@pytest.mark.parametrize("counter, expected", P11_BOTH_0x123)
def test_protect_matches_prs_profile11_both_example(counter, expected):
    buf = bytearray(8)
    protect(0x123, buf, counter)
    assert bytes(buf) == expected
    assert check_crc(0x123, expected) and check_crc(0x123, bytearray(expected))
    corrupted = bytearray(expected)
    corrupted[5] ^= 0x04
    assert not check_crc(0x123, corrupted)


@pytest.mark.parametrize("vectors, length, offset", [(P11_NIBBLE_0x123, 0, 0), (P11_NIBBLE_0x123_LONG, 16, 8)])
def test_library_matches_prs_profile11_nibble_examples(vectors, length, offset):
    # the matrix uses mode BOTH; this pins the library itself to the other published examples
    for counter, expected in vectors:
        buf = bytearray(len(expected))
        buf[offset + 1] = counter
        autosar_e2e.p11.e2e_p11_protect(buf, 0x123, data_id_mode=autosar_e2e.p11.E2E_P11_DATAID_NIBBLE,
                                        length=length, offset=offset, increment_counter=False)
        assert bytes(buf) == expected


def _p11_both_model(data_id: int, data: bytes) -> int:
    """Profile 11 mode BOTH from its definition, with crccheck's CRC-8 SAE J1850 (poly 0x1D).

    The E2E library chains Crc_CalculateCRC8 calls so that start value and final XOR cancel:
    CRC-8/0x1D with start 0x00 and no final XOR over (ID low, ID high, bytes 1..n-1).
    crccheck's class XORs its output with 0xFF, so undo that.
    """
    return Crc8SaeJ1850.calc(bytes([data_id & 0xFF, data_id >> 8]) + data[1:], initvalue=0x00) ^ 0xFF


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.integers(0, 0xFFFF), st.binary(min_size=2, max_size=8), st.integers(0, COUNTER_MAX))
def test_protect_equals_independent_crc_model(data_id, payload, counter):
    buf = bytearray(payload)
    protect(data_id, buf, counter)
    assert buf[1] == (payload[1] & 0xF0) | counter  # payload bits 12..15 survive
    assert bytes(buf[2:]) == payload[2:]
    assert buf[0] == _p11_both_model(data_id, bytes(buf))
    assert check_crc(data_id, bytes(buf))


def test_protect_rejects_sender_bugs():
    for counter in (-1, 15, 16):
        with pytest.raises(CodecError, match="counter"):
            protect(0x110, bytearray(8), counter)
    with pytest.raises(CodecError, match="at least 2 bytes"):
        protect(0x110, bytearray(1), 0)
    assert not check_crc(0x110, b"\x00")


def test_data_ids_are_the_can_ids_and_catch_masquerade():
    assert DATA_IDS == {n: i for n, i in dbc.FRAME_IDS.items() if n in dbc.E2E_PROTECTED}
    assert len(set(DATA_IDS.values())) == len(DATA_IDS)
    assert data_id_of("PLANT_AccelBody") == 0x111
    with pytest.raises(CodecError):
        data_id_of("Nope")
    frame = protected(0x110, bytes(8), 3)
    assert check_crc(0x110, frame) and not check_crc(0x111, frame)


def test_counter_sequence_wraps_at_14():
    seq = [0]
    for _ in range(30):
        seq.append(next_counter(seq[-1]))
    assert seq[:16] == list(range(15)) + [0] and max(seq) == COUNTER_MAX


# --- receiver -------------------------------------------------------------------------------

class Sender:
    """A PLANT_AccelAxle sender for driving receivers in tests."""

    def __init__(self, data_id=0x110, length=8):
        self.data_id, self.length, self.counter, self.t_ns = data_id, length, 0, 0

    def frame(self, *, skip=0, counter=None):
        """The next frame (``skip`` counters lost before it); advances time by one cycle."""
        for _ in range(skip):
            self.counter = next_counter(self.counter)
        c = self.counter if counter is None else counter
        data = protected(self.data_id, bytes([0, 0]) + bytes(range(self.length - 2)), c)
        self.counter = next_counter(c)
        self.t_ns += CYCLE_NS
        return self.t_ns, data


def _receiver(**cfg):
    return E2EReceiver(0x110, 8, CYCLE_NS, config=E2EConfig(**cfg) if cfg else None)


def test_receiver_walks_every_status_and_state():
    rx = _receiver()
    tx = Sender()
    seen_status, seen_state = set(), set()

    def record(res):
        seen_status.add(res.status)
        seen_state.add(res.state)
        return res

    assert rx.state is E2EState.NODATA
    # NODATA: no frame, then a corrupt frame: both keep NODATA
    assert record(rx.tick(0)) == (E2EStatus.NONEWDATA, E2EState.NODATA, False)
    t, good = tx.frame()
    bad = bytearray(good)
    bad[4] ^= 1
    assert record(rx.check(t, bad))[:2] == (E2EStatus.WRONGCRC, E2EState.NODATA)
    # first intact frame (counter 0 after reference 14): OK, enters INIT without being counted
    assert record(rx.check(t, good))[:2] == (E2EStatus.OK, E2EState.INIT)
    assert rx.ok_count == 0
    # min_ok_init = 2 OKs -> VALID
    assert record(rx.check(*tx.frame()))[:2] == (E2EStatus.OK, E2EState.INIT)
    res = record(rx.check(*tx.frame()))
    assert res[:2] == (E2EStatus.OK, E2EState.VALID) and res.usable
    # the same frame again: REPEATED, not usable, state unchanged
    t, data = tx.frame()
    rx.check(t, data)
    res = record(rx.check(t + 1000, data))
    assert res[:2] == (E2EStatus.REPEATED, E2EState.VALID) and not res.usable
    # one frame lost: OKSOMELOST is OK for the state machine; a jump of 5: WRONGSEQUENCE
    assert record(rx.check(*tx.frame(skip=1)))[:2] == (E2EStatus.OKSOMELOST, E2EState.VALID)
    assert record(rx.check(*tx.frame(skip=4)))[:2] == (E2EStatus.WRONGSEQUENCE, E2EState.VALID)
    # ... and the sequence resynchronises on the next frame
    assert record(rx.check(*tx.frame())).status is E2EStatus.OK
    # wrong DLC: an error; a second error in the window (max_error_valid = 1): INVALID
    t, data = tx.frame()
    assert record(rx.check(t, data[:7]))[:2] == (E2EStatus.WRONGLENGTH, E2EState.VALID)
    t, data = tx.frame()
    assert record(rx.check(t, data + b"\x00"))[:2] == (E2EStatus.WRONGLENGTH, E2EState.INVALID)
    # INVALID -> VALID only once no error is left in the window and min_ok_invalid OKs are in it
    for _ in range(12):
        res = record(rx.check(*tx.frame()))
        expect_valid = rx.error_count <= 0 and rx.ok_count >= 4
        assert (res.state is E2EState.VALID) == expect_valid
    assert rx.state is E2EState.VALID
    # a cycle with no frame (late after 1.5 cycles): NONEWDATA enters the window
    before = rx.counts[E2EStatus.NONEWDATA]
    assert record(rx.tick(tx.t_ns + 2 * CYCLE_NS))[:2] == (E2EStatus.NONEWDATA, E2EState.VALID)
    assert rx.counts[E2EStatus.NONEWDATA] == before + 1
    assert seen_status == set(E2EStatus) and seen_state == set(E2EState)
    for status in E2EStatus:
        assert rx.counts[status] >= 1, status


def test_init_goes_invalid_on_errors():
    rx = _receiver()
    tx = Sender()
    rx.check(*tx.frame())
    assert rx.state is E2EState.INIT
    for expected in (E2EState.INIT, E2EState.INVALID):  # max_error_init = 1
        t, data = tx.frame()
        assert rx.check(t, b"\xff" + data[1:]).state is expected


def test_counter_15_is_rejected_even_with_a_matching_crc():
    rx = _receiver()
    buf = bytearray(8)
    buf[1] = 0x0F
    autosar_e2e.p11.e2e_p11_protect(buf, 0x110, increment_counter=False)  # writes a CRC over it
    assert rx.check(CYCLE_NS, buf).status is E2EStatus.WRONGCRC


@pytest.mark.parametrize("ref", range(15))
def test_counter_delta_classification(ref):
    cfg = E2EConfig(max_delta_counter=3)
    for received in range(15):
        rx = E2EReceiver(0x110, 8, CYCLE_NS, config=cfg)
        rx.reference_counter = ref
        delta = (received - ref) % 15
        expected = {0: E2EStatus.REPEATED, 1: E2EStatus.OK, 2: E2EStatus.OKSOMELOST,
                    3: E2EStatus.OKSOMELOST}.get(delta, E2EStatus.WRONGSEQUENCE)
        assert rx.check(CYCLE_NS, protected(0x110, bytes(8), received)).status is expected


def _valid_receiver(**kw):
    rx = E2EReceiver(0x110, 8, CYCLE_NS, **kw)
    tx = Sender()
    for _ in range(10):
        rx.check(*tx.frame())
    assert rx.state is E2EState.VALID and rx.ok_count == 8
    return rx, tx


def test_missed_cycles_enter_nonewdata_once_each_and_invalidate():
    rx, tx = _valid_receiver(timeout_ns=100 * CYCLE_NS)
    t0 = tx.t_ns
    # calling tick several times inside one cycle counts the missed cycle once
    for dt in (CYCLE_NS // 2, CYCLE_NS, CYCLE_NS + 1):
        assert rx.tick(t0 + dt).status is E2EStatus.NONEWDATA
    assert rx.counts[E2EStatus.NONEWDATA] == 0  # not late before 1.5 cycles
    states = []
    for k in range(1, 9):
        states.append(rx.tick(t0 + k * CYCLE_NS + CYCLE_NS // 2).state)
    assert rx.counts[E2EStatus.NONEWDATA] == 8
    # each miss displaces an OK; below min_ok_valid = 3 OKs (6th miss) the state is INVALID
    assert states == [E2EState.VALID] * 5 + [E2EState.INVALID] * 3
    assert not rx.timed_out  # the deadline is far away in this test


def test_a_long_gap_is_counted_in_full_with_a_bounded_loop():
    rx, tx = _valid_receiver(timeout_ns=10**15)
    rx.tick(tx.t_ns + 10**6 * CYCLE_NS)
    # frames were due at +1 .. +(10**6 - 1) cycles; the one due now is not late yet
    assert rx.counts[E2EStatus.NONEWDATA] == 10**6 - 1
    assert rx.state is E2EState.INVALID and rx.ok_count == 0


def test_timeout_is_one_event_and_ends_with_fresh_data():
    rx, tx = _valid_receiver()  # default timeout 10 cycles
    t_last = tx.t_ns
    assert not rx.tick(t_last + 10 * CYCLE_NS).timed_out  # exactly at the deadline: not yet
    res = rx.tick(t_last + 10 * CYCLE_NS + 1)
    assert res.timed_out and res.state is E2EState.INVALID and rx.timeouts == 1
    assert rx.ok_count == 0 and rx.error_count == 0  # window cleared
    rx.tick(t_last + 50 * CYCLE_NS)
    assert rx.timeouts == 1  # still the same event
    tx.t_ns = t_last + 51 * CYCLE_NS
    res = rx.check(*tx.frame())
    assert not res.timed_out and res.state is E2EState.INVALID
    for _ in range(3):
        res = rx.check(*tx.frame())
    assert res.state is E2EState.VALID  # min_ok_invalid = 4 fresh OKs


def test_repeated_frames_do_not_keep_the_deadline_alive():
    rx, tx = _valid_receiver()
    t, data = tx.frame()
    rx.check(t, data)
    results = [rx.check(t + k * CYCLE_NS, data) for k in range(1, 12)]
    assert all(r.status is E2EStatus.REPEATED for r in results)
    assert [r.timed_out for r in results] == [False] * 10 + [True]
    assert rx.timeouts == 1


def test_timeout_without_any_frame_stays_nodata():
    rx = _receiver()
    assert not rx.tick(5 * 10**9).timed_out  # first call starts the deadline
    res = rx.tick(5 * 10**9 + 10 * CYCLE_NS + 1)
    assert res == (E2EStatus.NONEWDATA, E2EState.NODATA, True) and rx.timeouts == 1


def test_reset_keeps_counts():
    rx, _ = _valid_receiver()
    rx.reset()
    assert rx.state is E2EState.NODATA and rx.ok_count == 0 and rx.counts[E2EStatus.OK] == 10


@pytest.mark.parametrize("kwargs, field", [
    ({"max_delta_counter": 0}, "max_delta_counter"),
    ({"max_delta_counter": 15}, "max_delta_counter"),
    ({"window_size": 0}, "window_size"),
    ({"min_ok_valid": 9}, "min_ok_valid"),
    ({"max_error_invalid": -1}, "max_error_invalid"),
    ({"min_ok_init": 0}, "min_ok_init"),
])
def test_config_errors_name_the_field(kwargs, field):
    with pytest.raises(CodecError, match=field):
        E2EConfig(**kwargs)


@pytest.mark.parametrize("kwargs, match", [
    ({"data_id": -1}, "data_id"), ({"length": 1}, "length"), ({"cycle_ns": 0}, "cycle_ns"),
    ({"timeout_ns": CYCLE_NS - 1}, "timeout_ns"),
])
def test_receiver_argument_errors(kwargs, match):
    args = {"data_id": 0x110, "length": 8, "cycle_ns": CYCLE_NS, **kwargs}
    with pytest.raises(CodecError, match=match):
        E2EReceiver(**args)


def test_receiver_for_takes_dlc_and_cycle_from_the_dbc():
    db = dbc.load_database()
    for msg in (m for m in db.messages if m.name in dbc.E2E_PROTECTED):
        rx = receiver_for(msg.name)
        assert (rx.data_id, rx.length, rx.cycle_ns, rx.timeout_ns) == (
            msg.frame_id, msg.length, msg.cycle_time * 1_000_000, 10 * msg.cycle_time * 1_000_000)
    with pytest.raises(CodecError):
        receiver_for("Nope")


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.sampled_from(["ok", "skip", "jump", "repeat", "crc", "len", "tick", "gap"]),
                          st.integers(1, 3)), max_size=60))
def test_random_event_streams_never_raise_and_keep_invariants(events):
    rx = _receiver()
    tx = Sender()
    n_checks = 0
    last = None
    for kind, k in events:
        if kind in ("tick", "gap"):
            res = rx.tick(tx.t_ns + (k * 7 * CYCLE_NS if kind == "gap" else CYCLE_NS))
            tx.t_ns += k * 7 * CYCLE_NS if kind == "gap" else CYCLE_NS
        else:
            if kind == "repeat" and last is not None:
                t, data = tx.t_ns + 1, last
            else:
                t, data = tx.frame(skip={"skip": 1, "jump": 6}.get(kind, 0))
            last = data
            if kind == "crc":
                data = bytes([data[0] ^ 0x55]) + data[1:]
            elif kind == "len":
                data = data[:k + 2] if k < 3 else data + b"\x00"
            res = rx.check(t, data)
            n_checks += 1
        assert 0 <= rx.ok_count + rx.error_count <= rx.config.window_size
        if res.state is E2EState.VALID and rx.state is E2EState.VALID:
            assert rx.error_count <= max(rx.config.max_error_valid, rx.config.max_error_init)
    assert sum(n for s, n in rx.counts.items() if s is not E2EStatus.NONEWDATA) == n_checks


def test_integrity_is_length_then_crc():
    good = protected(0x110, bytes(8), 3)
    assert integrity(0x110, 8, good) is E2EStatus.OK and integrity(0x110, 8, bytearray(good)) is E2EStatus.OK
    assert integrity(0x110, 8, good[:7]) is E2EStatus.WRONGLENGTH
    assert integrity(0x110, 8, good + b"\x00") is E2EStatus.WRONGLENGTH
    assert integrity(0x111, 8, good) is E2EStatus.WRONGCRC  # masquerade
    assert integrity(0x110, 8, bytes([good[0] ^ 1]) + good[1:]) is E2EStatus.WRONGCRC


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.sampled_from(["ok", "skip", "jump", "repeat", "crc", "len", "gap"]),
                          st.integers(1, 3)), max_size=60))
def test_check_verified_with_a_precomputed_integrity_equals_check(events):
    a, b = _receiver(), _receiver()
    tx = Sender()
    last = None
    for kind, k in events:
        if kind == "gap":
            tx.t_ns += k * 7 * CYCLE_NS
            continue
        t, data = (tx.t_ns + 1, last) if kind == "repeat" and last is not None else \
            tx.frame(skip={"skip": 1, "jump": 6}.get(kind, 0))
        last = data
        if kind == "crc":
            data = bytes([data[0] ^ 0x55]) + data[1:]
        elif kind == "len":
            data = data[:k + 2] if k < 3 else data + b"\x00"
        status = integrity(a.data_id, a.length, data)
        assert a.check(t, data) == b.check_verified(t, status, data[1] & 0x0F if status is E2EStatus.OK else 0)
    assert a.counts == b.counts and a.timeouts == b.timeouts and a.reference_counter == b.reference_counter


# --- a long in-order stream ----------------------------------------------------------------
# (the cost per call of protect and check is a figure of ``cdc-sil bench ecu``, not a test)

def test_a_long_in_order_stream_checks_ok_throughout():
    """Every frame of a long in-order stream (the counter wrapping many times) is OK."""
    n = 5_000
    tx = Sender()
    frames = [tx.frame()[1] for _ in range(15)]
    rx = E2EReceiver(0x110, 8, CYCLE_NS)
    for k in range(1, n + 1):
        res = rx.check(k * CYCLE_NS, frames[k % 15])
    assert rx.counts[E2EStatus.OK] >= n - 1 and rx.state is E2EState.VALID and res.state is E2EState.VALID
