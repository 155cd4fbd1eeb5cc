"""The ECU's diagnostic port: ISO-TP channels + UDS server + fault monitors, frames in and out.

:class:`EcuDiagnostics` is what the ECU app holds. Per step the app makes three calls,
after its control cycle and command are computed (diagnostics never delay them):

- :meth:`EcuDiagnostics.receive` with the step's frames on the diagnostic IDs,
- :meth:`EcuDiagnostics.feed` with the step's fault observation and live values,
- :meth:`EcuDiagnostics.transmit`, which answers complete requests and returns the frames
  to send (flow control and response segments, at most a few per step).

Physical requests may be segmented; functional requests (one ID for every ECU) are single
frames only, as ISO 15765-2 allows. Responses go out on the physical response ID.
:meth:`EcuDiagnostics.take_actions` gives the resets the app must carry out.
"""

from __future__ import annotations

from typing import Callable

from dbc.frame import Frame
from ecu.diag.calibration import Calibration
from ecu.diag.dids import LiveData
from ecu.diag.dtc import Snapshot, MonitorResult
from ecu.diag.monitors import AppObservation, FaultMonitors, observation_key
from ecu.diag.server import Action, ServerConfig, UdsServer
from ecu.diag.transport import IsoTpChannel, IsoTpConfig


def functional_config(isotp: IsoTpConfig | None = None) -> IsoTpConfig:
    """The functional channel's settings: ``isotp`` with a single frame's receive buffer."""
    import dataclasses

    return dataclasses.replace(isotp or IsoTpConfig(), rx_buffer_bytes=7)


class _Snap:
    """The snapshot of the live values, made when the fault memory asks for it."""

    __slots__ = ("live",)

    def __init__(self, live: Callable[[], LiveData]) -> None:
        self.live = live

    def __call__(self) -> Snapshot:
        v = self.live()
        return Snapshot(v.speed_uq8_8, v.level, v.i_front_ma, v.i_rear_ma)


