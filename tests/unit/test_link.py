"""The node runtime's link: a lost bus is detected, dropped frames counted, the bus reopened,
every survived fault counted and logged."""

from __future__ import annotations

import logging

import can
import pytest

from dbc.frame import Frame
from dbc.link.link import BusLink
from dbc.link.lograte import RateLimitedLog
from dbc.link.sender import FrameSender
from dbc.link.stop import StopFlag
from dbc.link.timings import Timings


class FakeBus:
    def __init__(self, fail: bool = False, recv_exc: Exception | None = None) -> None:
        self.fail = fail
        self.recv_exc = recv_exc
        self.sent: list[tuple[int, bytes]] = []
        self.closed = False

    def send(self, msg, timeout=None):
        if self.fail:
            raise OSError(32, "Broken pipe")
        self.sent.append((msg.arbitration_id, bytes(msg.data)))

    def recv(self, timeout=None):
        if self.recv_exc is not None:
            raise self.recv_exc
        return None

    def shutdown(self):
        self.closed = True


class BatchBus(FakeBus):
    """A bus with ``send_many``, as dbc.link.bus.SocketcandRawBus has."""

    def __init__(self) -> None:
        super().__init__()
        self.writes: list[list[tuple[int, bytes]]] = []

    def send_many(self, msgs):
        self.writes.append([(m.arbitration_id, bytes(m.data)) for m in msgs])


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


def test_sender_batches_a_call_into_one_write_and_keeps_repeated_ids_apart() -> None:
    bus = BatchBus()
    s = FrameSender(bus)
    s.send([*F, Frame(0x110, bytes([9] * 8))])
    s.send([Frame(0x110, bytes([3] * 2))])
    assert bus.writes == [[(0x110, bytes(8)), (0x111, bytes([1] * 8)), (0x110, bytes([9] * 8))],
                          [(0x110, bytes([3] * 2))]]
    assert s.sent == {0x110: 3, 0x111: 1} and bus.sent == []


def test_sender_counts_and_logs_a_refused_send(caplog: pytest.LogCaptureFixture) -> None:
    s = FrameSender(FakeBus(fail=True))
    with caplog.at_level(logging.WARNING, logger="dbc.link.sender"):
        assert not s.send(F)
        assert not s.send(F)
    assert s.errors == 4 and s.sent == {} and "Broken pipe" in s.last_error
    # a dead bus fails every cycle: one line, the rest counted
    assert len([r for r in caplog.records if "send refused" in r.getMessage()]) == 1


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
    assert link.lost and link.dropped == 2 and link.faults == {"reopen": 1}
    clock.t = 3.0
    assert link.send(F)
    assert not link.lost and bad.closed and reopened == [good]
    assert [e["event"] for e in link.events] == ["bus_lost", "bus_back"]
    assert link.sent == {0x110: 1, 0x111: 1}
    assert link.errors == 3 * 2 + 2  # refused + dropped


def test_a_closed_connection_is_lost_after_dead_after_receives_and_reopened() -> None:
    clock = Clock()
    closed, good = FakeBus(recv_exc=ConnectionResetError("closed")), FakeBus()
    link = BusLink(closed, reopen=lambda: good, dead_after=3, retry_s=1.0, clock=clock)
    for _ in range(3):
        assert link.recv(0.0) is None
    assert link.lost and link.recv_errors == 3 and link.faults == {"recv": 3}
    assert link.events[0]["detail"] == "ConnectionResetError: closed"
    clock.t = 1.0
    assert link.recv(0.0) is None
    assert not link.lost and link.bus is good and closed.closed


def test_a_good_send_between_receive_errors_restarts_the_count() -> None:
    bus = FakeBus(recv_exc=can.CanOperationError("glitch"))
    link = BusLink(bus, dead_after=3, clock=Clock())
    for _ in range(2):
        link.recv(0.0)
    assert link.send(F)
    for _ in range(2):
        link.recv(0.0)
    assert not link.lost and link.recv_errors == 4 and link.faults == {"recv": 4}


def test_a_failing_shutdown_is_counted_not_raised() -> None:
    class BadClose(FakeBus):
        def shutdown(self):
            raise OSError("already gone")

    link = BusLink(BadClose())
    link.shutdown()
    assert link.faults == {"shutdown": 1}


def test_timings_percentiles() -> None:
    t = Timings()
    for v in range(1, 101):
        t.add_s(v * 1e-6)
    s = t.summary()
    assert s["count"] == 100 and s["p50_us"] == 50.0 and s["p99_us"] == 99.0 and s["max_us"] == 100.0


