"""The receive front end (dbc.intake) and the one-check-per-frame rule of the ECU path."""

from __future__ import annotations

import pytest

import dbc
from dbc import e2e
from dbc import intake as intake_module
from dbc.codec import RawCodec, RawFrameCodec
from dbc.e2e import E2EStatus
from dbc.frame import Frame
from dbc.intake import FrameIntake, Received, RxKind

CODEC = RawCodec()
AXLE = CODEC[dbc.MSG_ACCEL_AXLE]


def _axle(counter: int, alive: int = 0) -> Frame:
    payload = AXLE.encode(CycleCounter=counter, AccAxleFront=-64, AccAxleRear=32)
    return Frame(AXLE.frame_id, e2e.protected(e2e.DATA_IDS[dbc.MSG_ACCEL_AXLE], payload, alive))


@pytest.fixture
def intake():
    return FrameIntake(CODEC, (dbc.MSG_ACCEL_AXLE, dbc.MSG_ACCEL_BODY))


def test_a_consumed_frame_is_checked_and_decoded(intake):
    f = _axle(7, alive=3)
    rx = intake(f)
    assert rx.kind is RxKind.CONSUMED and rx.frame is f and rx.can_id == 0x110 and rx.codec is AXLE
    assert rx.integrity is E2EStatus.OK
    assert (rx.fields.CycleCounter, rx.fields.AccAxleFront, rx.fields.E2E_Counter) == (7, -64, 3)


def test_a_corrupt_frame_is_still_decoded_a_short_one_is_not(intake):
    f = _axle(9)
    bad = intake(Frame(f.can_id, bytes([f.data[0] ^ 0xFF]) + f.data[1:]))
    assert bad.integrity is E2EStatus.WRONGCRC and bad.fields.CycleCounter == 9
    short = intake(Frame(f.can_id, f.data[:5]))
    assert short.kind is RxKind.CONSUMED and short.integrity is E2EStatus.WRONGLENGTH and short.fields is None
    masquerade = intake(Frame(0x111, f.data))  # an axle payload on the body ID
    assert masquerade.integrity is E2EStatus.WRONGCRC


@pytest.mark.parametrize("frame, kind", [
    (Frame(0x100, bytes(8)), RxKind.IGNORED),  # in the matrix, not consumed here
    (Frame(0x7AB, bytes(8)), RxKind.UNKNOWN_ID),
    (Frame(0x110, bytes(8), is_extended_id=True), RxKind.UNKNOWN_ID),
    (Frame(0x110, bytes(8), is_error_frame=True), RxKind.ERROR_FRAME),
    (Frame(0x110, None), RxKind.MALFORMED),
    (None, RxKind.NOT_A_FRAME),
    ("x", RxKind.NOT_A_FRAME),
    (Frame([1], b""), RxKind.NOT_A_FRAME),
])
def test_everything_else_is_classified_without_raising(intake, frame, kind):
    rx = intake(frame)
    assert rx.kind is kind and rx.integrity is None and rx.fields is None
    assert (rx.codec is CODEC[dbc.MSG_DAMPER_CMD]) == (kind is RxKind.IGNORED)


class _Spy:
    """Counts CRC computations (dbc.e2e.integrity, where the intake and E2EReceiver.check
    compute it) and raw decodes process-wide."""

    def __init__(self, monkeypatch) -> None:
        self.crc = 0
        self.decodes = 0
        check, init = e2e.integrity, RawFrameCodec.__init__

        def counting_check(*a, **kw):
            self.crc += 1
            return check(*a, **kw)

        def counting_init(codec, *a, **kw):
            init(codec, *a, **kw)
            decode = codec.decode_raw

            def counting_decode(data):
                self.decodes += 1
                return decode(data)
            codec.decode_raw = counting_decode

        monkeypatch.setattr(e2e, "integrity", counting_check)
        monkeypatch.setattr(intake_module, "integrity", counting_check)
        monkeypatch.setattr(RawFrameCodec, "__init__", counting_init)


