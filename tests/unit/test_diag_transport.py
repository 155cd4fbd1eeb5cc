"""ISO-TP transport of the ECU (ecu.diag.transport) against can-isotp as the peer, and its timers."""

from __future__ import annotations

import isotp
import pytest

from ecu.diag.errors import DiagError
from ecu.diag.transport import PADDING_BYTE, IsoTpChannel, IsoTpConfig, stmin_ns

REQ, RESP = 0x7E0, 0x7E8
MS = 1_000_000


class Peer:
    """can-isotp's protocol logic as the tester, driven by hand (no threads, no bus)."""

    def __init__(self, **params):
        self.inbox: list[isotp.CanMessage] = []
        self.sent: list[bytes] = []
        p = {"tx_padding": PADDING_BYTE, "tx_data_min_length": 8, "blocking_send": False}
        p.update(params)
        self.tl = isotp.TransportLayerLogic(
            rxfn=lambda timeout: self.inbox.pop(0) if self.inbox else None,
            txfn=lambda msg: self.sent.append(bytes(msg.data)),
            address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=REQ, rxid=RESP),
            params=p)

    def process(self):
        self.tl.process()
        out, self.sent = self.sent, []
        return out


def exchange(ecu: IsoTpChannel, peer: Peer, t_ns: int, steps: int = 2000, step_ns: int = 2 * MS) -> int:
    """Run both sides until both are idle; returns the time reached."""
    for _ in range(steps):
        for data in peer.process():
            ecu.on_frame(t_ns, data)
        for data in ecu.poll(t_ns):
            assert len(data) == 8
            peer.inbox.append(isotp.CanMessage(arbitration_id=RESP, data=data))
        if not ecu.tx_busy and not ecu.rx_busy and not peer.tl.transmitting() and not peer.inbox \
                and not peer.tl.is_rx_active():
            return t_ns
        t_ns += step_ns
    raise AssertionError("exchange did not finish")


@pytest.mark.parametrize("n", [1, 7, 8, 20, 62, 300])
def test_receives_requests_of_any_length_from_can_isotp(n):
    ecu, peer = IsoTpChannel(IsoTpConfig(block_size=4, stmin_ms=0, rx_buffer_bytes=1024)), Peer()
    payload = bytes(range(256)) * 2
    peer.tl.send(payload[:n])
    exchange(ecu, peer, 0)
    assert ecu.pop() == payload[:n]
    assert ecu.pop() is None and ecu.errors == 0


@pytest.mark.parametrize("n", [1, 7, 8, 38, 300])
@pytest.mark.parametrize("bs,stmin", [(0, 0), (2, 0), (8, 3)])
def test_sends_responses_that_can_isotp_reassembles_with_its_flow_control(n, bs, stmin):
    ecu, peer = IsoTpChannel(IsoTpConfig(tx_gap_ns=0)), Peer(blocksize=bs, stmin=stmin)
    payload = bytes((7 * k) & 0xFF for k in range(n))
    assert ecu.send(payload)
    exchange(ecu, peer, 0)
    assert peer.tl.recv() == payload
    assert ecu.errors == 0


def test_consecutive_frames_respect_the_receivers_stmin_and_block_size():
    ecu = IsoTpChannel(IsoTpConfig(max_frames_per_poll=64, tx_gap_ns=0))
    ecu.send(bytes(50))  # FF + 7 CFs
    assert ecu.poll(0)[0][0] >> 4 == 1
    ecu.on_frame(0, bytes([0x30, 3, 5]) + bytes(5))  # CTS, block of 3, 5 ms apart
    sent_at = []
    for t in range(0, 60 * MS, MS):
        for f in ecu.poll(t):
            sent_at.append(t)
        if len(sent_at) == 3:
            assert ecu.poll(t + 100 * MS) == []  # waits for the next FC
            ecu.on_frame(t, bytes([0x30, 0, 0]) + bytes(5))
    assert len(sent_at) == 7
    assert all(b - a >= 5 * MS for a, b in zip(sent_at[:3], sent_at[1:3]))