def test_timings_stay_bounded_and_close_beyond_the_exact_values() -> None:
    from dbc.link import timings

    t = Timings()
    n = 200_000  # > timings.EXACT_VALUES, whole periods of 1000
    for k in range(n):
        t.add_s((100.0 + (k % 1000)) * 1e-6)  # 100..1099 us, evenly
    s = t.summary()
    assert n > timings.EXACT_VALUES and t.values == [] and len(t._bins) < 2000  # the histogram, not the values
    assert s["count"] == n and s["max_us"] == 1099.0
    assert s["mean_us"] == 599.5
    assert abs(s["p50_us"] - 599.0) <= 599.0 * timings.BIN_REL
    assert abs(s["p99_us"] - 1089.0) <= 1089.0 * timings.BIN_REL
    assert abs(t.total_s() - n * 599.5e-6) < 1e-6


def test_timings_folded_in_many_at_a_time_are_those_added_one_by_one() -> None:
    """add_many_s (a loop's durations folded in once per many cycles) leaves the state add_s
    of each in turn leaves: below the exact values, across the switch to the histogram
    (a fold that crosses it) and beyond it."""
    import random

    from dbc.link import timings

    rng = random.Random(7)
    durations = [rng.uniform(1e-6, 2e-3) for _ in range(timings.EXACT_VALUES + 5_000)]
    one, many = Timings(), Timings()
    for d in durations:
        one.add_s(d)
        if len(one.values) == 1_000:  # before the switch: both hold the same values
            many.add_many_s(durations[:1_000])
            assert many.values == one.values and many.summary() == one.summary()
    many.add_many_s([])
    for i in range(1_000, len(durations), 1024):  # one fold crosses EXACT_VALUES
        many.add_many_s(durations[i:i + 1024])
    assert many._bins is not None and many._bins == one._bins and many.values == one.values == []
    assert many.summary() == one.summary() and many.total_s() == one.total_s()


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


def test_rate_limited_log_reports_what_it_left_out(caplog: pytest.LogCaptureFixture) -> None:
    clock = Clock()
    rl = RateLimitedLog(logging.getLogger("test.lograte"), interval_s=5.0, clock=clock)
    with caplog.at_level(logging.WARNING, logger="test.lograte"):
        assert rl.warning("a", "fault %s", 1)
        assert not rl.warning("a", "fault %s", 2)
        assert rl.warning("b", "other")  # keys are limited apart
        assert not rl.warning("a", "fault %s", 3)
        clock.t = 5.0
        assert rl.warning("a", "fault %s", 4)
    assert [r.getMessage() for r in caplog.records] == [
        "fault 1", "other", "fault 4 (2 more since the last such line)"]


def test_stop_flag_set_and_exit_code() -> None:
    stop = StopFlag()
    assert not stop and stop.exit_code == 0 and stop.name is None
    stop.set()
    assert stop and stop.name == "SIGTERM" and stop.exit_code == 128 + 15


def _hub_args(port: int):
    import argparse

    from dbc.link.options import add_bus_arguments

    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return parser.parse_args(["--hub", f"127.0.0.1:{port}"])


def test_a_reconnect_gives_up_quickly_the_first_open_waits_for_a_starting_hub(monkeypatch) -> None:
    """The link's reopen must not block its node loop for seconds (it retries every second
    anyway); the first open may wait for a hub that is still starting."""
    from dbc.link import bus as link_bus
    from dbc.link.errors import BusOpenError
    from dbc.link.options import HUB_CONNECT_TIMEOUT_S, RECONNECT_TIMEOUT_S, open_bus, reopener

    tried = []

    def refused(host, port, timeout_s):
        tried.append(timeout_s)
        raise link_bus.NoServerError(f"no socketcand server at {host}:{port}", "Connection refused")

    monkeypatch.setattr(link_bus, "_connect", refused)
    args = _hub_args(9)
    with pytest.raises(BusOpenError, match="no SIL hub at 127.0.0.1:9"):
        reopener(args)()
    with pytest.raises(BusOpenError):
        open_bus(args)
    # each connect gets what is left of its budget (a hair under it)
    assert tried == pytest.approx([RECONNECT_TIMEOUT_S, HUB_CONNECT_TIMEOUT_S], abs=0.05)
    assert RECONNECT_TIMEOUT_S < 1.0


def test_a_link_with_a_dead_hub_stays_lost_and_counts_each_failed_reopen() -> None:
    """A real closed port: every reopen fails at once (connection refused), the link counts it."""
    import socket

    from dbc.link.options import reopener

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t = [0.0]
    link = BusLink(FakeBus(recv_exc=ConnectionResetError("closed")), reopen=reopener(_hub_args(port)),
                   dead_after=1, retry_s=1.0, clock=lambda: t[0])
    link.recv(0.0)
    assert link.lost
    for k in range(3):
        t[0] += 1.0
        assert link.recv(0.0) is None
    assert link.lost and link.faults["reopen"] == 3 and "no SIL hub" in link.last_error