def test_the_lockstep_ecu_checks_and_decodes_each_frame_once(monkeypatch):
    """Driver (trigger decision, cycle counter) and app (E2E receivers, values) share one record."""
    from ecu.app import EcuApp
    from ecu.config import EcuConfig
    from ecu.drive import LockstepDriver

    class Classifier:
        config = type("Cfg", (), {"sensor": "axle"})()

        def push_sample(self, acc_raw, speed):
            return None

    def protected(name, k, **values):
        c = CODEC[name]
        return Frame(c.frame_id, e2e.protected(e2e.DATA_IDS[name], c.encode(**values), k % 15))

    spy = _Spy(monkeypatch)
    app = EcuApp(EcuConfig(classifier_sensor="axle"), classifier=Classifier())
    driver = LockstepDriver(app)
    frames = []
    for k in range(30):
        if k % 10 == 0:
            frames.append(protected(dbc.MSG_VEHICLE_SPEED, k // 10, VehicleSpeed=3500))
        frames.append(protected(dbc.MSG_ACCEL_BODY, k, AccBodyFront=20, AccBodyRear=-10, AccBodyCoM=5))
        frames.append(protected(dbc.MSG_ACCEL_AXLE, k, CycleCounter=k, AccAxleFront=100, AccAxleRear=-50))
    frames.insert(5, Frame(0x100, bytes(8)))  # an ECU ID: ignored, neither checked nor decoded
    spy.crc = spy.decodes = 0
    outs = [driver.push(f) for f in frames]
    consumed = len(frames) - 1
    assert driver.steps == 30 and sum(o is not None for o in outs) == 30
    assert app.faults["crc"] == 0 and app.faults["internal"] == 0
    assert (spy.crc, spy.decodes) == (consumed, consumed)


def test_a_step_only_app_gets_frames_and_the_drivers_own_front_end():
    from ecu.drive import LockstepDriver

    class Double:
        def __init__(self) -> None:
            self.calls: list[tuple[int, list]] = []

        def step(self, t_ns, frames):
            self.calls.append((t_ns, list(frames)))
            return []

    app = Double()
    driver = LockstepDriver(app)
    body = Frame(0x111, bytes(8))
    assert driver.push(body) is None
    assert driver.push(_axle(0)) == [] and driver.push(_axle(1, alive=1)) == []
    assert [t for t, _ in app.calls] == [0, 2_000_000]
    assert app.calls[0][1] == [body, _axle(0)] and all(isinstance(f, Frame) for f in app.calls[0][1])
    assert isinstance(driver.receive(body), Received)


def test_the_lockstep_plant_checks_and_decodes_each_command_once(monkeypatch):
    """The node's wait (answers_cycle) and the app's acceptance share one record per frame."""
    from plant.app import PlantApp
    from plant.scenario import scenario_from_mapping, vehicle_params_for

    sc = scenario_from_mapping({"name": "short", "seed": 1, "mode": "lockstep", "duration_s": 0.1,
                                "road": [{"level": "B", "length_m": 50.0, "v_kmh": 40.0}]})
    spy = _Spy(monkeypatch)
    app = PlantApp(sc, vehicle_params_for(sc))
    cmd, status = CODEC[dbc.MSG_DAMPER_CMD], CODEC[dbc.MSG_ECU_STATUS]
    spy.crc = spy.decodes = 0
    n = 0
    while not app.done:
        k = app.cycle
        app.begin_cycle()
        app.integrate()
        frames = [Frame(cmd.frame_id, e2e.protected(cmd.frame_id, cmd.encode(
            CmdStatus=0, CycleEcho=k, I_Front_mA=900, I_Rear_mA=900), k % 15))]
        if k % 10 == 0:
            frames.insert(0, Frame(status.frame_id, e2e.protected(status.frame_id, status.encode(
                RoadLevel=1, SensorUsed=2, ClassifierError=30, LogGdEstimate=-4000, Beta=128, FaultBits=0),
                (k // 10) % 15)))
        received = [app.receive(f) for f in frames]
        assert [app.answers_cycle(r) for r in received] == [False] * (len(frames) - 1) + [True]
        app.end_cycle_received(received)
        n += len(frames)
    res = app.results()
    assert res["commands_applied"] == app.n_cycles and res["deadline_misses"] == 0
    assert len(res["ecu_status"]) == 5
    assert (spy.crc, spy.decodes) == (n, n)
