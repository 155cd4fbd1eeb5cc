"""Fault memory: one DTC per fault kind, ISO 14229-1 status bits, a confirmation rule, a snapshot.

Monitors report a test result per step (:meth:`DtcManager.report`: FAILED, PASSED, or no
report = not tested). Per DTC a counter-based debounce (as AUTOSAR Dem does) turns results
into the test outcome: FAILED adds ``step_up``, PASSED subtracts ``step_down`` (each first
jumping to 0 from the other side); the test is failed at ``fail_at`` and passed at
``-pass_at``. The status byte follows ISO 14229-1 D.2:

=====  =======================================  =========================================
bit    name                                     set / cleared here
=====  =======================================  =========================================
0      testFailed                               debounced failed / debounced passed
1      testFailedThisOperationCycle             failed in this cycle / new cycle
2      pendingDTC                               failed in this or the last cycle / a
                                                cycle completed without failure
3      confirmedDTC                             the confirmation rule / clear only
4      testNotCompletedSinceLastClear           clear / first result
5      testFailedSinceLastClear                 first failure / clear
6      testNotCompletedThisOperationCycle       new cycle / first result in the cycle
7      warningIndicatorRequested                not supported (never set)
=====  =======================================  =========================================

Confirmation rule: confirmedDTC is set when testFailed has stayed set for
``confirm_ns`` of this operation cycle (a lasting fault), or when the test fails in an
operation cycle while pendingDTC is still set from the previous one (a fault that returns
after a restart). There is no ageing: a confirmed DTC stays until cleared.

Snapshot: at the first failure since the last clear the manager stores the live values
passed with the report (vehicle speed, road level, damper currents), snapshot record 1.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Callable, NamedTuple

from ecu.diag.errors import DiagError

TEST_FAILED = 0x01
TEST_FAILED_THIS_CYCLE = 0x02
PENDING = 0x04
CONFIRMED = 0x08
NOT_COMPLETED_SINCE_CLEAR = 0x10
FAILED_SINCE_CLEAR = 0x20
NOT_COMPLETED_THIS_CYCLE = 0x40
#: status bits this ECU supports (the availability mask of ReadDTCInformation)
STATUS_AVAILABILITY_MASK = 0x7F
#: status of a DTC after a clear (and in a blank fault memory)
STATUS_AFTER_CLEAR = NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE
#: the only snapshot record number this ECU stores
SNAPSHOT_RECORD = 0x01
#: bits a passed result clears (none set, the debounce at its floor: a pass changes nothing)
_PASS_CLEARS = TEST_FAILED | NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE


class MonitorResult(enum.IntEnum):
    """One monitor's result for one step."""

    PASSED = 0
    FAILED = 1


_PASSED = MonitorResult.PASSED


class Snapshot(NamedTuple):
    """Live values at the first failure (raw DBC units: speed UQ8.8 m/s, currents mA)."""

    speed_uq8_8: int
    level: int
    i_front_ma: int
    i_rear_ma: int


@dataclass(frozen=True, kw_only=True)
class DtcSpec:
    """One DTC: its 3-byte code, what it stands for and its debounce.

    Attributes
    ----------
    code : int
        The 24-bit DTC (ISO 15031-6 style: 2 bits system, 14 bits code, 8 bits failure type).
    kind : str
        The fault kind its monitor reports under.
    text : str
        One line for the tester's output.
    step_up, step_down, fail_at, pass_at : int
        Debounce (see the module doc), 1..127 each.
    confirm_ns : int
        testFailed lasting this long [ns] confirms the DTC.
    """

    code: int
    kind: str
    text: str
    step_up: int = 1
    step_down: int = 1
    fail_at: int = 1
    pass_at: int = 1
    confirm_ns: int = 500_000_000

    def __post_init__(self) -> None:
        if not isinstance(self.code, int) or not 0 < self.code <= 0xFFFFFF:
            raise DiagError(f"code must be a 24-bit DTC, got {self.code!r}")
        for name in ("step_up", "step_down", "fail_at", "pass_at"):
            v = getattr(self, name)
            if not isinstance(v, int) or not 1 <= v <= 127:
                raise DiagError(f"{name} of DTC {self.code:06X} must be an int in [1, 127], got {v!r}")
        if not isinstance(self.confirm_ns, int) or self.confirm_ns < 0:
            raise DiagError(f"confirm_ns of DTC {self.code:06X} must be a non-negative int, got {self.confirm_ns!r}")


