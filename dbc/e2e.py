"""AUTOSAR E2E profile 11 protection for the matrix, and a pure receiver state machine.

Sender side: :func:`protect` writes the alive counter into the low nibble of byte 1 and the
CRC-8 SAE J1850 (polynomial 0x1D) into byte 0, computed by ``autosar-e2e``
(``e2e.p11.e2e_p11_protect``) with data ID mode BOTH: the CRC runs over the data ID's low byte,
its high byte, then payload bytes 1..n-1 (equivalently CRC-8/0x1D with start 0x00 and no final
XOR, which ``tests/unit/test_e2e.py`` holds against an independent ``crccheck`` model). The
data ID of a message is its CAN ID (:data:`DATA_IDS`), so a payload copied onto another ID
fails the check (masquerade). The hot path computes that CRC with a precomputed 256-entry
table (:func:`crc8`): a call into the library (its argument parsing, a writable copy of
the payload) costs more than the table loop over at most 9 bytes in Python. The library
stays the reference: ``tests/unit/test_e2e_table.py`` holds the table's protect and check
byte for byte against ``e2e_p11_protect`` / ``e2e_p11_check`` on random payloads of every
data ID, lengths 2..8 and every counter (15 included), and payloads shorter than 2 bytes
still go to the library.

Receiver side: :class:`E2EReceiver` is one object per received message. It follows the
AUTOSAR E2E profile 11 check (statuses OK, NONEWDATA, WRONGCRC (= profile ERROR), REPEATED,
OKSOMELOST, WRONGSEQUENCE, plus WRONGLENGTH, which the library reports as an input error and
this project counts as ERROR) and the E2E state machine (E2E_SMCheck: NODATA, INIT, VALID,
INVALID over a window of the last profile statuses), plus deadline monitoring. It reads no
clock: the caller passes ``t_ns``.

Profile 11 check, as specified (PRS E2E protocol, profile 11):

* the reference counter starts at 14, so a sender starting at 0 is OK from the first frame;
* ``delta = (received - reference) mod 15``; 0 -> REPEATED, 1 -> OK,
  2..max_delta_counter -> OKSOMELOST, larger -> WRONGSEQUENCE;
* a frame with a correct CRC updates the reference counter (so a jump is reported once and
  the sequence resynchronises); a wrong CRC does not. Counter 15 is invalid and the library's
  check fails it, so it is reported as WRONGCRC.

State machine (E2E_SMCheck; OKSOMELOST counts as OK, WRONGCRC/WRONGLENGTH as ERROR, the
other statuses as neither):

* NODATA: a status other than ERROR or NONEWDATA clears the window and enters INIT (that
  frame itself is not entered in the window).
* INIT: enter the status; ``errors <= max_error_init and oks >= min_ok_init`` -> VALID;
  ``errors > max_error_init`` -> INVALID; else stay.
* VALID: enter the status; unless ``errors <= max_error_valid and oks >= min_ok_valid`` ->
  INVALID.
* INVALID: enter the status; ``errors <= max_error_invalid and oks >= min_ok_invalid`` ->
  VALID.

Deadline monitoring (the project's addition; AUTOSAR leaves it to COM or the caller):

* one NONEWDATA enters the window for every cycle that passes without any frame (a frame is
  late once ``cycle_ns + cycle_ns // 2`` has passed since the previous frame or miss), as if
  the caller ran the E2E check once per cycle; :meth:`E2EReceiver.tick` does this.
* a timeout is declared when no *fresh* frame (correct CRC, new counter) has arrived for more
  than ``timeout_ns`` (default 10 cycles, as opendbc's parser does) since the last fresh frame
  or, before any, since the first call. It is counted once per event, forces VALID/INIT to
  INVALID with a cleared window (NODATA stays NODATA), and ends with the next fresh frame.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Callable, NamedTuple

try:
    import e2e.p11 as _p11
except ImportError as exc:  # e.g. a directory named "e2e" (tests/e2e with an __init__.py) shadowing it
    raise ImportError("dbc.e2e needs the autosar-e2e package (import name 'e2e'); "
                      f"'import e2e.p11' failed: {exc}") from exc

from dbc import E2E_PROTECTED, FRAME_IDS
from dbc.errors import CodecError, DbcError
from dbc.validate import require

__all__ = [
    "DATA_IDS", "COUNTER_MAX", "E2EStatus", "E2EState", "E2EResult", "E2EConfig", "E2EReceiver",
    "protect", "protected", "sealer", "check_crc", "crc8", "integrity", "next_counter", "data_id_of", "receiver_for",
]

#: message name -> E2E data ID (16 bits, mode BOTH): the CAN ID, unique on this bus (every
#: E2E-protected message: the SecOC command variant has none, :mod:`dbc.secoc`)
DATA_IDS: dict[str, int] = {n: i for n, i in FRAME_IDS.items() if n in E2E_PROTECTED}
#: largest valid alive counter of profile 11 (15 is invalid)
COUNTER_MAX = 14
_COUNTER_MOD = COUNTER_MAX + 1
_BOTH = _p11.E2E_P11_DATAID_BOTH
_check = _p11.e2e_p11_check


def _crc8_table() -> bytes:
    """CRC-8 SAE J1850 (polynomial 0x1D, MSB first) of each byte value from a zero register."""
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return bytes(table)


_CRC8 = _crc8_table()


def crc8(data_id: int, data: bytes | bytearray) -> int:
    """The profile 11 CRC (data ID mode BOTH) of ``data`` (at least 2 bytes): the CRC-8 over
    the data ID's low byte, its high byte, then payload bytes 1..n-1 (byte 0 is the CRC)."""
    t = _CRC8
    c = t[t[data_id & 0xFF] ^ (data_id >> 8 & 0xFF)]
    for b in data[1:]:
        c = t[c ^ b]
    return c


