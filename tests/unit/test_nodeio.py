"""Node I/O helpers: a lost bus is detected, dropped frames counted, the bus reopened."""

from __future__ import annotations

import pytest

can = pytest.importorskip("can")

from dbc.frame import Frame  # noqa: E402
from tools.nodeio import BusLink, FrameSender, Timings  # noqa: E402


class FakeBus:
    def __init__(self, fail: bool = False) -> None:
        self.fail = fail
        self.sent: list[tuple[int, bytes]] = []
        self.closed = False

    def send(self, msg, timeout=None):
        if self.fail:
            raise OSError(32, "Broken pipe")
        self.sent.append((msg.arbitration_id, bytes(msg.data)))

    def recv(self, timeout=None):
        return None

    def shutdown(self):
        self.closed = True


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


F = [Frame(0x110, bytes(8)), Frame(0x111, bytes([1] * 8))]


def test_sender_reuses_messages_but_sends_the_right_bytes() -> None:
    bus = FakeBus()
    s = FrameSender(bus)
    s.send(F)
    s.send([Frame(0x110, bytes([7] * 8))])
    assert bus.sent == [(0x110, bytes(8)), (0x111, bytes([1] * 8)), (0x110, bytes([7] * 8))]
    assert s.sent == {0x110: 2, 0x111: 1}


def test_link_detects_loss_drops_and_reconnects() -> None:
    clock = Clock()
    bad, good = FakeBus(fail=True), FakeBus()
    reopened = []

    def reopen():
        if clock.t < 2.0:
            raise OSError("hub still down")
        reopened.append(good)
        return good

    link = BusLink(bad, reopen=reopen, dead_after=3, retry_s=1.0, clock=clock)
    for _ in range(3):
        assert not link.send(F)
    assert link.lost and [e["event"] for e in link.events] == ["bus_lost"]
    clock.t = 1.5
    assert not link.send(F)  # retry at t >= 1.0 fails, frames dropped
    assert link.lost and link.dropped == 2
    clock.t = 3.0
    assert link.send(F)
    assert not link.lost and bad.closed and reopened == [good]
    assert [e["event"] for e in link.events] == ["bus_lost", "bus_back"]
    assert link.sent == {0x110: 1, 0x111: 1}
    assert link.errors == 3 * 2 + 2  # refused + dropped


def test_timings_percentiles() -> None:
    t = Timings()
    for v in range(1, 101):
        t.add_s(v * 1e-6)
    s = t.summary()
    assert s["count"] == 100 and s["p50_us"] == 50.0 and s["p99_us"] == 99.0 and s["max_us"] == 100.0


def test_link_holds_sends_after_a_reconnect() -> None:
    clock = Clock()
    bad, good = FakeBus(fail=True), FakeBus()
    link = BusLink(bad, reopen=lambda: good, dead_after=1, retry_s=0.0, resume_grace_s=0.5, clock=clock)
    assert not link.send(F) and link.lost
    clock.t = 1.0
    assert not link.send(F)  # reconnects, then holds
    assert not link.lost and good.sent == []
    clock.t = 1.6
    assert link.send(F) and len(good.sent) == 2