def test_own_gap_paces_consecutive_frames_when_the_receiver_allows_less():
    ecu, peer = IsoTpChannel(IsoTpConfig(tx_gap_ns=10 * MS)), Peer(blocksize=0, stmin=0)
    ecu.send(bytes(range(60)))
    times = []
    t = 0
    while ecu.tx_busy or peer.inbox:
        for data in peer.process():
            ecu.on_frame(t, data)
        for data in ecu.poll(t):
            times.append(t)
            peer.inbox.append(isotp.CanMessage(arbitration_id=RESP, data=data))
        t += MS
    peer.process()
    assert peer.tl.recv() == bytes(range(60))
    cf_times = times[1:]
    assert len(cf_times) == 8 and all(b - a >= 10 * MS for a, b in zip(cf_times, cf_times[1:]))


def test_missing_flow_control_aborts_after_n_bs():
    ecu = IsoTpChannel(IsoTpConfig(n_bs_ns=100 * MS))
    ecu.send(bytes(20))
    ecu.poll(0)
    assert ecu.poll(100 * MS) == [] and ecu.tx_busy
    ecu.poll(100 * MS + 1)
    assert not ecu.tx_busy and ecu.errors == 1


def test_flow_control_wait_restarts_n_bs_and_overflow_aborts():
    ecu = IsoTpChannel(IsoTpConfig(n_bs_ns=100 * MS))
    ecu.send(bytes(20))
    ecu.poll(0)
    ecu.on_frame(90 * MS, bytes([0x31, 0, 0]) + bytes(5))  # WAIT
    ecu.poll(150 * MS)
    assert ecu.tx_busy
    ecu.on_frame(160 * MS, bytes([0x32, 0, 0]) + bytes(5))  # OVERFLOW
    assert not ecu.tx_busy and ecu.errors == 1


def test_missing_consecutive_frame_aborts_after_n_cr():
    ecu = IsoTpChannel(IsoTpConfig(n_cr_ns=50 * MS))
    ecu.on_frame(0, bytes([0x10, 20]) + bytes(6))
    assert ecu.poll(0)[0][:3] == bytes([0x30, 8, 10])  # FC CTS, block 8, STmin 10 ms
    ecu.on_frame(10 * MS, bytes([0x21]) + bytes(7))
    ecu.poll(60 * MS + 1)
    assert not ecu.rx_busy and ecu.errors == 1
    ecu.on_frame(70 * MS, bytes([0x22]) + bytes(7))  # a late CF of the dropped message
    assert ecu.pop() is None and ecu.errors == 2


def test_wrong_sequence_number_drops_the_message():
    ecu = IsoTpChannel()
    ecu.on_frame(0, bytes([0x10, 20]) + bytes(6))
    ecu.on_frame(1, bytes([0x22]) + bytes(7))
    assert not ecu.rx_busy and ecu.errors == 1 and ecu.pop() is None


def test_too_long_first_frame_gets_overflow():
    ecu = IsoTpChannel(IsoTpConfig(rx_buffer_bytes=64))
    ecu.on_frame(0, bytes([0x10, 65]) + bytes(6))
    assert ecu.poll(0) == [bytes([0x32, 0, 0]) + bytes([PADDING_BYTE]) * 5]
    assert not ecu.rx_busy


@pytest.mark.parametrize("data", [b"", bytes([0x02, 0x10]), bytes([0x00] * 8), bytes([0x08] + [0] * 7),
                                  bytes([0x10, 0x05] + [0] * 6), bytes([0x21] + [0] * 7),
                                  bytes([0x30, 0, 0] + [0] * 5), bytes([0x40] + [0] * 7)])
def test_malformed_frames_are_counted_not_raised(data):
    ecu = IsoTpChannel()
    ecu.on_frame(0, data)
    assert ecu.pop() is None and ecu.errors == 1 and ecu.poll(0) == []


def test_stmin_table():
    assert stmin_ns(0) == 0 and stmin_ns(0x7F) == 127 * MS
    assert stmin_ns(0xF1) == 100_000 and stmin_ns(0xF9) == 900_000 and stmin_ns(0x80) == 127 * MS


def test_config_errors_name_the_field():
    with pytest.raises(DiagError, match="block_size"):
        IsoTpConfig(block_size=256)
    with pytest.raises(DiagError, match="n_cr_ns"):
        IsoTpConfig(n_cr_ns=0)