def data_id_of(name: str) -> int:
    """Data ID of message ``name`` (CodecError for an unknown message)."""
    try:
        return DATA_IDS[name]
    except KeyError:
        raise CodecError(f"no E2E data ID for message {name!r}") from None


def next_counter(counter: int) -> int:
    """The alive counter after ``counter``: 0, 1, ..., 14, 0, ..."""
    return 0 if counter >= COUNTER_MAX else counter + 1


def protect(data_id: int, buf: bytearray, counter: int) -> None:
    """Protect a payload in place: counter into byte 1 bits 0..3, CRC into byte 0.

    Byte 1's high nibble (payload bits 12..15) is kept. The CRC comes from :func:`crc8`.

    Parameters
    ----------
    data_id : int
        16-bit data ID (:data:`DATA_IDS`).
    buf : bytearray
        The payload (at least 2 bytes), e.g. ``bytearray(codec.encode_raw(values))``.
    counter : int
        Alive counter 0..14.

    Raises
    ------
    CodecError
        Counter outside 0..14 or a buffer shorter than 2 bytes: a bug in the sender.
    """
    if not 0 <= counter <= COUNTER_MAX:
        raise CodecError(f"E2E counter must be 0..{COUNTER_MAX}, got {counter}")
    if len(buf) < 2:
        raise CodecError(f"E2E profile 11 needs at least 2 bytes, got {len(buf)}")
    buf[1] = (buf[1] & 0xF0) | counter
    buf[0] = crc8(data_id, buf)


def protected(data_id: int, data: bytes, counter: int) -> bytes:
    """Like :func:`protect` for immutable payloads: returns the protected copy."""
    buf = bytearray(data)
    protect(data_id, buf, counter)
    return bytes(buf)


