"""The diagnostic port's quiet-step shortcut (EcuDiagnostics.feed_keyed) against the direct
computation: the monitors run and every result reported, every step."""

from __future__ import annotations

import random

from ecu.diag.calibration import Calibration
from ecu.diag.diagnostics import build_diagnostics
from ecu.diag.dtc import MonitorResult, Snapshot
from ecu.diag.monitors import AppObservation, FaultMonitors, observation_key

CYCLE_NS = 2_000_000
KINDS = ("unknown_id", "wrong_length", "crc", "counter", "timeout", "out_of_range", "own_id")


def _port():
    return build_diagnostics(Calibration.from_physical((0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8), 6.0))


class _Direct:
    """The fault memory fed as before the shortcut: monitors and every report, each step."""

    def __init__(self):
        self.diag = _port()
        self.monitors = FaultMonitors()
        self.first = True

    def feed(self, t_ns, obs, live):
        dtcs = self.diag.server.dtcs
        for kind, result in self.monitors.results(obs):
            dtcs.report(t_ns, kind, result, live)
        if self.first:
            dtcs.report(t_ns, "calibration",
                        MonitorResult.FAILED if self.diag.server.calibration_fault else MonitorResult.PASSED, live)
            self.first = False


def _state(diag):
    d = diag.server.dtcs
    return ([(r.status, r.occurrences, r.snapshot) for r in d.records], list(d._debounce), list(d._failed_since_ns),
            list(d._failed_this_cycle), list(d._tested_this_cycle))


def _observations(rng: random.Random, n: int):
    """Long quiet stretches (the shortcut's case) broken by every kind of change: deadlines,
    first frames, counts going up, the failsafe on for longer than its confirmation time."""
    faults = {k: 0 for k in KINDS}
    timed_out, seen, failsafe = [False] * 3, [False] * 3, None
    for _ in range(n):
        if rng.random() < 0.02:
            which = rng.randrange(6)
            if which == 0:
                k = rng.randrange(3)
                timed_out[k] = not timed_out[k]
            elif which == 1:
                seen[rng.randrange(3)] = True
            elif which == 2:
                faults[rng.choice(KINDS)] += rng.randint(1, 3)
            elif which == 3:
                failsafe = rng.random() < 0.5
            elif which == 4:  # bursts of counted faults over consecutive steps (debounce up)
                for _ in range(rng.randint(1, 5)):
                    faults["crc"] += 1
                    yield AppObservation(dict(faults), tuple(timed_out), tuple(seen), failsafe)
            else:  # the faults go away: deadlines met, failsafe off
                timed_out, failsafe = [False] * 3, False if failsafe is not None else None
        yield AppObservation(dict(faults), tuple(timed_out), tuple(seen), failsafe)


def test_feed_keyed_equals_the_direct_computation_on_changing_inputs():
    for seed in range(6):
        rng = random.Random(seed)
        port, ref = _port(), _Direct()
        live = lambda: Snapshot(123, 2, 400, 500)  # noqa: E731
        skipped = 0
        for i, obs in enumerate(_observations(rng, 3000)):
            t_ns = i * CYCLE_NS
            made = []
            port.feed_keyed(t_ns, observation_key(obs), lambda o=obs: made.append(o) or o, live)
            skipped += not made
            ref.feed(t_ns, obs, live)
            assert _state(port) == _state(ref.diag), (seed, i)
            assert port.monitors._last == ref.monitors._last
        assert skipped > 500  # the shortcut was taken (most steps are quiet)


def test_a_quiet_failsafe_confirms_on_time():
    """A failed test is never a quiet step: its confirmation time still runs."""
    port, ref = _port(), _Direct()
    obs = AppObservation({k: 0 for k in KINDS}, (False,) * 3, (True,) * 3, True)
    live = lambda: Snapshot(0, 0, 0, 0)  # noqa: E731
    for i in range(200):
        port.feed_keyed(i * CYCLE_NS, observation_key(obs), lambda: obs, live)
        ref.feed(i * CYCLE_NS, obs, live)
        assert _state(port) == _state(ref.diag)
    assert port.server.dtcs.records[7].status & 0x08  # failsafe confirmed after 200 ms


def test_clear_reset_and_memory_changes_void_the_quiet_step():
    port = _port()
    obs = AppObservation({k: 0 for k in KINDS}, (False,) * 3, (True,) * 3, False)
    live = lambda: Snapshot(0, 0, 0, 0)  # noqa: E731
    for i in range(40):  # the counted kinds pass after 24 steps
        port.feed_keyed(i * CYCLE_NS, observation_key(obs), lambda: obs, live)
    assert port._quiet_key == observation_key(obs)
    dtcs = port.server.dtcs
    dtcs.clear()  # every DTC back to not completed: the next pass is no no-op
    calls = []
    port.feed_keyed(50 * CYCLE_NS, observation_key(obs), lambda: calls.append(1) or obs, live)
    assert calls and dtcs.records[0].status & 0x10 == 0  # reported: testNotCompletedSinceLastClear cleared
    port.feed_keyed(51 * CYCLE_NS, observation_key(obs), lambda: obs, live)
    port.monitors.reset()
    calls.clear()
    port.feed_keyed(52 * CYCLE_NS, observation_key(obs), lambda: calls.append(1) or obs, live)
    assert calls


def test_observation_key_reads_what_the_monitors_read():
    a = AppObservation({**{k: 0 for k in KINDS}, "crc": 2}, (True, False, False), (True, True, False), None)
    assert observation_key(a) == (True, False, False, True, True, False, None, 2, 0, 0, 0)
    # a count the monitors do not judge is not in the key
    b = a._replace(faults={**a.faults, "unknown_id": 9})
    assert observation_key(a) == observation_key(b)