# Failure type bytes (ISO 15031-6 / SAE J2012): 0x87 missing message, 0x83 signal protection
# calculation incorrect, 0x82 alive/sequence counter incorrect, 0x64 signal plausibility
# failure, 0x81 invalid serial data received, 0x00 no sub type, 0x46 calibration memory failure.
#: The ECU's DTCs, one per fault kind it detects (docs/design.md#diagnostics).
DTCS: tuple[DtcSpec, ...] = (
    DtcSpec(code=0xC11087, kind="timeout_axle", text="PLANT_AccelAxle missing (deadline)"),
    DtcSpec(code=0xC11187, kind="timeout_body", text="PLANT_AccelBody missing (deadline)"),
    DtcSpec(code=0xC12087, kind="timeout_speed", text="PLANT_VehicleSpeed missing (deadline)"),
    # a bad CRC or counter counts up 8, a good frame down 1: 3 bad frames close together fail
    DtcSpec(code=0xC40083, kind="crc", text="E2E CRC wrong on a received frame",
            step_up=8, step_down=1, fail_at=24, pass_at=24),
    DtcSpec(code=0xC40082, kind="counter", text="E2E counter repeated or out of sequence",
            step_up=8, step_down=1, fail_at=24, pass_at=24),
    DtcSpec(code=0xC40064, kind="implausible", text="received signal outside its plausible range",
            step_up=8, step_down=1, fail_at=24, pass_at=24),
    DtcSpec(code=0xC40081, kind="masquerade", text="frame of an ECU ID sent by another node (masquerade)"),
    DtcSpec(code=0x500100, kind="failsafe", text="damper failsafe active", confirm_ns=200_000_000),
    DtcSpec(code=0x500246, kind="calibration", text="calibration checksum wrong (defaults in use)",
            confirm_ns=0),
)
#: fault kinds with a DTC (the keys :meth:`DtcManager.report` accepts)
DTC_KINDS: tuple[str, ...] = tuple(s.kind for s in DTCS)


@dataclass
class DtcRecord:
    """The stored state of one DTC (what the NVM image keeps)."""

    status: int = STATUS_AFTER_CLEAR
    occurrences: int = 0  #: failures since the last clear (saturating 255)
    snapshot: Snapshot | None = None