class EcuDiagnostics:
    """Diagnostic port of the ECU.

    Parameters
    ----------
    server : UdsServer
    request_id, response_id, functional_id : int
        11-bit CAN IDs (the DBC's diagnostic messages, :data:`dbc.DIAG_IDS`).
    isotp : IsoTpConfig, optional
    """

    def __init__(self, server: UdsServer, request_id: int, response_id: int, functional_id: int,
                 isotp: IsoTpConfig | None = None) -> None:
        self.server = server
        self.request_id, self.response_id, self.functional_id = request_id, response_id, functional_id
        self.ids = frozenset({request_id, functional_id})
        self.physical = IsoTpChannel(isotp)
        # functional requests are single frames: a 7-byte buffer
        self.functional = IsoTpChannel(functional_config(isotp))
        self.monitors = FaultMonitors()
        self._pending: list[tuple[bytes, bool]] = []  # requests waiting for the TX side
        self._calibration_reported = False
        # the last quiet step (see :meth:`feed_keyed`): its observation key, and the fault
        # memory, its version and the monitors' resets after it
        self._quiet_key: tuple | None = None
        self._quiet_token: tuple = ()

    def receive(self, t_ns: int, frames: list[Frame]) -> None:
        """Frames of this step with a diagnostic request ID (others are ignored)."""
        for f in frames:
            if f.is_extended_id or f.is_error_frame:
                continue
            if f.can_id == self.request_id:
                self.physical.on_frame(t_ns, bytes(f.data))
            elif f.can_id == self.functional_id:
                data = bytes(f.data)
                if len(data) == 8 and data[0] >> 4 == 0:  # single frames only
                    self.functional.on_frame(t_ns, data)
                else:
                    self.functional.errors += 1
            else:
                continue
            for ch, functional in ((self.physical, False), (self.functional, True)):
                msg = ch.pop()
                if msg is not None and len(self._pending) < 2:
                    self._pending.append((msg, functional))

    def feed(self, t_ns: int, obs: AppObservation, live: Callable[[], LiveData]) -> None:
        """The app's fault observation after this step's control cycle, and where its live values are.

        ``live`` is called only when a value is needed (a DID read, a snapshot), not every step.
        """
        self.feed_keyed(t_ns, observation_key(obs), lambda: obs, live)

    def feed_keyed(self, t_ns: int, key: tuple, observe: Callable[[], AppObservation],
                   live: Callable[[], LiveData]) -> None:
        """:meth:`feed` with the observation's :func:`ecu.diag.monitors.observation_key` given
        and the observation itself made only when the monitors must run.

        A quiet step, one whose key equals that of the last step and after which every
        report was a no-op (passes of DTCs passed already, no calibration report), with the
        fault memory and the monitors untouched since (:attr:`DtcManager.version`,
        :attr:`FaultMonitors.resets`), is skipped: the monitors would give the same passes
        (their last counts are the key's counts) and every report would again be a no-op,
        which reads no time. So skipping changes no state and no later result.
        """
        server = self.server
        server.live_source = live
        dtcs = server.dtcs
        monitors = self.monitors
        if key == self._quiet_key and self._quiet_token == (dtcs, dtcs.version, monitors.resets):
            return
        snap = _Snap(live)
        quiet = True
        report = dtcs.report
        for kind, result in monitors.results(observe()):
            if report(t_ns, kind, result, snap):
                quiet = False
        if not self._calibration_reported:  # one result per operation cycle, at power-on
            dtcs.report(t_ns, "calibration",
                        MonitorResult.FAILED if server.calibration_fault else MonitorResult.PASSED, snap)
            self._calibration_reported = True
            quiet = False
        self._quiet_key = key if quiet else None
        self._quiet_token = (dtcs, dtcs.version, monitors.resets)

    def transmit(self, t_ns: int) -> list[Frame]:
        """Answer complete requests; the frames to send now."""
        server = self.server
        server.tick(t_ns)
        if not self._pending and self.physical.idle and self.functional.idle:
            return []  # the common step: no request, nothing in flight (both polls would be no-ops)
        if self._pending and not self.physical.tx_busy:
            payload, functional = self._pending.pop(0)
            response = server.handle(t_ns, payload, functional=functional)
            if response is not None:
                self.physical.send(response)
        rid = self.response_id
        out = [Frame(rid, p) for p in self.physical.poll(t_ns)]
        self.functional.poll(t_ns)  # expire its timers (it never sends)
        return out

    def take_actions(self) -> list[Action]:
        """Actions the responses sent so far ask of the ECU (once each), when nothing is in flight."""
        if self.physical.tx_busy or not self.server.actions:
            return []
        actions, self.server.actions = self.server.actions, []
        return actions

    def after_reset(self) -> None:
        """The app was reset (ECUReset): new operation cycle, transport and monitors cleared."""
        self.server.reset()
        self.physical.reset()
        self.functional.reset()
        self.monitors.reset()
        self._pending.clear()
        self._calibration_reported = False
        self._quiet_key = None

    @staticmethod
    def memory_bytes(isotp: IsoTpConfig | None = None) -> dict[str, int]:
        """RAM/ROM of the diagnostic server in a C port (``cdc-sil budget`` rows).

        RAM: two ISO-TP channels (physical, functional), a response buffer of the longest response (DTCs with
        status, 2 + 4 x 9 = 38 bytes; rounded up to 64), the fault memory, the calibration
        copy (18 + CRC 4), the live values (26), session/security state (seed uint32,
        attempt count, state, 2 int64 timers = 24) and the last counts of the monitors
        (4 x uint32). ROM: the fault memory's DTC table, the DID table (11 x (id uint16,
        size uint8, handler index uint8) = 44), the service table (9 x 4 = 36), the
        identification strings (32) and the default calibration (18).
        """
        from ecu.diag.dtc import DtcManager

        ram_tp = IsoTpChannel.memory_bytes(isotp) + IsoTpChannel.memory_bytes(functional_config(isotp))
        dtc = DtcManager.memory_bytes()
        ram = ram_tp + 64 + dtc["ram"] + 22 + 26 + 24 + 16
        rom = dtc["rom"] + 44 + 36 + 32 + 18
        return {"ram": ram, "rom": rom}


def build_diagnostics(calibration: Calibration, *, nvm: bytes | None = None,
                      server_config: ServerConfig | None = None, db=None,
                      isotp: IsoTpConfig | None = None) -> EcuDiagnostics:
    """The ECU's diagnostic port on the DBC's diagnostic IDs (:data:`dbc.DIAG_IDS`).

    Parameters
    ----------
    calibration : Calibration
        The calibration of the configuration (used unless the NVM image holds a valid one).
    nvm : bytes, optional
        The stored NVM image (the node reads the file).
    server_config : ServerConfig, optional
    db : cantools Database, optional
        A matrix whose diagnostic message IDs are used (default the packaged one's).
    """
    import dbc

    ids = dict(dbc.DIAG_IDS)
    if db is not None:
        for name in ids:
            try:
                ids[name] = db.get_message_by_name(name).frame_id
            except KeyError:
                pass
    server = UdsServer(server_config or ServerConfig(), calibration, nvm)
    return EcuDiagnostics(server, ids[dbc.MSG_DIAG_REQ_PHYS], ids[dbc.MSG_DIAG_RESP], ids[dbc.MSG_DIAG_REQ_FUNC],
                          isotp)
