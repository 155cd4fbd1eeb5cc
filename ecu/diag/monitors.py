"""Monitors: the ECU app's fault state of one step -> one test result per DTC kind.

The app already detects every fault (counts by kind, receiver deadlines, the failsafe);
a monitor only says, per step, whether the test behind a DTC failed, passed or did not
run:

- ``timeout_axle/body/speed``: FAILED while the message's deadline is exceeded; PASSED
  once the message is received in time; not tested before its first frame;
- ``crc``, ``counter``, ``implausible``, ``masquerade``: FAILED in a step whose app count
  (:data:`COUNTED_KINDS`: ``crc``, ``counter``, ``out_of_range``, ``own_id``) went up, PASSED
  in a step with no new fault while some input arrives in time. ``own_id`` counts frames with
  an ID only the ECU sends: no bus echoes a node's own frames, so another node sent them;
- ``failsafe``: FAILED while the controller's failsafe is active, PASSED otherwise (once
  the controller ran);
- ``calibration`` is the server's own (the stored calibration's checksum, at power-on).
"""

from __future__ import annotations

from typing import Mapping, NamedTuple

from ecu.diag.dtc import MonitorResult

_TIMEOUT_KINDS = ("timeout_axle", "timeout_body", "timeout_speed")
#: DTC kind -> the app's count it judges (``ecu.app.FAULT_KINDS``)
COUNTED_KINDS = (("crc", "crc"), ("counter", "counter"), ("implausible", "out_of_range"), ("masquerade", "own_id"))


class AppObservation(NamedTuple):
    """What the app knows after a step.

    Attributes
    ----------
    faults : Mapping[str, int]
        The app's fault counts by kind (``ecu.app.FAULT_KINDS``: every count of
        :data:`COUNTED_KINDS`).
    timed_out : tuple of 3 bool
        Deadline exceeded: axle, body, speed message.
    seen : tuple of 3 bool
        The message was ever received (its test has run).
    failsafe : bool or None
        The controller's failsafe is active (None: the controller has not run yet).
    """

    faults: Mapping[str, int]
    timed_out: tuple[bool, bool, bool]
    seen: tuple[bool, bool, bool]
    failsafe: bool | None


def observation_key(obs: AppObservation) -> tuple:
    """Everything of ``obs`` that :meth:`FaultMonitors.results` reads, as one flat tuple:
    the three deadlines, the three seen flags, the failsafe and the counts of
    :data:`COUNTED_KINDS` (in that order). Two observations with the same key give the same
    results from the same monitor state (the app builds this key itself every step,
    :meth:`ecu.app.EcuApp.diag_key`, so a quiet step costs no observation object)."""
    f = obs.faults
    return (*obs.timed_out, *obs.seen, obs.failsafe, *(f[c] for _, c in COUNTED_KINDS))


class FaultMonitors:
    """Turns successive :class:`AppObservation` into test results (keeps the last counts).

    Attributes
    ----------
    resets : int
        :meth:`reset` calls (a cache of results keyed on the observation, as
        :meth:`ecu.diag.diagnostics.EcuDiagnostics.feed_keyed` keeps, is void after one).
    """

    def __init__(self) -> None:
        self._last: dict[str, int] = {}
        self.resets = 0

    def reset(self) -> None:
        self._last = {}
        self.resets += 1

    def results(self, obs: AppObservation) -> list[tuple[str, MonitorResult]]:
        out: list[tuple[str, MonitorResult]] = []
        any_fresh = False
        failed, passed = MonitorResult.FAILED, MonitorResult.PASSED
        for kind, timed_out, seen in zip(_TIMEOUT_KINDS, obs.timed_out, obs.seen):
            if timed_out:
                out.append((kind, failed))
            elif seen:
                any_fresh = True
                out.append((kind, passed))
        faults = obs.faults
        last = self._last
        for kind, count_kind in COUNTED_KINDS:
            n = faults[count_kind]
            prev = last.get(count_kind, 0)
            if n > prev:
                out.append((kind, failed))
            elif any_fresh:
                out.append((kind, passed))
            if n != prev:
                last[count_kind] = n
        if obs.failsafe is not None:
            out.append(("failsafe", failed if obs.failsafe else passed))
        return out