class DtcManager:
    """The fault memory of :data:`DTCS` (or ``specs``), pure.

    Parameters
    ----------
    specs : tuple of DtcSpec, optional
    records : list of DtcRecord, optional
        Stored state from the NVM image (one per spec); default a blank memory.
    """

    def __init__(self, specs: tuple[DtcSpec, ...] = DTCS, records: list[DtcRecord] | None = None) -> None:
        self.specs = specs
        self._by_kind = {s.kind: k for k, s in enumerate(specs)}
        self._by_code = {s.code: k for k, s in enumerate(specs)}
        if records is None:
            records = [DtcRecord() for _ in specs]
        if len(records) != len(specs):
            raise DiagError(f"records must hold {len(specs)} DTCs, got {len(records)}")
        self.records = records
        self.changed = False  #: set when stored state changed (the node saves the image)
        #: bumped by every call that may change any state of the memory (a report that is not
        #: a no-op, a clear, a new operation cycle): equal versions, equal state
        self.version = 0
        self._debounce = [0] * len(specs)
        self._failed_since_ns: list[int | None] = [None] * len(specs)
        self._failed_this_cycle = [False] * len(specs)
        self._tested_this_cycle = [False] * len(specs)
        self.start_operation_cycle()

    def index(self, code: int) -> int | None:
        """Position of DTC ``code`` in :attr:`specs` (None: not one of ours)."""
        return self._by_code.get(code)

    def start_operation_cycle(self) -> None:
        """A new operation cycle (power-on, ECU reset)."""
        self.version += 1
        for k, r in enumerate(self.records):
            st = r.status
            if self._tested_this_cycle[k] and not self._failed_this_cycle[k]:
                st &= ~PENDING  # the last cycle completed without failure
            st = (st & ~TEST_FAILED_THIS_CYCLE) | NOT_COMPLETED_THIS_CYCLE
            self._set(k, st)
            self._debounce[k] = 0
            self._failed_since_ns[k] = None
            self._failed_this_cycle[k] = False
            self._tested_this_cycle[k] = False
        self._cycle_pending = [bool(r.status & PENDING) for r in self.records]

    def _set(self, k: int, status: int) -> None:
        r = self.records[k]
        if r.status != status:
            r.status = status
            self.changed = True

    def report(self, t_ns: int, kind: str, result: MonitorResult, live: "Snapshot | Callable[[], Snapshot]") -> bool:
        """One monitor result at ``t_ns`` [ns]; False if it was a no-op (a pass of a DTC
        passed already: no state read or written depends on ``t_ns``), True otherwise.

        ``live`` (a :class:`Snapshot`, or a callable giving one, called only when needed) is
        stored as the snapshot on the first failure since the last clear.
        """
        k = self._by_kind.get(kind)
        if k is None:
            raise DiagError(f"kind must be one of {DTC_KINDS}, got {kind!r}")
        spec = self.specs[k]
        r = self.records[k]
        st = r.status
        if result is _PASSED and self._debounce[k] == -spec.pass_at and not st & _PASS_CLEARS:
            return False  # passed again: nothing changes (the common case, kept cheap)
        self.version += 1
        self._tested_this_cycle[k] = True
        if result is MonitorResult.FAILED:
            # jump up: a failure after passes starts from 0, not from the negative count
            d = self._debounce[k] = min(spec.fail_at, max(0, self._debounce[k]) + spec.step_up)
            if d >= spec.fail_at:
                if not st & TEST_FAILED:  # a new failure
                    if not st & FAILED_SINCE_CLEAR and r.snapshot is None:
                        r.snapshot = live() if callable(live) else live
                    r.occurrences = min(255, r.occurrences + 1)
                    self._failed_since_ns[k] = t_ns
                    self.changed = True
                if not self._failed_this_cycle[k]:
                    self._failed_this_cycle[k] = True
                    if self._cycle_pending[k]:  # failed again in the cycle after a pending one
                        st |= CONFIRMED
                if self._failed_since_ns[k] is None:  # still failed from the last cycle
                    self._failed_since_ns[k] = t_ns
                st |= TEST_FAILED | TEST_FAILED_THIS_CYCLE | PENDING | FAILED_SINCE_CLEAR
                st &= ~(NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
                if t_ns - self._failed_since_ns[k] >= spec.confirm_ns:
                    st |= CONFIRMED
        else:
            # jump down: a pass after failures starts from 0
            d = self._debounce[k] = max(-spec.pass_at, min(0, self._debounce[k]) - spec.step_down)
            if d <= -spec.pass_at or not st & TEST_FAILED:
                st &= ~(TEST_FAILED | NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
                self._failed_since_ns[k] = None
        self._set(k, st)
        return True

    def clear(self, index: int | None = None) -> None:
        """ClearDiagnosticInformation: one DTC (``index``) or all."""
        self.version += 1
        for k in (range(len(self.records)) if index is None else (index,)):
            self.records[k] = DtcRecord()
            self._debounce[k] = 0
            self._failed_since_ns[k] = None
            self._failed_this_cycle[k] = False
            self._tested_this_cycle[k] = False
            self._cycle_pending[k] = False
        self.changed = True

    def matching(self, mask: int) -> list[tuple[int, int]]:
        """(code, status) of the DTCs whose status has a bit of ``mask``, in code order of :attr:`specs`."""
        m = mask & STATUS_AVAILABILITY_MASK
        return [(s.code, r.status) for s, r in zip(self.specs, self.records) if r.status & m]

    @classmethod
    def memory_bytes(cls, n_dtcs: int = len(DTCS)) -> dict[str, int]:
        """RAM/ROM of the fault memory in a C port.

        RAM per DTC: status, occurrences, a snapshot (uint16 speed, uint8 level, 2 x uint16
        currents, a valid flag), debounce int8, cycle flags (3 x uint8) and an int64 failure
        time = 1 + 1 + 8 + 1 + 3 + 8 = 22 bytes. ROM per DTC: code (3), debounce settings
        (4 x uint8), confirm time (uint32) = 11 bytes (texts stay in the tester).
        """
        return {"ram": 22 * n_dtcs, "rom": 11 * n_dtcs}