def sealer(data_id: int) -> Callable[[bytes], bytes]:
    """The CRC half of :func:`protected` for one message, as a function of the payload alone.

    ``seal(payload)`` returns ``payload`` with byte 0 replaced by its profile 11 CRC
    (:func:`crc8`), the alive counter already in byte 1 (the sender encodes it with the
    other fields, 0..14). The data ID's two bytes, the start of every CRC of the message, are
    run through the CRC table once, here: a sender of one message per cycle (the ECU's
    command) pays for the payload's bytes only.
    """
    t = _CRC8
    start = t[t[data_id & 0xFF] ^ (data_id >> 8 & 0xFF)]

    def seal(payload: bytes) -> bytes:
        tail = payload[1:]
        c = start
        for b in tail:
            c = t[c ^ b]
        return bytes((c,)) + tail

    return seal


def check_crc(data_id: int, data: bytes | bytearray) -> bool:
    """True if byte 0 is the profile 11 CRC of ``data`` for ``data_id`` and the counter is 0..14."""
    if len(data) < 2:
        return False
    return data[1] & 0x0F != 0x0F and crc8(data_id, data) == data[0]


def integrity(data_id: int, length: int, data: bytes | bytearray) -> "E2EStatus":
    """What a payload's own bytes say, before any counter state: OK, WRONGLENGTH or WRONGCRC.

    WRONGLENGTH unless ``len(data) == length`` (the DLC); WRONGCRC unless :func:`check_crc`
    holds (which also fails the invalid counter 15). This is the one CRC computation per
    received frame: a front end that needs the result early (the lockstep trigger) passes
    it on to :meth:`E2EReceiver.check_verified`.
    """
    if len(data) != length:
        return _WRONGLENGTH
    if length < 2:  # no CRC byte and counter: the library's answer (not reached for the matrix)
        ok = _check(data if isinstance(data, bytearray) else bytearray(data), data_id, data_id_mode=_BOTH)
    elif data[1] & 0x0F == 0x0F:  # the invalid counter 15
        ok = False
    else:  # crc8, inlined (once per received frame)
        t = _CRC8
        c = t[t[data_id & 0xFF] ^ (data_id >> 8 & 0xFF)]
        for b in data[1:]:
            c = t[c ^ b]
        ok = c == data[0]
    return _OK if ok else _WRONGCRC


class E2EStatus(enum.IntEnum):
    """Per-frame (or per-cycle) status; values are AUTOSAR's E2E_P11CheckStatusType codes."""

    OK = 0x00
    NONEWDATA = 0x01
    WRONGCRC = 0x07  # E2E_P11STATUS_ERROR
    REPEATED = 0x08
    OKSOMELOST = 0x20
    WRONGSEQUENCE = 0x40
    WRONGLENGTH = 0x80  # project extension: DLC differs from the matrix; counted as ERROR


class E2EState(enum.IntEnum):
    """E2E state machine states; values are AUTOSAR's E2E_SMStateType codes."""

    VALID = 0x00
    NODATA = 0x02
    INIT = 0x03
    INVALID = 0x04


class E2EResult(NamedTuple):
    """What one :meth:`E2EReceiver.check` / :meth:`E2EReceiver.tick` saw.

    ``usable`` is what a consumer acts on: state VALID and this frame's data fresh and intact.
    """

    status: E2EStatus
    state: E2EState
    timed_out: bool

    @property
    def usable(self) -> bool:
        return self.state is E2EState.VALID and self.status in (E2EStatus.OK, E2EStatus.OKSOMELOST)


# Module-level aliases: enum attribute lookups are a measurable share of a 2 ms-loop check.
_OK, _NONEWDATA, _WRONGCRC, _REPEATED, _OKSOMELOST, _WRONGSEQUENCE, _WRONGLENGTH = (
    E2EStatus.OK, E2EStatus.NONEWDATA, E2EStatus.WRONGCRC, E2EStatus.REPEATED,
    E2EStatus.OKSOMELOST, E2EStatus.WRONGSEQUENCE, E2EStatus.WRONGLENGTH)
