"""The ECU's UDS (ISO 14229-1) server: request bytes in, response bytes out, pure.

udsoncan has no server; this is the dispatch, the sessions, the security and the negative
responses, with udsoncan's :class:`udsoncan.Request` to parse a request and
:class:`udsoncan.Response` to build each answer (so the bytes match what udsoncan's client
expects). Services:

=========  ==================================  =====================================
service    sub-functions / parameters          sessions; security
=========  ==================================  =====================================
0x10 DSC   01 default, 03 extended             any; 02 programming refused (0x22)
0x3E TP    00 (suppress bit honoured)          any
0x11 ER    01 hard, 03 soft                    any
0x22 RDBI  one or more DIDs (ecu.diag.dids)    any
0x2E WDBI  the calibration DIDs                extended; unlocked
0x19 RDTC  01, 02 by status mask, 04 snapshot  any
           record, 0A supported DTCs
0x14 CDTC  group FFFFFF (all) or one DTC       any
0x27 SA    01 request seed, 02 send key        extended
0x31 RC    01 start, 03 results                extended; classifier reset unlocked
=========  ==================================  =====================================

Negative responses (0x7F, service, NRC): 0x11 unknown service, 0x12 unknown sub-function,
0x13 wrong length, 0x22 conditions not correct, 0x24 sequence error, 0x31 out of range
(unknown DID, DTC, routine, or a value out of range), 0x33 security access denied,
0x35/0x36/0x37 (SecurityAccess), 0x7F service not supported in the active session.
Functional requests get no 0x11/0x12/0x31 negative responses (ISO 14229-1 7.5) and the
suppress-positive-response bit is honoured. A non-default session falls back to default
after S3 (5 s) without a request, locking security.

Actions a response implies for the ECU (a reset, a classifier reset) are queued in
:attr:`UdsServer.actions` for the app; values written go to :attr:`UdsServer.calibration`
and set :attr:`UdsServer.nvm_changed`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Callable

from udsoncan import Request, Response, services

from ecu.diag import dids as D
from ecu.diag.calibration import Calibration
from ecu.diag.dtc import SNAPSHOT_RECORD, STATUS_AVAILABILITY_MASK, TEST_FAILED, DtcManager
from ecu.diag.errors import DiagError
from ecu.diag.nvm import NvmContent, decode_image, encode_image
from ecu.diag.security import SecurityAccess, SecurityConfig, SecurityResult

NRC = Response.Code
_S3_NS = 5_000_000_000
#: P2 / P2* server timings sent in the DiagnosticSessionControl response [ms]
P2_MS, P2_STAR_MS = 50, 5000
#: most DIDs in one ReadDataByIdentifier request
MAX_DIDS_PER_READ = 8


class Session(enum.IntEnum):
    DEFAULT = 1
    PROGRAMMING = 2
    EXTENDED = 3


class Action(enum.Enum):
    """What the ECU must do after a response went out."""

    HARD_RESET = "hard_reset"
    SOFT_RESET = "soft_reset"
    CLASSIFIER_RESET = "classifier_reset"


@dataclass(frozen=True, kw_only=True)
class ServerConfig:
    """Identification and timing of the server.

    Attributes
    ----------
    software_version : str
        DID F195 (ASCII, up to 16 characters).
    calibration_id : str
        DID F1A0 (ASCII, up to 16 characters): which transfer tables the ECU runs.
    s3_ns : int
        Session timeout [ns].
    security : SecurityConfig
    """

    software_version: str = "cdc-sil 0.1.0"
    calibration_id: str = "TT-v1"
    s3_ns: int = _S3_NS
    security: SecurityConfig = field(default_factory=SecurityConfig)

    def __post_init__(self) -> None:
        for name in ("software_version", "calibration_id"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v.isascii() or len(v) > 16:
                raise DiagError(f"{name} must be ASCII of at most 16 characters, got {v!r}")
        if not isinstance(self.s3_ns, int) or self.s3_ns <= 0:
            raise DiagError(f"s3_ns must be a positive int [ns], got {self.s3_ns!r}")


class _Nrc(Exception):
    def __init__(self, code: int) -> None:
        self.code = code


class UdsServer:
    """Dispatch of UDS requests over a fault memory, a calibration and live data.

    Parameters
    ----------
    config : ServerConfig
    default_calibration : Calibration
        The calibration of the configuration files (used when the image holds none).
    nvm : bytes or None
        The stored image (:mod:`ecu.diag.nvm`); None or empty: a first start.
    """

    def __init__(self, config: ServerConfig, default_calibration: Calibration, nvm: bytes | None = None) -> None:
        self.config = config
        self.dtcs = DtcManager()
        content: NvmContent = decode_image(self.dtcs.specs, nvm)
        self.dtcs = DtcManager(records=content.records)
        self.nvm_notes = content.notes
        #: the stored calibration failed its checksum: defaults are in use (calibration DTC)
        self.calibration_fault = not content.calibration_ok
        self.calibration = content.calibration or default_calibration
        #: the calibration in use was written by a tester (it overrides the configuration's)
        self.calibration_written = content.calibration is not None
        self.security = SecurityAccess(config.security, failed_attempts=content.failed_attempts)
        self.session = Session.DEFAULT
        #: where the live values come from (the app's :meth:`ecu.app.EcuApp.live_data`), read on demand
        self.live_source: Callable[[], D.LiveData] = D.LiveData
        self.self_test: int | None = None
        self.actions: list[Action] = []
        self.nvm_changed = not content.image_ok  # write a first image at once
        self._last_request_ns: int | None = None
        self._attempts_saved = self.security.failed_attempts
        self.requests = 0
        self.negative = 0

    @property
    def live(self) -> D.LiveData:
        """The live values now."""
        return self.live_source()

    @live.setter
    def live(self, value: D.LiveData) -> None:
        self.live_source = lambda: value

    # ---------------------------------------------------------------- NVM
    def nvm_image(self) -> bytes:
        """The image of the current state (the node writes it when :attr:`nvm_changed`)."""
        return encode_image(self.dtcs.specs, self.dtcs.records, self.security.failed_attempts, self.calibration,
                            self.calibration_written)

    def take_nvm_change(self) -> bool:
        """True once after the stored state changed (fault memory, calibration, attempts)."""
        changed = self.nvm_changed or self.dtcs.changed or self._attempts_saved != self.security.failed_attempts
        self.nvm_changed = self.dtcs.changed = False
        self._attempts_saved = self.security.failed_attempts
        return changed

    # ---------------------------------------------------------------- time
    def tick(self, t_ns: int) -> None:
        """S3: back to the default session after ``s3_ns`` without a request."""
        if self.session is not Session.DEFAULT and self._last_request_ns is not None \
                and t_ns - self._last_request_ns > self.config.s3_ns:
            self._enter(Session.DEFAULT)

    def _enter(self, session: Session) -> None:
        self.session = session
        self.security.lock()

    def reset(self) -> None:
        """After an ECU reset: default session, locked, a new operation cycle."""
        self._enter(Session.DEFAULT)
        self.dtcs.start_operation_cycle()

    # ---------------------------------------------------------------- dispatch
    def handle(self, t_ns: int, payload: bytes, *, functional: bool = False) -> bytes | None:
        """The response to one request (None: no response, e.g. suppressed)."""
        if not payload:
            return None
        self.requests += 1
        self._last_request_ns = t_ns
        sid = payload[0]
        try:
            req = Request.from_payload(bytes(payload))
        except Exception:  # noqa: BLE001 - udsoncan refuses some malformed payloads
            req = None
        if req is None or req.service is None:
            return self._negative(sid, NRC.ServiceNotSupported, functional)
        svc = req.service
        handler = _HANDLERS.get(svc.request_id())
        if handler is None:
            return self._negative(sid, NRC.ServiceNotSupported, functional)
        try:
            if svc.request_id() in _EXTENDED_ONLY:  # ISO 14229-1 order: service, session, then the rest
                self._need_session(Session.EXTENDED)
            if svc.use_subfunction() and req.subfunction is None:
                raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
            data = handler(self, t_ns, req, bytes(payload))
        except _Nrc as e:
            return self._negative(sid, e.code, functional)
        if svc.use_subfunction() and req.suppress_positive_response:
            return None
        return Response(svc, code=NRC.PositiveResponse, data=data).get_payload()

    def _negative(self, sid: int, code: int, functional: bool) -> bytes | None:
        if functional and code in (NRC.ServiceNotSupported, NRC.SubFunctionNotSupported, NRC.RequestOutOfRange):
            return None
        self.negative += 1
        return bytes([0x7F, sid, code])

    def _need_session(self, *allowed: Session) -> None:
        if self.session not in allowed:
            raise _Nrc(NRC.ServiceNotSupportedInActiveSession)

    # ---------------------------------------------------------------- services
    def _session_control(self, t_ns: int, req: Request, raw: bytes) -> bytes:
        if len(raw) != 2:
            raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
        sub = req.subfunction
        if sub == Session.PROGRAMMING:  # no bootloader: this ECU is never reprogrammed here
            raise _Nrc(NRC.ConditionsNotCorrect)
        if sub not in (Session.DEFAULT, Session.EXTENDED):
            raise _Nrc(NRC.SubFunctionNotSupported)
        self._enter(Session(sub))
        return bytes([sub]) + P2_MS.to_bytes(2, "big") + (P2_STAR_MS // 10).to_bytes(2, "big")

    def _tester_present(self, t_ns: int, req: Request, raw: bytes) -> bytes:
        if len(raw) != 2:
            raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
        if req.subfunction != 0:
            raise _Nrc(NRC.SubFunctionNotSupported)
        return b"\x00"

    def _ecu_reset(self, t_ns: int, req: Request, raw: bytes) -> bytes:
        if len(raw) != 2:
            raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
        sub = req.subfunction
        if sub == 1:
            self.actions.append(Action.HARD_RESET)
        elif sub == 3:
            self.actions.append(Action.SOFT_RESET)
        else:
            raise _Nrc(NRC.SubFunctionNotSupported)
        return bytes([sub])

    def _read_did(self, t_ns: int, req: Request, raw: bytes) -> bytes:
        body = raw[1:]
        if not body or len(body) % 2 or len(body) // 2 > MAX_DIDS_PER_READ:
            raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
        out = bytearray()
        for k in range(0, len(body), 2):
            did = int.from_bytes(body[k:k + 2], "big")
            value = self.did_value(did)
            if value is None:
                raise _Nrc(NRC.RequestOutOfRange)
            out += did.to_bytes(2, "big") + value
        return bytes(out)

    def did_value(self, did: int) -> bytes | None:
        """The value bytes of ``did`` (None: not a DID of this ECU)."""
        cfg, cal = self.config, self.calibration
        if did == D.DID_SW_VERSION:
            return D.ascii_field(cfg.software_version)
        if did == D.DID_CAL_ID:
            return D.ascii_field(cfg.calibration_id)
        if did == D.DID_CAL_CHECKSUM:
            return cal.checksum().to_bytes(4, "big")
        if did == D.DID_BETA_TABLE:
            return b"".join(D.u16(b) for b in cal.beta_q15)
        if did == D.DID_CONFIRM_MARGIN:
            return D.u16(cal.confirm_margin_q6)
        return D.live_value(did, self.live_source())

    def _write_did(self, t_ns: int, req: Request, raw: bytes) -> bytes:
        if len(raw) < 4:
            raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
        did = int.from_bytes(raw[1:3], "big")
        value = raw[3:]
        if did not in D.WRITABLE_DIDS:
            raise _Nrc(NRC.RequestOutOfRange)
        if not self.security.unlocked:
            raise _Nrc(NRC.SecurityAccessDenied)
        if len(value) != D.DID_SIZES[did]:
            raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
        words = tuple(int.from_bytes(value[k:k + 2], "big") for k in range(0, len(value), 2))
        try:
            if did == D.DID_BETA_TABLE:
                cal = Calibration(words, self.calibration.confirm_margin_q6)
            else:
                cal = Calibration(self.calibration.beta_q15, words[0])
        except DiagError:
            raise _Nrc(NRC.RequestOutOfRange) from None
        if cal != self.calibration or not self.calibration_written:
            self.calibration = cal
            self.calibration_written = True
            self.nvm_changed = True
        return raw[1:3]

    def _read_dtc(self, t_ns: int, req: Request, raw: bytes) -> bytes:
        sub = req.subfunction
        dtcs = self.dtcs
        if sub in (0x01, 0x02):
            if len(raw) != 3:
                raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
            found = dtcs.matching(raw[2])
            if sub == 0x01:  # format 0x01: ISO 14229-1 DTC format
                return bytes([sub, STATUS_AVAILABILITY_MASK, 0x01]) + len(found).to_bytes(2, "big")
            return bytes([sub, STATUS_AVAILABILITY_MASK]) + b"".join(
                code.to_bytes(3, "big") + bytes([st]) for code, st in found)
        if sub == 0x0A:
            if len(raw) != 2:
                raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
            return bytes([sub, STATUS_AVAILABILITY_MASK]) + b"".join(
                s.code.to_bytes(3, "big") + bytes([r.status]) for s, r in zip(dtcs.specs, dtcs.records))
        if sub == 0x04:
            if len(raw) != 6:
                raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
            code, record = int.from_bytes(raw[2:5], "big"), raw[5]
            k = dtcs.index(code)
            if k is None or record not in (SNAPSHOT_RECORD, 0xFF):
                raise _Nrc(NRC.RequestOutOfRange)
            r = dtcs.records[k]
            out = bytearray([sub]) + code.to_bytes(3, "big") + bytes([r.status])
            if r.snapshot is not None:
                snap = D.LiveData(level=r.snapshot.level, speed_uq8_8=r.snapshot.speed_uq8_8,
                                  i_front_ma=r.snapshot.i_front_ma, i_rear_ma=r.snapshot.i_rear_ma)
                out += bytes([SNAPSHOT_RECORD, len(D.SNAPSHOT_DIDS)])
                for did in D.SNAPSHOT_DIDS:
                    out += did.to_bytes(2, "big") + D.live_value(did, snap)
            return bytes(out)
        raise _Nrc(NRC.SubFunctionNotSupported)

    def _clear_dtc(self, t_ns: int, req: Request, raw: bytes) -> bytes:
        if len(raw) != 4:
            raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
        group = int.from_bytes(raw[1:4], "big")
        if group == 0xFFFFFF:
            self.dtcs.clear()
        else:
            k = self.dtcs.index(group)
            if k is None:
                raise _Nrc(NRC.RequestOutOfRange)
            self.dtcs.clear(k)
        return b""

    def _security_access(self, t_ns: int, req: Request, raw: bytes) -> bytes:
        sub = req.subfunction
        sec = self.security
        if sub == 0x01:
            if len(raw) != 2:
                raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
            res, seed = sec.request_seed(t_ns)
            if res is not SecurityResult.OK:
                raise _Nrc(int(res))
            return bytes([sub]) + seed.to_bytes(4, "big")
        if sub == 0x02:
            if len(raw) != 6:
                raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
            res = sec.send_key(t_ns, int.from_bytes(raw[2:6], "big"))
            if res is not SecurityResult.OK:
                raise _Nrc(int(res))
            return bytes([sub])
        raise _Nrc(NRC.SubFunctionNotSupported)

    def _routine_control(self, t_ns: int, req: Request, raw: bytes) -> bytes:
        if len(raw) != 4:
            raise _Nrc(NRC.IncorrectMessageLengthOrInvalidFormat)
        sub = req.subfunction
        rid = int.from_bytes(raw[2:4], "big")
        if rid not in (D.RID_CLASSIFIER_RESET, D.RID_SELF_TEST):
            raise _Nrc(NRC.RequestOutOfRange)
        if sub not in (0x01, 0x03) or (rid == D.RID_CLASSIFIER_RESET and sub != 0x01):
            raise _Nrc(NRC.SubFunctionNotSupported)
        if rid == D.RID_CLASSIFIER_RESET:
            if not self.security.unlocked:
                raise _Nrc(NRC.SecurityAccessDenied)
            self.actions.append(Action.CLASSIFIER_RESET)
            return bytes([sub]) + raw[2:4]
        if sub == 0x03:
            if self.self_test is None:  # results before a start
                raise _Nrc(NRC.RequestSequenceError)
            return bytes([sub]) + raw[2:4] + bytes([self.self_test])
        self.self_test = self._run_self_test()
        return bytes([sub]) + raw[2:4] + bytes([self.self_test])

    def _run_self_test(self) -> int:
        failed = {s.kind for s, r in zip(self.dtcs.specs, self.dtcs.records) if r.status & TEST_FAILED}
        bits = D.SELF_TEST_CALIBRATION if self.calibration_fault else 0
        for kind, bit in (("timeout_axle", D.SELF_TEST_AXLE_MISSING), ("timeout_body", D.SELF_TEST_BODY_MISSING),
                          ("timeout_speed", D.SELF_TEST_SPEED_MISSING), ("failsafe", D.SELF_TEST_FAILSAFE)):
            if kind in failed:
                bits |= bit
        return bits


_EXTENDED_ONLY = frozenset({services.WriteDataByIdentifier.request_id(), services.SecurityAccess.request_id(),
                            services.RoutineControl.request_id()})
_HANDLERS = {
    services.DiagnosticSessionControl.request_id(): UdsServer._session_control,
    services.TesterPresent.request_id(): UdsServer._tester_present,
    services.ECUReset.request_id(): UdsServer._ecu_reset,
    services.ReadDataByIdentifier.request_id(): UdsServer._read_did,
    services.WriteDataByIdentifier.request_id(): UdsServer._write_did,
    services.ReadDTCInformation.request_id(): UdsServer._read_dtc,
    services.ClearDiagnosticInformation.request_id(): UdsServer._clear_dtc,
    services.SecurityAccess.request_id(): UdsServer._security_access,
    services.RoutineControl.request_id(): UdsServer._routine_control,
}
