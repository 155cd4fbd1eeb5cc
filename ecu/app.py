"""ECU app layer: frames in, frames out, pure (no clock, no bus, no I/O).

:meth:`EcuApp.step` takes the simulated or node time ``t_ns`` and the frames received since
the last call and returns the frames to send:

- every received frame is classified, CRC-checked and decoded once, where it enters, by the
  app's receive front end (:attr:`EcuApp.receive`, a :class:`dbc.intake.FrameIntake`): the
  lockstep driver (:mod:`ecu.drive`) takes its trigger decision from that record and hands
  the same records to :meth:`EcuApp.step_received`, so nothing is checked or decoded twice.
  Every ECU input (PLANT_AccelAxle, PLANT_AccelBody, PLANT_VehicleSpeed) then goes through
  its own :class:`dbc.e2e.E2EReceiver` (counter, window, deadline) with the precomputed
  length and CRC result; faults are counted by kind (unknown ID, wrong length, CRC, counter,
  timeout, out of range, error frames);
- each PLANT_AccelAxle frame with a correct CRC and a CycleCounter not answered yet starts
  a control cycle; a corrupt one (bad CRC) at most one per step, and only for a cycle
  neither answered already nor carried by a CRC-correct frame of the same step (docs/design.md#cycle: at most
  one control cycle and one command per plant cycle, also under ``cdc-sil fuzz
  crc_storm``). The controller
  (:class:`ecu.controller.HybridControllerQ`) gets the cycle's accelerations if the axle
  frame is usable and the body frame of the same cycle (at most one cycle old) is usable,
  both in range; otherwise it gets "no sample" and its failsafe takes over. The reply
  ECU_DamperCmd echoes the frame's CycleCounter (so the lockstep plant can pair them) and
  carries the alive counter and CRC;
- the classifier gets the front-axle (or body centre-of-mass) sample and the speed once
  per plant cycle, ``None`` for a missing one: a cycle without a usable axle frame, a
  catch-up cycle, each cycle skipped by the axle CycleCounter (lost frames), or (body) no
  new body frame since the previous cycle, so a reused frame is never fed twice as if it
  were new. A late axle frame whose cycle a catch-up cycle already covered is not fed
  again (the classifier's time base stays one sample per 2 ms plant cycle). The classifier holds its last valid sample over short gaps and
  counts them (``ClassifierConfig.hold_max_cycles``, :mod:`ecu.classifier.gaps`); only a
  longer outage restarts its window. Its confirmed level selects beta;
- each cycle uses its own trigger frame's axle values (two axle frames in one call, as on a
  late host, are two cycles with their own data, not the newest frame twice);
- if no axle frame arrives for one and a half cycles, the app runs the missed cycles itself
  (no sample; then one per elapsed cycle, at most one command frame per call) so the
  failsafe ramp advances and reaches the plant, echoing the last counter;
- ECU_Status and ECU_FaultCounters go out every ``status_period_ns``.

Nothing raises out of :meth:`EcuApp.step`: bus faults are counts and fault bits. As a last
line of defence an unexpected exception inside a step is counted in ``faults["internal"]``
and the step returns what it has (tests hold that count at zero for any input).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import dbc
from dbc.codec import E2E_SIGNALS, RawCodec, RawFrameCodec
from dbc.e2e import (COUNTER_MAX, DATA_IDS, E2EConfig, E2EState, E2EStatus, next_counter, protect, receiver_for,
                     sealer)
from dbc.frame import Frame
from dbc.intake import FrameIntake, Received, RxKind
from dbc.signals import signal_spec
from ecu.classifier.types import FAULT_FILLING, FAULT_SPEED_RANGE, ClassifierOutput
from ecu.config import LEVEL_UNKNOWN, EcuConfig
from ecu.controller import ControlMode, ControlOutputQ, SensorSampleQ
from ecu.cycle_rule import BodyTally, CounterStep, is_silence, step_of
from ecu.diag.calibration import Calibration
from ecu.diag.diagnostics import EcuDiagnostics, build_diagnostics
from ecu.diag.dids import LiveData
from ecu.diag.monitors import AppObservation
from ecu.diag.server import Action
from ecu.rx_guard import SenderGuard, SpeedGuard
from ecu.errors import ConfigError
from ecu.kernels import controller_for, resolve_for

#: Fault kinds counted by the app (keys of :attr:`EcuApp.faults`). The second line is what
#: only another sender on the bus causes (ECU_SecurityCounters, :mod:`ecu.rx_guard`,
#: :mod:`ecu.cycle_rule`).
FAULT_KINDS = ("unknown_id", "wrong_length", "crc", "counter", "timeout", "out_of_range",
               "error_frames", "internal",
               "own_id", "second_sender", "stale_cycle", "cycle_jump", "speed_implausible")
#: Most missed cycles the app runs by itself in one call (bounds the work of a step).
MAX_CATCH_UP_CYCLES = 64
_U8 = 255
#: ECU_DamperCmd's signals in the order :meth:`EcuApp._cycle` encodes them
_CMD_FIELDS = ("E2E_CRC", "E2E_Counter", "CmdStatus", "CycleEcho", "I_Front_mA", "I_Rear_mA")
#: the messages the ECU consumes; the rest of the matrix is ignored, as an acceptance filter would
INPUT_MESSAGES = (dbc.MSG_ACCEL_AXLE, dbc.MSG_ACCEL_BODY, dbc.MSG_VEHICLE_SPEED)
_CONSUMED, _IGNORED, _ERROR, _UNKNOWN, _NOT_A_FRAME, _OWN = (
    RxKind.CONSUMED, RxKind.IGNORED, RxKind.ERROR_FRAME, RxKind.UNKNOWN_ID, RxKind.NOT_A_FRAME, RxKind.OWN_ID)
_E2E_OK, _OKSOMELOST, _WRONGLENGTH, _WRONGCRC, _REPEATED, _WRONGSEQUENCE = (
    E2EStatus.OK, E2EStatus.OKSOMELOST, E2EStatus.WRONGLENGTH, E2EStatus.WRONGCRC, E2EStatus.REPEATED,
    E2EStatus.WRONGSEQUENCE)
_VALID, _NODATA = E2EState.VALID, E2EState.NODATA
_new = tuple.__new__
_INPUTS_DEGRADED = dbc.CMD_STATUS_INPUTS_DEGRADED
_NEXT, _REPEAT, _STALE, _JUMP, _LATE = (CounterStep.NEXT, CounterStep.REPEAT, CounterStep.STALE,
                                        CounterStep.JUMP, CounterStep.LATE)


class ClassifierLike(Protocol):
    """What the app needs from a road classifier (:class:`ecu.classifier.classifiers.RoadClassifierQ`)."""

    def push_sample(self, acc_raw: int | None, speed_uq8_8: int | None) -> ClassifierOutput | None: ...

    def reset(self) -> None: ...


def build_classifier(config: EcuConfig, tables: Any, kernels: str = "pure") -> ClassifierLike:
    """The integer classifier for ``tables`` (:class:`ecu.classifier.tables.TransferTables`).

    "fused": a :class:`ecu.classifier.fused.FusedClassifier` of an axle and a body
    :class:`ecu.classifier.classifiers.RoadClassifierQ`. The classifier settings are the ones stored
    with the tables for each sensor of ``config.classifier_sensor`` (a calibration is only valid for the front end it was made
    with); the classifier checks the match and raises
    :class:`ecu.errors.CalibrationError` otherwise. ``kernels``: ``"pure"`` or ``"compiled"``
    (resolved, :mod:`ecu.kernels`), the integer kernel set the classifiers run on.

    Raises
    ------
    ConfigError
        ``tables`` is None (the app reads no files: the caller loads the tables).
    CalibrationError
        The tables have no entry for the sensor or do not fit the classifier.
    """
    from ecu.classifier.classifiers import RoadClassifierQ

    if tables is None:
        raise ConfigError("EcuApp needs transfer tables (ecu.classifier.tables.load_transfer_tables()) "
                          "or a classifier")
    if config.classifier_sensor == "fused":
        from ecu.classifier.fused import FusedClassifier

        return FusedClassifier(RoadClassifierQ(classifier_config_for(tables, "axle"), tables, kernels),
                               RoadClassifierQ(classifier_config_for(tables, "body"), tables, kernels))
    return RoadClassifierQ(classifier_config_for(tables, config.classifier_sensor), tables, kernels)


def classifier_config_for(tables: Any, sensor: str):
    """The :class:`ClassifierConfig` stored with ``tables`` for ``sensor`` (defaults if none).

    Fields the stored settings do not name (added after the calibration, e.g. the gap
    tolerance) keep their defaults.
    """
    import dataclasses

    from ecu.classifier.config import ClassifierConfig, default_config

    stored = getattr(tables, "sensors", {}).get(sensor)
    if stored is None:
        return default_config(sensor)
    names = {f.name for f in dataclasses.fields(ClassifierConfig)}
    kw = {k: v for k, v in dict(stored.classifier).items() if k in names}
    if isinstance(kw.get("band_centres_kmh"), list):
        kw["band_centres_kmh"] = tuple(kw["band_centres_kmh"])
    kw["sensor"] = sensor
    return ClassifierConfig(**kw)


def default_diagnostics(config: EcuConfig, classifier: Any, db: Any = None) -> EcuDiagnostics:
    """A diagnostic port with a blank fault memory and the calibration of ``config`` and ``classifier``."""
    from ecu.classifier.config import ClassifierConfig

    margin = getattr(getattr(classifier, "config", None), "confirm_margin", None)
    if margin is None:  # the fused classifier: the axle's settings confirm (docs/design.md)
        margin = getattr(getattr(getattr(classifier, "config", None), "axle", None), "confirm_margin",
                         ClassifierConfig.confirm_margin)
    return build_diagnostics(Calibration.from_physical(config.beta_by_level, margin), db=db)


def _value_limits(message: str, names: Sequence[str], db: Any) -> tuple[tuple[int, int, int], ...]:
    """``(field index, raw_min, raw_max)`` of every signal of ``message`` whose DBC range is
    narrower than its bit field (the E2E header's are not: it is checked by the E2E layer)."""
    out = []
    for i, name in enumerate(names):
        if name in E2E_SIGNALS:
            continue
        spec = signal_spec(message, name, db)
        full_lo, full_hi = ((-(1 << (spec.bits - 1)), (1 << (spec.bits - 1)) - 1) if spec.signed
                            else (0, (1 << spec.bits) - 1))
        if (spec.raw_min, spec.raw_max) != (full_lo, full_hi):
            out.append((i, spec.raw_min, spec.raw_max))
    return tuple(out)


@dataclass
class _Rx:
    """Latest usable values of one input message and when they arrived."""

    values: tuple[int, ...] | None = None  # the frame's named raw fields
    t_ns: int | None = None
    in_range: bool = False
    seq: int = 0  # usable frames received (tells a new frame from a reused one)


class EcuApp:
    """The ECU between the bus and the control and classification cores.

    Parameters
    ----------
    config : EcuConfig
    tables : object
        Transfer-function tables for the classifier (:mod:`ecu.classifier.tables`); unused when
        ``classifier`` is given.
    classifier : ClassifierLike, optional
        A ready classifier (tests pass a double); default :func:`build_classifier`.
    db : cantools Database, optional
        The CAN matrix; default :func:`dbc.load_database`.
    diag : EcuDiagnostics, optional
        The diagnostic port (:mod:`ecu.diag`); default one with a blank fault memory and the
        calibration of ``config`` (the node passes one built from its NVM image).
    secoc_key : bytes, optional
        A 16-byte AES-128 key: the command goes out as ECU_DamperCmdSecured, authenticated
        (:mod:`dbc.secoc`), instead of ECU_DamperCmd. The key is a secret, not a setting: it
        is not part of :class:`EcuConfig`.
    kernels : str
        ``"auto"`` (default), ``"pure"`` or ``"compiled"`` (:mod:`ecu.kernels`): the pure-Python
        controller and classifier kernels, or their compiled twins (numba), bit for bit the
        same output. A ready ``classifier`` keeps its own kernels. The resolved choice is
        :attr:`kernels` (``"pure"`` or ``"compiled"``).

    Raises
    ------
    ecu.kernels.KernelsError
        ``kernels="compiled"`` without numba, or an unknown choice.
    """

    def __init__(self, config: EcuConfig, tables: Any = None, *, classifier: ClassifierLike | None = None,
                 db: Any = None, diag: EcuDiagnostics | None = None, secoc_key: bytes | None = None,
                 kernels: str = "auto") -> None:
        if not isinstance(config, EcuConfig):
            raise ConfigError(f"config must be an EcuConfig, got {type(config).__name__}")
        self.config = config
        #: the kernels that run: "pure" or "compiled" (the node's stats report it)
        self.kernels = resolve_for(kernels, config)
        self.db = dbc.load_database() if db is None else db
        self.classifier = build_classifier(config, tables, self.kernels) if classifier is None else classifier
        csensor = getattr(getattr(self.classifier, "config", None), "sensor", config.classifier_sensor)
        if csensor != config.classifier_sensor:
            raise ConfigError(f"classifier_sensor is {config.classifier_sensor!r} but the classifier "
                              f"was built for {csensor!r}")
        self.codec = RawCodec(self.db)
        #: The receive front end: a frame -> :class:`dbc.intake.Received` (kind, length and
        #: CRC check, named fields), stateless. The lockstep driver calls it once per frame
        #: and passes the records to :meth:`step_received`; :meth:`step` calls it itself.
        #: Frames of the matrix the ECU does not consume (the plant's truth and counters) come
        #: out IGNORED, as a hardware acceptance filter would drop them; frames with an ID
        #: only the ECU sends come out OWN_ID: another sender masquerades as the ECU.
        self.receive: Callable[[Frame], Received] = FrameIntake(self.codec, INPUT_MESSAGES, node="ECU")
        self.controller = controller_for(config, self.kernels)
        c = self.codec
        ax, bd, sp = c[dbc.MSG_ACCEL_AXLE], c[dbc.MSG_ACCEL_BODY], c[dbc.MSG_VEHICLE_SPEED]
        self._cmd = c[dbc.MSG_DAMPER_CMD]
        # the command, once per cycle: encoded with its alive counter in place, then sealed
        # (:func:`dbc.e2e.sealer`); the same bytes as encode + :meth:`_protected`
        self._cmd_id, self._cmd_encode = self._cmd.frame_id, self._cmd.encode_raw
        self._cmd_seal = sealer(DATA_IDS[dbc.MSG_DAMPER_CMD])
        if self._cmd.signal_names != _CMD_FIELDS:
            raise ConfigError(f"{dbc.MSG_DAMPER_CMD} signals are {self._cmd.signal_names}, the app encodes {_CMD_FIELDS}")
        self._status = c[dbc.MSG_ECU_STATUS]
        self._counters = c[dbc.MSG_FAULT_COUNTERS]
        self._security = c[dbc.MSG_SECURITY_COUNTERS]
        self._secured = c[dbc.MSG_DAMPER_CMD_SECURED]
        self._signer = None
        if secoc_key is not None:
            from dbc.secoc import SecOcSigner

            self._signer = SecOcSigner(secoc_key, self._secured.frame_id)
        self._speed_lsb_mps = signal_spec(dbc.MSG_VEHICLE_SPEED, "VehicleSpeed", self.db).lsb
        self._axle_id, self._body_id, self._speed_id = ax.frame_id, bd.frame_id, sp.frame_id
        # plausibility: each signal's DBC range as raw integers (a legal frame, a sensor at its
        # rails included, is never a fault; the plant never sends raw -32768, outside the
        # symmetric ranges); limits narrower than the bit field only, in field order
        db = self.db
        self._limits = {c.frame_id: _value_limits(c.name, c.signal_names, db) for c in (ax, bd, sp)}
        # beta is Q1.15 in the controller; the status frame carries it with the DBC's LSB
        self._beta_shift = 15 - signal_spec(dbc.MSG_ECU_STATUS, "Beta", db).frac_bits
        self.diag = diag if diag is not None else default_diagnostics(config, self.classifier, db)
        self._feed = self._classifier_feed()
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to power-on: receivers in NODATA, controller and classifier reset, counts zero."""
        cfg = self.config
        e2e_cfg = E2EConfig(max_delta_counter=cfg.max_counter_jump)
        self._rx = {
            self._axle_id: receiver_for(dbc.MSG_ACCEL_AXLE, cfg.sensor_timeout_ns, e2e_cfg, self.db),
            self._body_id: receiver_for(dbc.MSG_ACCEL_BODY, cfg.sensor_timeout_ns, e2e_cfg, self.db),
            self._speed_id: receiver_for(dbc.MSG_VEHICLE_SPEED, cfg.speed_timeout_ns, e2e_cfg, self.db),
        }
        self._latest = {k: _Rx() for k in self._rx}
        # second-sender evidence per input: its data go unused for an E2E window of its cycles
        self._guard = {k: SenderGuard(cfg.max_counter_jump, e2e_cfg.window_size * rx.cycle_ns)
                       for k, rx in self._rx.items()}
        #: per input ID, everything its frames touch, found with one look-up per frame:
        #: (receiver, latest values, sender guard, value limits)
        self._inputs = {k: (rx, self._latest[k], self._guard[k], self._limits[k]) for k, rx in self._rx.items()}
        self._receivers = tuple(self._rx.items())
        #: the axle, body and speed receivers, in that order (the diagnostic key's, per step)
        self._rx_abs = (self._rx[self._axle_id], self._rx[self._body_id], self._rx[self._speed_id])
        self._speed_guard = SpeedGuard(self._speed_lsb_mps, cfg.speed_rate_max_mps2, cfg.speed_timeout_ns)
        self.controller.reset()
        if hasattr(self.classifier, "reset"):
            self.classifier.reset()
        self.faults: dict[str, int] = {k: 0 for k in FAULT_KINDS}
        self._tx_counter = {f: 0 for f in (self._cmd.frame_id, self._status.frame_id, self._counters.frame_id,
                                           self._security.frame_id)}
        self._last_cycle_t_ns: int | None = None
        self._clf_body_seq = -1  # _Rx.seq of the body frame last fed to the classifier
        self._timed = False  # True while the app runs cycles on its own timing (no axle frames)
        self._last_echo = 0
        self._fv: int | None = None  # SecOC freshness: the answered cycle, unwrapped to 32 bits
        # the cycle rule's state (ecu.cycle_rule): the last cycle answered on an axle frame
        # (counter, payload, time) and the cycles answered alone since
        self._frame_echo: int | None = None
        self._frame_data: bytes | None = None
        self._frame_t_ns = 0
        self._alone = 0
        self._bus_gap = False  # the node was off the bus since the last cycle taken (bus_gap)
        self._bodies = BodyTally()  # body frames heard: each widens the cycle rule's step by one
        #: not faults: late frames for cycles answered alone, new time bases taken
        self.rx_stats: dict[str, int] = {"late_frames": 0, "time_bases": 0}
        self._next_status_ns: int | None = None
        self._bad_frames_since_status = False
        self._invalid_since_status = [False, False, False]  # axle, body, speed
        self._failsafe_since_status = False
        self._intrusion_since_status = False
        self.last_output: ControlOutputQ | None = None
        self.last_classifier: ClassifierOutput | None = None
        self.level = LEVEL_UNKNOWN
        self.cycles = 0

    # ------------------------------------------------------------------ receive
    def _count(self, kind: str) -> None:
        self.faults[kind] += 1

    def _intrusion(self, kind: str) -> None:
        self.faults[kind] += 1
        self._intrusion_since_status = True

    def _receive(self, t_ns: int, received: Received, triggers: list) -> None:
        if received.kind is not _CONSUMED:
            self._receive_other(received.kind)
            return
        can_id = received.can_id
        values = received.fields
        rx, latest, guard, limits = self._inputs[can_id]
        integ = received.integrity
        crc_ok = integ is _E2E_OK
        if crc_ok:  # the length is right, so the fields are decoded
            counter = values.E2E_Counter
            if can_id == self._body_id:
                self._bodies.hear(counter)
            if guard.observe(t_ns, counter, bytes(received.frame.data), rx.timed_out):
                self._intrusion("second_sender")
        else:
            counter = values.E2E_Counter if values is not None else 0
        st = rx.receive_verified(t_ns, integ, counter)
        if st is not _E2E_OK and st is not _OKSOMELOST:
            faults = self.faults
            if st is _WRONGLENGTH:
                faults["wrong_length"] += 1
                self._bad_frames_since_status = True
                return
            if st is _WRONGCRC:
                faults["crc"] += 1
            elif st is _REPEATED or st is _WRONGSEQUENCE:
                faults["counter"] += 1
            usable = False
        else:
            usable = rx.state is _VALID  # E2EResult.usable
        if usable:
            ok = True
            for i, lo, hi in limits:  # the DBC ranges narrower than the field
                x = values[i]
                if x < lo or x > hi:
                    ok = False
                    break
            if not ok:
                self.faults["out_of_range"] += 1
            elif can_id == self._speed_id and not self._speed_guard.plausible(t_ns, values.VehicleSpeed):
                ok = False
                self._intrusion("speed_implausible")
            latest.values, latest.t_ns, latest.in_range = values, t_ns, ok
            latest.seq += 1
        if can_id == self._axle_id:
            # a frame of the right length is a trigger candidate; :meth:`_cycles_to_run`
            # decides by the cycle rule (a corrupt one may still have to answer its cycle: the
            # plant waits for the echo); its data are used only when usable, in range and from
            # a trusted sender
            ok = usable and latest.in_range and guard.trusted(t_ns)
            triggers.append((values.CycleCounter, values if ok else None, crc_ok, received.frame.data,
                             self._bodies.heard))

    def _receive_other(self, kind: RxKind) -> None:
        """Count a record that is no input frame (error frame, unknown or own ID, malformed)."""
        if kind is _ERROR:
            self._count("error_frames")
        elif kind is _UNKNOWN:
            self._count("unknown_id")
            self._bad_frames_since_status = True
        elif kind is _OWN:  # no bus echoes our own frames: another sender uses our ID
            self._intrusion("own_id")
        elif kind is not _IGNORED:  # a payload that is not bytes, or not a frame at all
            self._count("wrong_length")
            self._bad_frames_since_status = True

    def bus_gap(self) -> None:
        """The node was off the bus (its connection lost and reopened): the plant cycles of
        the gap were missed, a silence by the cycle rule however little time the app saw pass
        (a lockstep node does not step alone while the plant is only briefly away), so the
        next axle counter may start a new time base."""
        self._bus_gap = True

    def _cycles_to_run(self, t_ns: int, triggers: list) -> list[tuple[int, tuple[int, ...] | None, int, bytes | None]]:
        """The control cycles of this step's axle triggers: at most one per plant cycle (docs/design.md#cycle).

        ``triggers``: ``(counter, values or None, crc_ok, payload, bodies heard)`` per axle
        frame of the right length, in arrival order (``values`` only when the frame is usable,
        in range and its sender trusted; the body frames heard before it, :class:`BodyTally`).
        Returns ``(echo, values or None, classifier slots, payload or
        None)`` per cycle to run.

        - A frame with a correct CRC is judged by the cycle rule (:mod:`ecu.cycle_rule`)
          against the last cycle answered: 1..64 ahead, plus one per body frame heard since
          the last cycle taken, is a new cycle (``d`` ahead stands for
          ``d`` classifier slots, ``d - 1`` of them lost frames); the last cycle again is
          none (a duplicate, or with other data a second sender: counted, and a cycle of this
          step not run yet loses its data); an older cycle is stale, one farther ahead a
          jump, one answered alone late: none of them runs a cycle, the first two are counted.
          After a silence (no cycle on an axle frame for ``sensor_timeout_ns``), any counter
          starts a new time base (a restarted plant).
        - A frame with a wrong CRC runs at most one no-sample cycle per step, echoing the
          newest such counter, only for a cycle the rule calls new, not the counter of a
          CRC-correct frame in the step, and, with CRC-correct frames in the step, only a cycle
          before theirs (the lockstep driver hands a corrupt frame of cycle k over with the
          trigger of k+1: cycle k is still answered, so the plant waiting for its echo goes
          on).

        So every CycleEcho is answered at most once, and the failsafe ramp and the slew
        limit advance once per real plant cycle.
        """
        last, alone, data = self._frame_echo, self._alone, self._frame_data
        silent = last is None or self._bus_gap or is_silence(t_ns - self._frame_t_ns, self.config.sensor_timeout_ns)
        bodies = self._bodies
        if len(triggers) == 1 and not silent and triggers[0][2]:
            # the common step: one CRC-correct axle frame; the next counter is its cycle (the
            # general rule below gives the same for it, with the lists and sets it needs)
            ctr, ax, _crc_ok, payload, heard = triggers[0]
            kind, d = step_of(ctr, last, alone, heard - bodies.taken_at)
            if kind is _NEXT:
                bodies.taken(heard)
                return [(ctr, ax, d, payload)]
        silent_at_start = silent
        taken_at_start = bodies.taken_at
        good: list[list] = []
        good_ctrs = {t[0] for t in triggers if t[2]}
        any_bad = False
        for ctr, ax, crc_ok, payload, heard in triggers:
            if not crc_ok:
                any_bad = True
                continue
            if silent:  # a new time base: taken as it is, once
                if last is not None:
                    self.rx_stats["time_bases"] += 1
                good.append([ctr, ax, 1, payload])
                last, alone, data, silent = ctr, 0, payload, False
                self._bus_gap = False
                bodies.taken(heard)
                continue
            kind, d = step_of(ctr, last, alone, bodies.since_taken(heard))
            if kind is _NEXT:
                good.append([ctr, ax, d, payload])
                last, alone, data = ctr, 0, payload
                bodies.taken(heard)
            elif kind is _REPEAT:
                if payload != data and data is not None:
                    self._intrusion("second_sender")
                    for g in good:  # not run yet: which of the two is the plant's is unknown
                        if g[0] == ctr:
                            g[1] = None
            elif kind is _STALE:
                self._intrusion("stale_cycle")
            elif kind is _JUMP:
                self._intrusion("cycle_jump")
            else:
                self.rx_stats["late_frames"] += 1
        bad: int | None = None
        bad_bodies = 0
        if any_bad and self._frame_echo is not None and not (good and good[0][2] == 1 and silent_at_start):
            first_good = good[0][0] if good else None
            for ctr, _ax, crc_ok, _payload, heard in triggers:
                if crc_ok or ctr in good_ctrs:
                    continue
                if step_of(ctr, self._frame_echo, self._alone, heard - taken_at_start)[0] is not _NEXT:
                    continue
                if first_good is not None and step_of(first_good, ctr)[0] is not _NEXT:
                    continue
                bad, bad_heard = ctr, heard
                bad_bodies = heard - taken_at_start
        out = [tuple(g) for g in good]
        if bad is None:
            return out
        if not out:  # the corrupt frame's cycle is the last taken
            bodies.taken(bad_heard)
        if out:  # the corrupt frame's cycle comes first: the good one stands for one slot less
            ctr0, ax0, slots0, p0 = out[0]
            out[0] = (ctr0, ax0, max(1, slots0 - step_of(bad, self._frame_echo, self._alone, bad_bodies)[1]), p0)
        return [(bad, None, step_of(bad, self._frame_echo, self._alone, bad_bodies)[1], None)] + out

    def _fresh(self, can_id: int, t_ns: int, max_age_ns: int) -> tuple[int, ...] | None:
        rx, r, guard, _limits = self._inputs[can_id]
        if r.values is None or not r.in_range or r.t_ns is None or t_ns - r.t_ns > max_age_ns:
            return None
        if rx.timed_out or not guard.trusted(t_ns):
            return None  # a second sender's data and the plant's cannot be told apart
        return r.values

    # ------------------------------------------------------------------ control cycle
    def _cycle(self, t_ns: int, echo: int, ax: tuple[int, ...] | None, slots: int = 1,
               payload: bytes | None = None, on_frame: bool = True) -> Frame:
        """One control cycle answering ``echo``.

        ``ax``: the trigger frame's raw values (None: no usable axle data); ``slots``: plant
        cycles it stands for in the classifier's time base (lost frames before it are fed as
        missing samples); ``payload``: the trigger's bytes (None for a corrupt one);
        ``on_frame`` False: a cycle the app runs alone (no axle frame).
        """
        cfg = self.config
        bd = self._fresh(self._body_id, t_ns, cfg.cycle_ns)
        sp = self._fresh(self._speed_id, t_ns, cfg.speed_timeout_ns)
        sample = None
        if ax is not None and bd is not None:  # a SensorSampleQ, without its Python-level __new__
            sample = _new(SensorSampleQ, (ax.AccAxleFront, ax.AccAxleRear, bd.AccBodyFront, bd.AccBodyRear))
        invalid = self._invalid_since_status
        if ax is None:
            invalid[0] = True
        if bd is None:
            invalid[1] = True
        if sp is None:
            invalid[2] = True
        # classifier: its sensor's new sample, None when missing (it holds the last one over
        # short gaps); a body frame already fed in an earlier cycle is not new
        body_seq = self._inputs[self._body_id][1].seq
        acc_body = None
        if slots and bd is not None and body_seq != self._clf_body_seq:
            acc_body = bd.AccBodyCoM
            self._clf_body_seq = body_seq
        acc_axle = ax.AccAxleFront if ax is not None else None
        speed = sp.VehicleSpeed if sp is not None else None
        feed = self._feed
        for k in range(slots):
            # cycles the CycleCounter says were lost come first, as missing samples
            newest = k == slots - 1
            out = feed(acc_axle if newest else None, acc_body if newest else None, speed)
            if out is not None:
                self.last_classifier = out
                self.level = out.level
        o = self.controller.step(t_ns, sample, self.level)
        # entering FAILSAFE is covered: failsafe_active holds in FAILSAFE (and RECOVER)
        if o.failsafe_active:
            self._failsafe_since_status = True
        self.last_output = o
        self._last_cycle_t_ns = t_ns
        self._last_echo = echo
        if on_frame:
            self._frame_echo, self._frame_data, self._frame_t_ns, self._alone = echo, payload, t_ns, 0
        else:
            self._alone += 1
        self.cycles += 1
        status = o.cmd_status | (_INPUTS_DEGRADED if sp is None else 0)
        if self._signer is not None:
            return self._secured_command(echo, status, o)
        # ECU_DamperCmd (E2E_CRC, E2E_Counter, CmdStatus, CycleEcho, I_Front_mA, I_Rear_mA)
        fid, tx = self._cmd_id, self._tx_counter
        ctr = tx[fid]
        tx[fid] = 0 if ctr >= COUNTER_MAX else ctr + 1  # next_counter, inlined
        return _new(Frame, (fid, self._cmd_seal(self._cmd_encode((0, ctr, status, echo, o.i_front_ma, o.i_rear_ma))),
                            False, False))

    def _secured_command(self, echo: int, status: int, o: ControlOutputQ) -> Frame:
        """ECU_DamperCmdSecured answering ``echo``: its freshness is the cycle unwrapped to 32
        bits (forward steps add up; a step back is a restarted plant, whose count starts again)."""
        fv = self._fv
        if fv is None:
            fv = echo
        else:
            d = (echo - fv) & 0xFFFF
            fv = fv + d if d < 0x8000 else echo
        self._fv = fv & 0xFFFFFFFF
        payload = self._secured.encode(CmdStatus=status, I_Front_mA=o.i_front_ma, I_Rear_mA=o.i_rear_ma,
                                       FreshnessValue=0, SecOC_MAC=0)
        return Frame(self._secured.frame_id, self._signer.sign(payload, self._fv))

    def _push_classifier(self, acc_axle: int | None, acc_body: int | None,
                         speed: int | None) -> ClassifierOutput | None:
        sensor = self.config.classifier_sensor
        if sensor == "axle":
            return self.classifier.push_sample(acc_axle, speed)
        if sensor == "body":
            return self.classifier.push_sample(acc_body, speed)
        return self.classifier.push_samples(acc_axle, acc_body, speed)

    def _classifier_feed(self) -> Callable[[int | None, int | None, int | None], ClassifierOutput | None]:
        """What :meth:`_cycle` calls per classifier slot with (axle, body, speed): the fused
        classifier's own ``push_samples`` (one call less per cycle), else :meth:`_push_classifier`."""
        if self.config.classifier_sensor == "fused":
            return self.classifier.push_samples
        return self._push_classifier

    def _protected(self, codec: RawFrameCodec, payload: bytes) -> Frame:
        """The frame of an encoded payload with this message's next alive counter and CRC."""
        fid = codec.frame_id
        buf = bytearray(payload)
        ctr = self._tx_counter[fid]
        protect(DATA_IDS[codec.name], buf, ctr)
        self._tx_counter[fid] = next_counter(ctr)
        return Frame(fid, bytes(buf))

    # ------------------------------------------------------------------ status
    def fault_bits(self) -> int:
        """ECU_Status.FaultBits for the period since the last status (see the DBC comment)."""
        b = 0
        inv = self._invalid_since_status
        for k, rx_id in enumerate((self._axle_id, self._body_id, self._speed_id)):
            if inv[k] or self._rx[rx_id].timed_out:
                b |= 1 << k
        if self._failsafe_since_status or (self.last_output is not None and self.last_output.failsafe_active):
            b |= dbc.FAULT_FAILSAFE
        co = self.last_classifier
        if co is None or not co.valid or co.fault_bits & FAULT_FILLING:
            b |= dbc.FAULT_CLASSIFIER_NOT_READY
        if co is not None and co.fault_bits & FAULT_SPEED_RANGE:
            b |= dbc.FAULT_SPEED_OUT_OF_BAND
        if self._bad_frames_since_status:
            b |= dbc.FAULT_BAD_FRAMES
        if self._intrusion_since_status:
            b |= dbc.FAULT_INTRUSION
        return b

    def _status_frames(self) -> list[Frame]:
        """ECU_Status, ECU_FaultCounters and ECU_SecurityCounters (in that order)."""
        co = self.last_classifier
        beta_q15 = self.last_output.beta_q15 if self.last_output is not None else \
            self.controller.schedule.beta_q15(LEVEL_UNKNOWN)[0]
        err = co.error_q6 if co is not None else 65535
        log_gd = co.log_gd_q10 if co is not None else -32768
        status = self._protected(self._status, self._status.encode(
            RoadLevel=self.level if 0 <= self.level <= 7 else LEVEL_UNKNOWN,
            SensorUsed=self.config.sensor_code,
            ClassifierError=err,          # saturated to the 14-bit field by the codec
            LogGdEstimate=log_gd,
            Beta=(beta_q15 + (1 << (self._beta_shift - 1))) >> self._beta_shift,  # Q1.15 -> Q1.7, rounded
            FaultBits=self.fault_bits(),
        ))
        f = self.faults
        counters = self._protected(self._counters, self._counters.encode(
            CrcErrors=min(_U8, f["crc"]), CounterErrors=min(_U8, f["counter"]),
            LengthErrors=min(_U8, f["wrong_length"]), Timeouts=min(_U8, f["timeout"]),
            UnknownIds=min(_U8, f["unknown_id"]), OutOfRange=min(_U8, f["out_of_range"]),
        ))
        security = self._protected(self._security, self._security.encode(
            OwnIdFrames=min(_U8, f["own_id"]), SecondSender=min(_U8, f["second_sender"]),
            StaleCycles=min(_U8, f["stale_cycle"]), CycleJumps=min(_U8, f["cycle_jump"]),
            SpeedImplausible=min(_U8, f["speed_implausible"]), TimeBases=min(_U8, self.rx_stats["time_bases"]),
        ))
        self._bad_frames_since_status = False
        self._intrusion_since_status = False
        self._invalid_since_status = [False, False, False]
        self._failsafe_since_status = False
        return [status, counters, security]

    # ------------------------------------------------------------------ step
    def step(self, t_ns: int, frames: Sequence[Frame]) -> list[Frame]:
        """Process the frames received up to ``t_ns`` [ns]; return the frames to send.

        The pure frames-in, frames-out contract (replay tests, scripts): each frame goes
        through :attr:`receive` and the records through :meth:`step_received`. Never raises
        on any input (frames of any ID, length and content, error frames).
        """
        try:
            receive = self.receive
            received = [receive(f) for f in frames]
        except Exception:  # noqa: BLE001 - not a sequence of frames: counted (see module doc)
            self.faults["internal"] += 1
            return []
        return self.step_received(t_ns, received)

    def step_received(self, t_ns: int, received: Sequence[Received]) -> list[Frame]:
        """:meth:`step` for frames already through :attr:`receive` (the lockstep driver's call)."""
        out: list[Frame] = []
        try:
            t_ns = int(t_ns)
            cfg = self.config
            triggers: list[tuple[int, tuple[int, ...] | None, bool, bytes, int]] = []
            seen: set[int] = set()
            receive = self._receive
            for rx in received:
                receive(t_ns, rx, triggers)
                # only a consumed record is an input: it is an 11-bit data frame of an input's
                # ID (the intake keys on ID and frame format); a 29-bit frame, an error frame or
                # a malformed one carrying an input's ID must not stand in for it (it would
                # suppress that input's deadline)
                if rx.kind is _CONSUMED:
                    seen.add(rx.can_id)
            timeouts = 0
            for rx_id, rx in self._receivers:
                if rx_id not in seen:
                    rx.advance(t_ns)
                timeouts += rx.timeouts
            self.faults["timeout"] = timeouts
            cycles = self._cycles_to_run(t_ns, triggers)
            for echo, ax, slots, payload in cycles:
                out.append(self._cycle(t_ns, echo, ax, slots, payload))
            if cycles:
                self._timed = False
            elif self._last_cycle_t_ns is not None:
                gap = t_ns - self._last_cycle_t_ns
                missed = gap // cfg.cycle_ns
                # half a cycle of grace before the app takes over the timing, none after
                grace = 0 if self._timed else cfg.cycle_ns // 2
                if gap >= cfg.cycle_ns + grace and missed > 0:
                    self._timed = True
                    frame = None
                    for _ in range(min(missed, MAX_CATCH_UP_CYCLES)):
                        # each stands for the next plant cycle: a CycleEcho is never answered twice
                        echo = (self._last_echo + 1) & 0xFFFF
                        frame = self._cycle(self._last_cycle_t_ns + cfg.cycle_ns, echo, None, on_frame=False)
                    out.append(frame)
                    # beyond the cap, skip the rest of the gap (the failsafe is time based)
                    self._last_cycle_t_ns = max(self._last_cycle_t_ns, t_ns - cfg.cycle_ns)
            if self._next_status_ns is None or self._next_status_ns - t_ns > cfg.status_period_ns:
                # first call, or time went backwards (a restarted clock): restart the schedule
                self._next_status_ns = t_ns
            if t_ns >= self._next_status_ns:
                out.extend(self._status_frames())
                self._next_status_ns += cfg.status_period_ns
                if self._next_status_ns <= t_ns:  # a long gap: no burst of stale statuses
                    self._next_status_ns = t_ns + cfg.status_period_ns
            out.extend(self._diag_step(t_ns, received))  # after the command: never delays it
        except Exception:  # noqa: BLE001 - last line of defence, counted (see module doc)
            self.faults["internal"] += 1
        return out

    # ------------------------------------------------------------------ diagnostics
    def _diag_step(self, t_ns: int, received: Sequence[Received]) -> list[Frame]:
        """The diagnostic port's step: hand over its frames, feed the faults, collect its frames."""
        diag = self.diag
        ids = diag.ids
        frames = [rx.frame for rx in received if rx.can_id in ids]
        if frames:  # receive() of no frames does nothing
            diag.receive(t_ns, frames)
        diag.feed_keyed(t_ns, self.diag_key(), self.diag_observation, self.live_data)
        out = diag.transmit(t_ns)
        if not diag.server.actions:  # the common step: take_actions() would return [] at once
            return out
        for action in diag.take_actions():
            if action is Action.CLASSIFIER_RESET:
                if hasattr(self.classifier, "reset"):
                    self.classifier.reset()
                self.level = LEVEL_UNKNOWN
                self.last_classifier = None
            else:  # hard or soft ECU reset: power-on state with the stored calibration
                beta = diag.server.calibration.beta_by_level()
                if beta != self.config.beta_by_level:
                    self.config = dataclasses.replace(self.config, beta_by_level=beta)
                    self.controller = controller_for(self.config, self.kernels)
                self.reset()
                diag.after_reset()
        return out

    def diag_observation(self) -> AppObservation:
        """The fault state the diagnostic monitors judge (:class:`ecu.diag.monitors.AppObservation`)."""
        rx = self._rx
        a, b, c = rx[self._axle_id], rx[self._body_id], rx[self._speed_id]
        o = self.last_output
        nodata = E2EState.NODATA
        return AppObservation(self.faults, (a.timed_out, b.timed_out, c.timed_out),
                              (a.state is not nodata, b.state is not nodata, c.state is not nodata),
                              None if o is None else o.failsafe_active)

    def diag_key(self) -> tuple:
        """:func:`ecu.diag.monitors.observation_key` of :meth:`diag_observation`, without
        building the observation (the diagnostic port skips a quiet step on it)."""
        a, b, c = self._rx_abs
        o = self.last_output
        nodata = _NODATA
        f = self.faults
        return (a.timed_out, b.timed_out, c.timed_out,
                a.state is not nodata, b.state is not nodata, c.state is not nodata,
                None if o is None else o.failsafe_active,
                f["crc"], f["counter"], f["out_of_range"], f["own_id"])

    def live_data(self) -> LiveData:
        """The live values the diagnostic server reads (raw integers, :mod:`ecu.diag.dids`)."""
        o, co = self.last_output, self.last_classifier
        sp = self._latest[self._speed_id]
        speed = sp.values.VehicleSpeed if sp.values is not None and sp.in_range \
            and not self._rx[self._speed_id].timed_out else 0xFFFF
        return LiveData(
            level=self.level if 0 <= self.level <= 7 else LEVEL_UNKNOWN,
            log_gd_q10=co.log_gd_q10 if co is not None else -32768,
            beta_q15=o.beta_q15 if o is not None else self.controller.schedule.beta_q15(LEVEL_UNKNOWN)[0],
            i_front_ma=o.i_front_ma if o is not None else 0, i_rear_ma=o.i_rear_ma if o is not None else 0,
            speed_uq8_8=speed, fault_counts=tuple(self.faults[k] for k in FAULT_KINDS))

    @classmethod
    def memory_bytes(cls) -> dict[str, int]:
        """RAM/ROM of the app layer in a C port: receivers, guards, latest values, counters.

        Per input message: E2E state (state, reference counter, window of 8 statuses as
        uint8, ok/error counts, 3 int64 times) = 1 + 1 + 8 + 2 + 24 = 36 bytes, latest raw
        values (up to 5 x int16 + an int64 time) = 18 bytes, second-sender guard (last
        counter, last payload, distrust deadline int64) = 1 + 8 + 8 = 17 bytes; the speed
        guard (uint16 + int64) 10; the cycle rule (last echo uint16, its payload, its time
        int64, cycles alone uint16) 20; the body frames heard (two uint32 counts, the last alive
        counter uint8) 9; fault counters uint32 each, two receive stats uint32;
        TX alive counters 4 bytes, status/cycle bookkeeping 2 int64 + uint16 + flags 8.
        """
        ram = 3 * (36 + 18 + 17) + 10 + 20 + 9 + 4 * len(FAULT_KINDS) + 4 * 2 + 4 + 16 + 2 + 8
        return {"ram": ram, "rom": 0}