_VALID, _NODATA, _INIT, _INVALID = E2EState.VALID, E2EState.NODATA, E2EState.INIT, E2EState.INVALID
# what a status counts as in the state machine window (E2E_PXXMapStatusToSM)
_NEITHER, _AS_OK, _AS_ERROR = 0, 1, 2
_SM_CLASS = {_OK: _AS_OK, _OKSOMELOST: _AS_OK, _WRONGCRC: _AS_ERROR, _WRONGLENGTH: _AS_ERROR,
             _REPEATED: _NEITHER, _WRONGSEQUENCE: _NEITHER, _NONEWDATA: _NEITHER}


@dataclasses.dataclass(frozen=True, kw_only=True)
class E2EConfig:
    """Profile 11 check and E2E_SM settings of one receiver.

    Defaults suit the 2 ms frames: with a window of 8, losing 5 of the last 8 cycles (10 ms)
    leaves VALID; one corrupted frame is tolerated, a second within the window is not.

    Attributes
    ----------
    max_delta_counter : int
        Largest counter step still OK(SOMELOST) (1..14); 2 tolerates one lost frame.
    window_size : int
        Number of recent statuses the state machine counts over (1..64).
    min_ok_init, max_error_init, min_ok_valid, max_error_valid, min_ok_invalid, max_error_invalid : int
        AUTOSAR E2E_SMConfigType thresholds (OK counts include OKSOMELOST, errors are
        WRONGCRC and WRONGLENGTH).
    """

    max_delta_counter: int = 2
    window_size: int = 8
    min_ok_init: int = 2
    max_error_init: int = 1
    min_ok_valid: int = 3
    max_error_valid: int = 1
    min_ok_invalid: int = 4
    max_error_invalid: int = 0

    def __post_init__(self) -> None:
        require(1 <= self.max_delta_counter <= COUNTER_MAX, "max_delta_counter", f"1..{COUNTER_MAX}",
                self.max_delta_counter, CodecError)
        require(1 <= self.window_size <= 64, "window_size", "1..64", self.window_size, CodecError)
        for name in ("min_ok_init", "max_error_init", "min_ok_valid", "max_error_valid",
                     "min_ok_invalid", "max_error_invalid"):
            value = getattr(self, name)
            require(0 <= value <= self.window_size, name, f"0..window_size ({self.window_size})", value,
                    CodecError)
        for state in ("init", "valid", "invalid"):
            name = f"min_ok_{state}"
            require(getattr(self, name) >= 1, name, ">= 1 (0 would accept no data as valid)",
                    getattr(self, name), CodecError)


