"""Which received frames the plant acts on: the damper command of the cycle, and the ECU status.

Each frame goes through the receive front end once (:class:`dbc.intake.FrameIntake`): the
lockstep node asks :meth:`CommandInput.answers` with that record whether to stop waiting,
and the cycle end hands the same records to :meth:`CommandInput.take`.

A received frame is used when its own E2E check is fresh and intact (profile 11 status OK
or OKSOMELOST), whatever the receiver state machine's state: the plant's valve driver has
its own timeout and the first command must apply at once (one cycle of transport delay).
The state machine still runs and its statuses are counted.

The bus is hostile, so a command is also checked for what E2E cannot see:

- *reject, not clip*: a current outside the damper's configured range (or the DBC's) is not
  applied, the plant holds its last accepted current as for a missing command, and the
  command is counted (``out_of_range_commands``);
- *masquerade*: a frame with an ID only the plant sends (the DBC's sender) comes from
  another sender (no bus echoes the plant's own frames): counted at once (``own_id_frames``);
- *a second sender*: two valid commands for one cycle with different payloads (within the
  cycle: neither is applied; the second arriving after the first was applied: counted).

- *authentication* (optional, :mod:`dbc.secoc`): with a key, only ECU_DamperCmdSecured
  applies, when its truncated MAC verifies for a freshness value (the plant cycle) inside the
  acceptance window and newer than the last one applied; a plain ECU_DamperCmd is refused
  as unauthenticated. A spoofed or a replayed command is never applied.

The lockstep node stops waiting only on a command this plant would apply (:meth:`answers`):
a forged or corrupt frame echoing the cycle cannot make it skip the ECU's real command.
"""

from __future__ import annotations

from collections.abc import Callable

from dbc import CMD_STATUS_FAILSAFE, MSG_DAMPER_CMD, MSG_DAMPER_CMD_SECURED, MSG_ECU_STATUS, e2e
from dbc.e2e import E2EStatus
from dbc.codec import RawCodec
from dbc.frame import Frame
from dbc.intake import FrameIntake, Received, RxKind
from dbc.signals import signal_spec

#: a realtime command older than this many cycles is not applied (it is stale, not late)
REALTIME_MAX_ECHO_AGE = 50
_OK = E2EStatus.OK
_CONSUMED, _IGNORED, _ERROR_FRAME, _UNKNOWN_ID, _OWN_ID = (RxKind.CONSUMED, RxKind.IGNORED, RxKind.ERROR_FRAME,
                                                         RxKind.UNKNOWN_ID, RxKind.OWN_ID)
#: E2E statuses (lower-case names) whose payload the plant uses
ACCEPT = frozenset({"ok", "oksomelost"})
#: each E2E status's counter key (an enum's ``name`` is a property: looked up once, here)
_STATUS_KEYS = {st: st.name.lower() for st in E2EStatus}
_CURRENTS = ("I_Front_mA", "I_Rear_mA")


