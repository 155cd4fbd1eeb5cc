"""Which received frames the plant acts on: the damper command of the cycle, and the ECU status.

Each frame goes through the receive front end once (:class:`dbc.intake.FrameIntake`): the
lockstep node asks :meth:`CommandInput.answers` with that record whether to stop waiting,
and the cycle end hands the same records to :meth:`CommandInput.take`.

A received frame is used when its own E2E check is fresh and intact (profile 11 status OK
or OKSOMELOST), whatever the receiver state machine's state: the plant's valve driver has
its own timeout and the first command must apply at once (one cycle of transport delay).
The state machine still runs and its statuses are counted.
"""

from __future__ import annotations

from collections.abc import Callable

from dbc import CMD_STATUS_FAILSAFE, MSG_DAMPER_CMD, MSG_ECU_STATUS, e2e
from dbc.codec import RawCodec
from dbc.frame import Frame
from dbc.intake import FrameIntake, Received, RxKind
from dbc.signals import signal_spec

#: a realtime command older than this many cycles is not applied (it is stale, not late)
REALTIME_MAX_ECHO_AGE = 50
#: E2E statuses (lower-case names) whose payload the plant uses
ACCEPT = frozenset({"ok", "oksomelost"})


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
    clip_current : callable
        The damper's current range: A -> A.

    Attributes
    ----------
    receive : FrameIntake
        The front end (a frame -> :class:`dbc.intake.Received`).
    status_log : list of tuple
        ECU_Status as received: ``(t_s, RoadLevel, SensorUsed, ClassifierError,
        LogGdEstimate, FaultBits)``.
    """

    def __init__(self, codec: RawCodec, *, mode: str, cycle_ns: int,
                 clip_current: Callable[[float], float]) -> None:
        self._db = codec.db
        self.mode = mode
        self.cycle_ns = cycle_ns
        self._clip = clip_current
        self.cmd_id = codec[MSG_DAMPER_CMD].frame_id
        self._error_phys = signal_spec(MSG_ECU_STATUS, "ClassifierError", codec.db).to_phys
        self._log_gd_phys = signal_spec(MSG_ECU_STATUS, "LogGdEstimate", codec.db).to_phys
        self.receive: Callable[[Frame], Received] = FrameIntake(codec, (MSG_DAMPER_CMD, MSG_ECU_STATUS))
        self.reset()

    def reset(self) -> None:
        """Fresh E2E receivers and an empty status log."""
        self._rx = {name: e2e.receiver_for(name, db=self._db) for name in (MSG_DAMPER_CMD, MSG_ECU_STATUS)}
        self.status_log: list[tuple[float, int, int, float, float, int]] = []

    def answers(self, rx: Received, k: int) -> bool:
        """True if ``rx`` is an ECU_DamperCmd of the right length echoing cycle ``k`` (its CRC
        is not required: the lockstep node stops waiting on it, :meth:`take` decides)."""
        fields = rx.fields
        return fields is not None and rx.can_id == self.cmd_id and fields.CycleEcho == (k & 0xFFFF)

    def take(self, k: int, rx: Received, c) -> tuple[float, float] | None:
        """Count one frame received during cycle ``k``; the currents (front, rear) [A] of a
        command to apply, else None.

        ``c`` is the app's counters (:class:`plant.app.records.Counters`).
        """
        kind = rx.kind
        if kind is RxKind.ERROR_FRAME:
            c.error_frames += 1
            return None
        if kind is RxKind.UNKNOWN_ID:
            c.unknown_ids += 1
            return None
        if kind is not RxKind.CONSUMED and kind is not RxKind.IGNORED:
            return None  # not a bus frame at all (a caller's bug): nothing to count it as
        c.received[rx.can_id] = c.received.get(rx.can_id, 0) + 1
        if kind is RxKind.IGNORED:
            return None  # logger-only or our own IDs from another sender: counted, not used
        name = rx.codec.name
        values = rx.fields
        t_ns = k * self.cycle_ns
        status = self._rx[name].check_verified(t_ns, rx.integrity,
                                               values.E2E_Counter if values is not None else 0).status.name.lower()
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
        i_f, i_r = values.I_Front_mA * 1e-3, values.I_Rear_mA * 1e-3
        cf, cr = self._clip(i_f), self._clip(i_r)
        if cf != i_f or cr != i_r:
            c.out_of_range_commands += 1
        c.commands_applied += 1
        return cf, cr