class E2EReceiver:
    """Profile 11 check + E2E state machine + deadline monitor for one received message.

    Parameters
    ----------
    data_id : int
        The message's data ID (:data:`DATA_IDS`).
    length : int
        Expected payload length in bytes (the DLC).
    cycle_ns : int
        Nominal cycle time of the message, ns (> 0).
    timeout_ns : int, optional
        Deadline for fresh data, ns; default ``10 * cycle_ns``. Must be >= ``cycle_ns``.
    config : E2EConfig, optional
        Counter and state machine settings.

    Attributes
    ----------
    counts : dict[E2EStatus, int]
        Statuses seen since construction (NONEWDATA once per missed cycle).
    timeouts : int
        Timeout events since construction.
    """

    def __init__(self, data_id: int, length: int, cycle_ns: int, timeout_ns: int | None = None,
                 config: E2EConfig | None = None) -> None:
        if not 0 <= data_id <= 0xFFFF:
            raise CodecError(f"data_id must be 0..0xFFFF, got {data_id}")
        if not 2 <= length <= 8:
            raise CodecError(f"length must be 2..8 bytes, got {length}")
        if cycle_ns <= 0:
            raise CodecError(f"cycle_ns must be > 0, got {cycle_ns}")
        timeout_ns = 10 * cycle_ns if timeout_ns is None else timeout_ns
        if timeout_ns < cycle_ns:
            raise CodecError(f"timeout_ns must be >= cycle_ns ({cycle_ns}), got {timeout_ns}")
        self.data_id = data_id
        self.length = length
        self.cycle_ns = int(cycle_ns)
        self.timeout_ns = int(timeout_ns)
        self.config = E2EConfig() if config is None else config
        self._late_ns = self.cycle_ns + self.cycle_ns // 2
        self.counts: dict[E2EStatus, int] = {s: 0 for s in E2EStatus}
        self.timeouts = 0
        self.reset()

    def reset(self) -> None:
        """Back to the initial state (NODATA, reference counter 14); counts are kept."""
        self.state = _NODATA
        self.reference_counter = COUNTER_MAX
        self.timed_out = False
        self._clear_window()
        self._last_fresh_ns: int | None = None
        self._next_due_ns: int | None = None

    # -- state machine -------------------------------------------------------------------------

    @property
    def ok_count(self) -> int:
        """OK/OKSOMELOST statuses in the current window."""
        return self._oks

    @property
    def error_count(self) -> int:
        """WRONGCRC/WRONGLENGTH statuses in the current window."""
        return self._errors

    def _clear_window(self) -> None:
        self._classes = [_NEITHER] * self.config.window_size
        self._top = 0
        self._oks = 0
        self._errors = 0

    def _sm(self, status: E2EStatus) -> None:
        cfg = self.config
        cls = _SM_CLASS[status]
        state = self.state
        if state is _NODATA:
            if cls != _AS_ERROR and status is not _NONEWDATA:
                self._clear_window()
                self.state = _INIT
            return
        # E2E_SMAddStatus with running counts instead of recounting the window
        top = self._top
        old = self._classes[top]
        if old != cls:
            if old == _AS_OK:
                self._oks -= 1
            elif old == _AS_ERROR:
                self._errors -= 1
            if cls == _AS_OK:
                self._oks += 1
            elif cls == _AS_ERROR:
                self._errors += 1
        self._classes[top] = cls
        self._top = top + 1 if top + 1 < cfg.window_size else 0
        oks, errors = self._oks, self._errors
        if state is _VALID:
            if not (errors <= cfg.max_error_valid and oks >= cfg.min_ok_valid):
                self.state = _INVALID
        elif state is _INIT:
            if errors <= cfg.max_error_init and oks >= cfg.min_ok_init:
                self.state = _VALID
            elif errors > cfg.max_error_init:
                self.state = _INVALID
        elif errors <= cfg.max_error_invalid and oks >= cfg.min_ok_invalid:  # INVALID
            self.state = _VALID

    # -- deadline ------------------------------------------------------------------------------

    def _start(self, t_ns: int) -> None:
        if self._last_fresh_ns is None:
            self._last_fresh_ns = t_ns
        if self._next_due_ns is None:
            self._next_due_ns = t_ns + self._late_ns

    def _deadline(self, t_ns: int) -> None:
        if not self.timed_out and t_ns - self._last_fresh_ns > self.timeout_ns:
            self.timed_out = True
            self.timeouts += 1
            if self.state is not _NODATA:
                self._clear_window()
                self.state = _INVALID

    # -- public --------------------------------------------------------------------------------

    def check(self, t_ns: int, data: bytes | bytearray) -> E2EResult:
        """Check one received payload at time ``t_ns`` (ns, monotonic, from the caller).

        Never raises on bus input: a wrong length or CRC is a status. Computes the CRC; a
        receiver whose front end has done so already calls :meth:`check_verified`.
        """
        status = integrity(self.data_id, self.length, data)
        return self.check_verified(t_ns, status, data[1] & 0x0F if status is _OK else 0)

    def check_verified(self, t_ns: int, integrity: E2EStatus, counter: int) -> E2EResult:
        """:meth:`check` of a payload whose length and CRC were checked where it entered.

        Parameters
        ----------
        t_ns : int
            Time of reception [ns], from the caller.
        integrity : E2EStatus
            :func:`integrity` of the payload: OK, WRONGLENGTH or WRONGCRC.
        counter : int
            Its alive counter (E2E_Counter); read only when ``integrity`` is OK.
        """
        status = self.receive_verified(t_ns, integrity, counter)
        return E2EResult(status, self.state, self.timed_out)

    def receive_verified(self, t_ns: int, integrity: E2EStatus, counter: int) -> E2EStatus:
        """:meth:`check_verified` without the result record: the frame's status; the state
        and the deadline are :attr:`state` and :attr:`timed_out` (the ECU's per-frame path
        reads them there instead of allocating an :class:`E2EResult` per frame)."""
        # _start, _catch_up's test and the profile 11 check inlined (the per-frame path of every input)
        if self._last_fresh_ns is None:
            self._last_fresh_ns = t_ns
        due = self._next_due_ns
        if due is None:
            due = t_ns + self._late_ns
        if t_ns >= due:
            self._catch_up(t_ns)
        if integrity is not _OK:
            status, fresh = integrity, False
        else:
            delta = (counter - self.reference_counter) % _COUNTER_MOD
            self.reference_counter = counter
            if delta == 1:
                status, fresh = _OK, True
            elif delta == 0:
                status, fresh = _REPEATED, False
            elif delta <= self.config.max_delta_counter:
                status, fresh = _OKSOMELOST, True
            else:
                status, fresh = _WRONGSEQUENCE, True
        self.counts[status] += 1
        self._next_due_ns = t_ns + self._late_ns
        if fresh:
            self._last_fresh_ns = t_ns
            self.timed_out = False
        else:
            self._deadline(t_ns)
        self._sm(status)
        return status

    def tick(self, t_ns: int) -> E2EResult:
        """Advance time to ``t_ns`` without a frame: NONEWDATA per missed cycle, deadline check.

        Call it once per control cycle for every message that did not arrive in that cycle
        (calling it more often is harmless: a cycle is only missed once).
        """
        self.advance(t_ns)
        return E2EResult(_NONEWDATA, self.state, self.timed_out)

    def advance(self, t_ns: int) -> None:
        """:meth:`tick` without the result record (state and deadline stay on the receiver)."""
        self._start(t_ns)
        self._catch_up(t_ns)
        self._deadline(t_ns)

    def _catch_up(self, t_ns: int) -> None:
        # enter one NONEWDATA per whole cycle missed before t_ns; more than a window's worth
        # cannot change the window further, so the loop is bounded by the window size
        if t_ns < self._next_due_ns:
            return
        missed = (t_ns - self._next_due_ns) // self.cycle_ns + 1
        self.counts[_NONEWDATA] += missed
        self._next_due_ns += missed * self.cycle_ns
        for _ in range(min(missed, self.config.window_size + 1)):
            self._sm(_NONEWDATA)

    def __repr__(self) -> str:
        return (f"E2EReceiver(data_id={self.data_id:#x}, state={self.state.name}, "
                f"timed_out={self.timed_out}, counts={ {s.name: n for s, n in self.counts.items() if n} })")


def receiver_for(name: str, timeout_ns: int | None = None, config: E2EConfig | None = None,
                 db=None) -> E2EReceiver:
    """An :class:`E2EReceiver` for message ``name`` with its DLC and cycle time from the DBC."""
    if db is None:
        from dbc import load_database

        db = load_database()
    try:
        msg = db.get_message_by_name(name)
    except KeyError:
        raise CodecError(f"unknown message {name!r}") from None
    if not msg.cycle_time:
        raise DbcError(f"{name} has no GenMsgCycleTime")
    return E2EReceiver(data_id_of(name), msg.length, int(msg.cycle_time) * 1_000_000, timeout_ns, config)