class CommandInput:
    """The plant's receiving side: front end, E2E receivers, the command rule, the status log.

    Parameters
    ----------
    codec : RawCodec
    mode : str
        ``"lockstep"``: only a command echoing the current cycle applies; ``"realtime"``:
        any valid command up to :data:`REALTIME_MAX_ECHO_AGE` cycles old.
    cycle_ns : int
        Control cycle [ns] (frames of cycle ``k`` are checked at ``k * cycle_ns``).
    current_range_ma : (int, int)
        The damper's configured current range [mA]; a command outside it is refused.
    secoc_key : bytes, optional
        16-byte AES-128 key: only authenticated commands (ECU_DamperCmdSecured) apply.

    Attributes
    ----------
    receive : FrameIntake
        The front end (a frame -> :class:`dbc.intake.Received`).
    status_log : list of tuple
        ECU_Status as received: ``(t_s, RoadLevel, SensorUsed, ClassifierError,
        LogGdEstimate, FaultBits)``.
    """

    def __init__(self, codec: RawCodec, *, mode: str, cycle_ns: int,
                 current_range_ma: tuple[int, int], secoc_key: bytes | None = None) -> None:
        self._db = codec.db
        self.mode = mode
        self.cycle_ns = cycle_ns
        # the configured range within the DBC's (a 12-bit field can carry up to 4095 mA)
        dbc_lo, dbc_hi = (max(signal_spec(MSG_DAMPER_CMD, s, codec.db).raw_min for s in _CURRENTS),
                          min(signal_spec(MSG_DAMPER_CMD, s, codec.db).raw_max for s in _CURRENTS))
        self.i_min_ma, self.i_max_ma = max(current_range_ma[0], dbc_lo), min(current_range_ma[1], dbc_hi)
        self.plain_id = codec[MSG_DAMPER_CMD].frame_id
        self._verifier = None
        consumed = (MSG_DAMPER_CMD, MSG_ECU_STATUS)
        if secoc_key is not None:
            from dbc.secoc import SecOcVerifier

            sec = codec[MSG_DAMPER_CMD_SECURED]
            # lockstep: the command must answer the current cycle; realtime: as plain commands
            self._verifier = SecOcVerifier(secoc_key, sec.frame_id, length=sec.length,
                                           window=0 if mode == "lockstep" else REALTIME_MAX_ECHO_AGE)
            consumed += (MSG_DAMPER_CMD_SECURED,)
        #: the ID of the command that applies (the SecOC variant's with a key)
        self.cmd_id = codec[MSG_DAMPER_CMD_SECURED if secoc_key is not None else MSG_DAMPER_CMD].frame_id
        self._error_phys = signal_spec(MSG_ECU_STATUS, "ClassifierError", codec.db).to_phys
        self._log_gd_phys = signal_spec(MSG_ECU_STATUS, "LogGdEstimate", codec.db).to_phys
        self.receive: Callable[[Frame], Received] = FrameIntake(codec, consumed, node="PLANT")
        self.reset()

    def reset(self) -> None:
        """Fresh E2E receivers and an empty status log."""
        self._rx = {name: e2e.receiver_for(name, db=self._db) for name in (MSG_DAMPER_CMD, MSG_ECU_STATUS)}
        self.status_log: list[tuple[float, int, int, float, float, int]] = []
        self._applied: tuple[int, bytes] | None = None  # (echo, payload) of the last command applied
        if self._verifier is not None:
            self._verifier.reset()
        self._cycle = -1  # the cycle of _seen
        self._seen: dict[int, bytes] = {}  # echo -> payload of the CRC-valid commands of the cycle
        self._conflicts: set[int] = set()  # echoes seen with two payloads in the cycle

    def in_range(self, values) -> bool:
        """Both currents within the configured range (:attr:`i_min_ma`, :attr:`i_max_ma`)."""
        lo, hi = self.i_min_ma, self.i_max_ma
        return lo <= values.I_Front_mA <= hi and lo <= values.I_Rear_mA <= hi

    def answers(self, rx: Received, k: int) -> bool:
        """True if ``rx`` is a command this plant would apply for cycle ``k``: an ECU_DamperCmd
        of the right length and CRC echoing ``k``, in range. The lockstep node stops waiting on
        it; a corrupt, out-of-range or forged-looking frame does not end the wait, so it cannot
        make the plant skip the ECU's own command (:meth:`take` decides the rest)."""
        fields = rx.fields
        if fields is None or rx.can_id != self.cmd_id or rx.integrity is not _OK or not self.in_range(fields):
            return False
        if self._verifier is not None:
            from dbc.secoc import SecOcStatus

            return self._verifier.verify(bytes(rx.frame.data), k).status is SecOcStatus.OK
        return fields.CycleEcho == (k & 0xFFFF)

    def take(self, k: int, rx: Received, c) -> tuple[tuple[float, float], bytes] | None:
        """Count one frame received during cycle ``k``; ``((front, rear) [A], payload)`` of a
        command to apply, else None.

        ``c`` is the app's counters (:class:`plant.app.records.Counters`).
        """
        kind = rx.kind
        if kind is not _CONSUMED:  # the ECU's command and status come first: one test for them
            return self._take_other(kind, rx, c)
        c.received[rx.can_id] = c.received.get(rx.can_id, 0) + 1
        name = rx.codec.name
        values = rx.fields
        t_ns = k * self.cycle_ns
        data = bytes(rx.frame.data)
        if self._verifier is not None and name != MSG_ECU_STATUS:
            return self._take_secured(k, rx, values, data, c)
        if name == MSG_DAMPER_CMD and rx.integrity is _OK:
            self._second_sender(k, values.CycleEcho, data, c)
        status = _STATUS_KEYS[self._rx[name].check_verified(t_ns, rx.integrity,
                                                           values.E2E_Counter if values is not None else 0).status]
        c.e2e[status] = c.e2e.get(status, 0) + 1
        if status not in ACCEPT:
            return None
        if name == MSG_ECU_STATUS:
            self.status_log.append((round(t_ns * 1e-9, 6), values.RoadLevel, values.SensorUsed,
                                    self._error_phys(values.ClassifierError), self._log_gd_phys(values.LogGdEstimate),
                                    values.FaultBits))
            return None
        if values.CmdStatus & CMD_STATUS_FAILSAFE:
            c.ecu_failsafe_cycles += 1
        echo = values.CycleEcho
        if self.mode == "lockstep":
            if echo != (k & 0xFFFF):
                c.stale_commands += 1
                return None
        else:
            age = (k - echo) & 0xFFFF
            if age > REALTIME_MAX_ECHO_AGE:
                c.stale_commands += 1
                return None
            if age > 0:
                c.late_commands += 1
        if not self.in_range(values):  # refused, not clipped: the last accepted current holds
            c.out_of_range_commands += 1
            return None
        return (values.I_Front_mA * 1e-3, values.I_Rear_mA * 1e-3), data, k

    @staticmethod
    def _take_other(kind: RxKind, rx: Received, c) -> None:
        """:meth:`take` of a frame that is not one the plant consumes: counted, never used."""
        if kind is _ERROR_FRAME:
            c.error_frames += 1
        elif kind is _UNKNOWN_ID:
            c.unknown_ids += 1
        elif kind is _OWN_ID:  # another sender uses one of the plant's IDs
            c.received[rx.can_id] = c.received.get(rx.can_id, 0) + 1
            c.own_id_frames += 1
        elif kind is _IGNORED:  # logger-only messages: counted, not used
            c.received[rx.can_id] = c.received.get(rx.can_id, 0) + 1
        # anything else is not a bus frame at all (a caller's bug): nothing to count it as
        return None

    def _take_secured(self, k: int, rx: Received, values, data: bytes, c):
        """SecOC on: the authenticated command, or nothing (see the module doc)."""
        from dbc.secoc import SecOcStatus

        if rx.can_id == self.plain_id:  # without a MAC: anyone could have sent it
            c.secoc_unauthenticated += 1
            return None
        v = self._verifier.verify(data, k)
        if v.status is SecOcStatus.MAC_FAILED or v.status is SecOcStatus.WRONG_LENGTH:
            c.secoc_mac_failures += 1
            return None
        if v.status is SecOcStatus.NOT_FRESH:
            last = self._verifier.last_accepted
            if last is not None and v.freshness <= last:
                c.secoc_not_fresh += 1  # a replay: the MAC is right, its freshness was used
            else:
                c.stale_commands += 1  # the ECU's own, too late for the window
            return None
        self._second_sender(k, v.freshness & 0xFFFF, data, c)  # two signed payloads: a key holder's bug
        if values.CmdStatus & CMD_STATUS_FAILSAFE:
            c.ecu_failsafe_cycles += 1
        if k - v.freshness > 0:
            c.late_commands += 1
        if not self.in_range(values):
            c.out_of_range_commands += 1
            return None
        return (values.I_Front_mA * 1e-3, values.I_Rear_mA * 1e-3), data, v.freshness

    def _second_sender(self, k: int, echo: int, data: bytes, c) -> None:
        """Two CRC-valid commands with other data for one cycle: within the cycle, or after one
        was applied. A sender never sends two payloads for one cycle (whatever its counters)."""
        if self._cycle != k:  # emptied, not replaced: no one else holds them
            self._cycle = k
            self._seen.clear()
            self._conflicts.clear()
        prev = self._seen.setdefault(echo, data)
        if prev != data and echo not in self._conflicts:
            self._conflicts.add(echo)
            c.second_sender_commands += 1
        elif self._applied is not None and echo == self._applied[0] and data != self._applied[1]:
            c.second_sender_commands += 1

    def conflicted(self, k: int) -> bool:
        """True if cycle ``k`` got two valid commands with other data for one echo (none of the
        cycle's commands is applied)."""
        return self._cycle == k and bool(self._conflicts)

    def applied(self, echo: int, payload: bytes, freshness: int) -> None:
        """The command ``payload`` for cycle ``echo`` was applied (for the second-sender check;
        with SecOC its ``freshness`` is used up)."""
        self._applied = (echo & 0xFFFF, payload)
        if self._verifier is not None:
            self._verifier.accept(freshness)
