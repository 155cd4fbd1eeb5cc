"""EcuApp: frames in, frames out - control cycles, E2E, fault counts, failsafe, status, fuzz.

The classifier is a small test double here (the app's contract with it is
``push_sample(acc_raw | None, speed_uq8_8 | None) -> ClassifierOutput | None``, one call per
plant cycle, None for a missing sample), so the app is tested on its own.
"""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dbc
from dbc.codec import RawCodec
from dbc.e2e import DATA_IDS, check_crc, next_counter, protect
from dbc.frame import Frame
from ecu.app import EcuApp
from ecu.classifier.types import FAULT_FILLING, LEVEL_UNKNOWN, ClassifierOutput
from ecu.config import EcuConfig
from ecu.errors import ConfigError

CYCLE_NS = 2_000_000
CODEC = RawCodec()
SPEED_RAW = int(50 / 3.6 * 256)


class FakeClassifier:
    """Records its inputs; emits a level every ``hop`` pushes (FILLING before the first)."""

    def __init__(self, level: int = 3, hop: int = 250, sensor: str = "axle") -> None:
        self.level, self.hop = level, hop
        self.config = type("Cfg", (), {"sensor": sensor})()
        self.reset()

    def reset(self) -> None:
        self.pushed: list[tuple[int | None, int | None]] = []

    def push_sample(self, acc_raw, speed_uq8_8):
        self.pushed.append((acc_raw, speed_uq8_8))
        if len(self.pushed) % self.hop:
            return None
        return ClassifierOutput(level=self.level, error_q6=int(0.45 * 64), log_gd_q10=int(-3.6 * 1024),
                                first_pass_level=self.level, sensor=0, valid=True, fault_bits=0)


class FakePlant:
    """Encodes the plant's input frames with E2E protection, like plant/app/frames_out.py would."""

    def __init__(self) -> None:
        self.ctr = {n: 0 for n in (dbc.MSG_ACCEL_AXLE, dbc.MSG_ACCEL_BODY, dbc.MSG_VEHICLE_SPEED)}
        self.cycle = 0

    def frame(self, name: str, values: dict[str, int], counter: int | None = None) -> Frame:
        from tools.faults.inject import pack_unchecked  # any raw value, as a sender may put it

        c = CODEC[name]
        buf = bytearray(pack_unchecked(name, {n: values.get(n, 0) for n in c.signal_names}))
        ctr = self.ctr[name] if counter is None else counter
        protect(DATA_IDS[name], buf, ctr)
        self.ctr[name] = next_counter(ctr)
        return Frame(c.frame_id, bytes(buf))

    def cycle_frames(self, axle=(100, -50), body=(20, -10, 5), speed=True, send_body=True) -> list[Frame]:
        out = [self.frame(dbc.MSG_ACCEL_AXLE, {"CycleCounter": self.cycle & 0xFFFF,
                                                 "AccAxleFront": axle[0], "AccAxleRear": axle[1]})]
        if send_body:
            out.append(self.frame(dbc.MSG_ACCEL_BODY, {"AccBodyFront": body[0], "AccBodyRear": body[1],
                                                       "AccBodyCoM": body[2]}))
        if speed and self.cycle % 10 == 0:
            out.append(self.frame(dbc.MSG_VEHICLE_SPEED, {"VehicleSpeed": SPEED_RAW}))
        self.cycle += 1
        return out


def _app(**cfg) -> tuple[EcuApp, FakeClassifier]:
    cfg.setdefault("classifier_sensor", "axle")   # the double is a single-sensor classifier
    fake = FakeClassifier(sensor=cfg["classifier_sensor"])
    return EcuApp(EcuConfig(**cfg), classifier=fake), fake


def _decode(frame: Frame) -> dict[str, int]:
    c = CODEC.by_id(frame.can_id)
    return c.decode_raw(frame.data)._asdict()


def _cmds(frames):
    return [_decode(f) for f in frames if f.can_id == dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]]


def _run(app, plant, n, t0=0, **kw):
    sent = []
    for k in range(n):
        sent.append(app.step(t0 + k * CYCLE_NS, plant.cycle_frames(**kw)))
    return sent


def test_one_protected_command_per_cycle_echoing_the_counter() -> None:
    app, fake = _app()
    plant = FakePlant()
    sent = _run(app, plant, 300)
    cmd_id = dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]
    for k, frames in enumerate(sent):
        cmds = [f for f in frames if f.can_id == cmd_id]
        assert len(cmds) == 1
        assert check_crc(DATA_IDS[dbc.MSG_DAMPER_CMD], cmds[0].data)
        d = _decode(cmds[0])
        assert d["CycleEcho"] == k and d["E2E_Counter"] == k % 15
        assert 300 <= d["I_Front_mA"] <= 1600 and 300 <= d["I_Rear_mA"] <= 1600
    # start-up: E2E INIT on the failsafe current (STARTUP, not a fault: no failsafe bit);
    # later the law runs
    assert app.last_output.mode.name == "NORMAL" and not (_cmds(sent[-1])[0]["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE)
    first = _cmds(sent[0])[0]
    assert not first["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE
    assert first["I_Front_mA"] == app.config.failsafe_current_ma
    assert all(v == 0 for k, v in app.faults.items()), app.faults
    # the classifier got the front axle sample and the speed every cycle (once both were usable)
    assert fake.pushed[-1] == (100, SPEED_RAW) and len(fake.pushed) == 300


def test_status_and_fault_counters_every_100_ms() -> None:
    app, _ = _app()
    plant = FakePlant()
    sent = _run(app, plant, 1000)  # 2 s
    st_id, fc_id = dbc.FRAME_IDS[dbc.MSG_ECU_STATUS], dbc.FRAME_IDS[dbc.MSG_FAULT_COUNTERS]
    status = [(k, _decode(f)) for k, fr in enumerate(sent) for f in fr if f.can_id == st_id]
    counters = [f for fr in sent for f in fr if f.can_id == fc_id]
    assert [k for k, _ in status] == list(range(0, 1000, 50)) and len(counters) == 20
    assert all(check_crc(DATA_IDS[dbc.MSG_ECU_STATUS], f.data) for fr in sent for f in fr if f.can_id == st_id)
    first, last = status[0][1], status[-1][1]
    assert first["RoadLevel"] == LEVEL_UNKNOWN and first["FaultBits"] & dbc.FAULT_CLASSIFIER_NOT_READY
    assert last["RoadLevel"] == 3 and last["Beta"] == round(0.6 * 128)
    assert last["ClassifierError"] == int(0.45 * 64) and last["LogGdEstimate"] == int(-3.6 * 1024)
    assert last["SensorUsed"] == 0 and last["FaultBits"] == 0


def test_each_fault_kind_is_counted() -> None:
    app, _ = _app()
    plant = FakePlant()
    _run(app, plant, 100)
    t = 100 * CYCLE_NS
    fr = plant.cycle_frames()
    bad_crc = Frame(fr[0].can_id, bytes([fr[0].data[0] ^ 0xFF]) + fr[0].data[1:])
    out = app.step(t, [bad_crc] + fr[1:])
    assert app.faults["crc"] == 1
    d = _cmds(out)[0]
    assert d["CycleEcho"] == 100 and d["CmdStatus"] & dbc.CMD_STATUS_INPUTS_DEGRADED  # still answered
    fr = plant.cycle_frames()
    app.step(t + CYCLE_NS, fr)
    app.step(t + 2 * CYCLE_NS, fr)  # the same frames again: repeated counters
    assert app.faults["counter"] >= 1
    app.step(t + 3 * CYCLE_NS, [Frame(0x110, b"\x00" * 5), Frame(0x7AB, b"\x01\x02"),
                                 Frame(0x110, b"\x00" * 8, is_extended_id=True),
                                 Frame(0, b"", is_error_frame=True), Frame(0x310, b"\x00" * 8)])
    assert app.faults["wrong_length"] == 1 and app.faults["unknown_id"] == 2 and app.faults["error_frames"] == 1
    _run(app, plant, 20, t0=t + 4 * CYCLE_NS)  # the E2E window forgets the errors (VALID again)
    out = app.step(t + 24 * CYCLE_NS, plant.cycle_frames(axle=(-32768, 0)))  # outside the DBC range
    assert app.faults["out_of_range"] == 1
    assert _cmds(out)[0]["CmdStatus"] & dbc.CMD_STATUS_INPUTS_DEGRADED
    assert app.faults["internal"] == 0
    out = app.step(t + 100 * CYCLE_NS, plant.cycle_frames())
    fc = [_decode(f) for f in out if f.can_id == dbc.FRAME_IDS[dbc.MSG_FAULT_COUNTERS]]
    assert fc and fc[0]["CrcErrors"] == 1 and fc[0]["LengthErrors"] == 1 and fc[0]["UnknownIds"] == 2
    assert fc[0]["OutOfRange"] == 1 and fc[0]["CounterErrors"] >= 1


def test_plausibility_is_the_dbc_range_so_a_sensor_at_its_rails_is_legal() -> None:
    """AccAxle is Q9.6 (LSB 2^-6 m/s^2): 300 m/s^2 and the rails (+-32767 raw, +-511.98 m/s^2,
    where a wheel-carrier sensor saturates on a rough road) are legal samples; only values
    outside the DBC's range (raw -32768) are out of range."""
    from dbc.signals import signal_spec

    app, fake = _app()
    plant = FakePlant()
    _run(app, plant, 30)
    spec = signal_spec(dbc.MSG_ACCEL_AXLE, "AccAxleFront")
    assert (spec.raw_min, spec.raw_max) == (-32767, 32767)
    rough = int(300.0 * 64)
    out = app.step(30 * CYCLE_NS, plant.cycle_frames(axle=(rough, -rough)))
    assert app.faults["out_of_range"] == 0 and not _cmds(out)[0]["CmdStatus"] & dbc.CMD_STATUS_INPUTS_DEGRADED
    assert fake.pushed[-1][0] == rough  # the classifier got it unchanged
    for k, axle in enumerate(((32767, -32767), (-32767, 32767))):  # at the rails: still valid
        out = app.step((31 + k) * CYCLE_NS, plant.cycle_frames(axle=axle, body=(32767, -32767, 32767)))
        assert not _cmds(out)[0]["CmdStatus"] & dbc.CMD_STATUS_INPUTS_DEGRADED
    assert app.faults["out_of_range"] == 0
    # outside the DBC range: raw -32768, a frame no sensor sends
    out = app.step(33 * CYCLE_NS, plant.cycle_frames(axle=(0, -32768)))
    assert app.faults["out_of_range"] == 1 and _cmds(out)[0]["CmdStatus"] & dbc.CMD_STATUS_INPUTS_DEGRADED


def test_stale_body_frames_hold_then_failsafe_then_recover() -> None:
    app, _ = _app()
    plant = FakePlant()
    _run(app, plant, 200)
    normal = _cmds(app.step(200 * CYCLE_NS, plant.cycle_frames()))[0]
    assert not normal["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE
    sent = _run(app, plant, 200, t0=201 * CYCLE_NS, send_body=False)
    cmds = [_cmds(s)[0] for s in sent]
    # a body sample one cycle old is still paired (realtime jitter); two cycles old is not
    assert not cmds[0]["CmdStatus"] & dbc.CMD_STATUS_INPUTS_DEGRADED
    assert cmds[1]["CmdStatus"] & dbc.CMD_STATUS_INPUTS_DEGRADED and not cmds[1]["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE
    assert cmds[1]["I_Front_mA"] == cmds[0]["I_Front_mA"]  # held
    assert all(c["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE for c in cmds[20:])
    assert cmds[-1]["I_Front_mA"] == cmds[-1]["I_Rear_mA"] == 800
    assert app.faults["timeout"] >= 1
    sent = _run(app, plant, 200, t0=401 * CYCLE_NS)
    assert not _cmds(sent[-1])[0]["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE
    assert app.last_output.mode.name == "NORMAL"


def test_missing_axle_frames_failsafe_runs_on_time() -> None:
    app, fake = _app()
    plant = FakePlant()
    _run(app, plant, 200)
    n_pushed = len(fake.pushed)
    outs = []
    for k in range(300):  # only speed frames keep coming, the node still calls step
        t = (200 + k) * CYCLE_NS
        outs.append(app.step(t, [plant.frame(dbc.MSG_VEHICLE_SPEED, {"VehicleSpeed": SPEED_RAW})] if k % 10 == 0 else []))
    cmds = [c for o in outs for c in _cmds(o)]
    assert len(cmds) >= 290  # one per missed cycle, from the app's own timing
    assert cmds[-1]["I_Front_mA"] == 800 and cmds[-1]["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE
    # each of the app's own cycles stands for the next plant cycle: no CycleEcho twice (a call
    # that runs two sends the newer one only)
    echoes = [c["CycleEcho"] for c in cmds]
    assert echoes == sorted(set(echoes)) and echoes[0] >= 200 and echoes[-1] - echoes[0] < 310
    assert len(fake.pushed) > n_pushed and fake.pushed[-1][0] is None  # classifier told of the gap


def test_body_sensor_choice_feeds_the_centre_of_mass() -> None:
    app, fake = _app(classifier_sensor="body")
    _run(app, FakePlant(), 40, body=(20, -10, 77))  # the speed frame (20 ms) is VALID from its 3rd
    assert fake.pushed[-1] == (77, SPEED_RAW)
    with pytest.raises(ConfigError, match="classifier_sensor"):
        EcuApp(EcuConfig(classifier_sensor="body"), classifier=FakeClassifier(sensor="axle"))


def test_reset_gives_the_same_frames() -> None:
    app, _ = _app()
    a = _run(app, FakePlant(), 120)
    app.reset()
    b = _run(app, FakePlant(), 120)
    assert a == b


def test_level_from_classifier_sets_beta_and_unknown_bit() -> None:
    app, fake = _app()
    fake.level, fake.hop = 5, 100
    sent = _run(app, FakePlant(), 300)
    assert _cmds(sent[50])[0]["CmdStatus"] & dbc.CMD_STATUS_LEVEL_UNKNOWN
    assert not _cmds(sent[-1])[0]["CmdStatus"] & dbc.CMD_STATUS_LEVEL_UNKNOWN
    assert app.last_output.beta_q15 == round(0.3 * 32768)


frames_st = st.builds(
    Frame,
    can_id=st.one_of(st.sampled_from(sorted(dbc.FRAME_IDS.values())), st.integers(0, 0x7FF),
                     st.integers(-5, 1 << 30)),
    data=st.binary(min_size=0, max_size=12),
    is_extended_id=st.booleans(),
    is_error_frame=st.booleans(),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.lists(frames_st, max_size=6), min_size=1, max_size=40), st.integers(0, 3))
def test_random_frames_never_break_the_app(batches, mix) -> None:
    app, _ = _app()
    plant = FakePlant()
    t = 0
    for k, batch in enumerate(batches):
        frames = list(batch) + (plant.cycle_frames() if k % 4 < mix else [])
        out = app.step(t, frames)
        for f in out:
            assert isinstance(f, Frame) and len(f.data) == CODEC.by_id(f.can_id).length
            assert check_crc(f.can_id, f.data)
        t += CYCLE_NS * (1 + k % 3)
    assert app.faults["internal"] == 0
    # non-Frame junk and odd timestamps do not raise either
    app.step(t + 1, [None, 42, "x", Frame(0x110, None)])  # type: ignore[list-item]
    assert app.faults["internal"] == 0


def test_classifier_exception_is_contained() -> None:
    class Broken(FakeClassifier):
        def push_sample(self, acc_raw, speed):
            raise RuntimeError("boom")

    app = EcuApp(EcuConfig(classifier_sensor="axle"), classifier=Broken())
    out = app.step(0, FakePlant().cycle_frames())
    assert app.faults["internal"] == 1 and isinstance(out, list)


def test_with_the_real_integer_classifier() -> None:
    """The app drives RoadClassifierQ (flat H tables: the content does not matter here)."""
    import numpy as np

    from ecu.classifier.calib import assemble_tables
    from ecu.classifier.config import ClassifierConfig, band_plan
    from ecu.classifier.classifiers import RoadClassifierQ

    ccfg = ClassifierConfig()
    h = {("axle", b.index, lvl): np.zeros(b.bin_hi - b.bin_lo + 1) for b in band_plan(ccfg) for lvl in range(8)}
    tables = assemble_tables({"axle": ccfg}, h, {}, {})
    app = EcuApp(EcuConfig(classifier_sensor="axle"), tables)
    assert isinstance(app.classifier, RoadClassifierQ)
    plant = FakePlant()
    rng = np.random.default_rng(4)
    outs = []
    for k in range(5500):  # k_min = 3 segments of 512 at D = 4: ~4100 cycles to the first estimate
        a = rng.integers(-800, 800, 2)
        b = rng.integers(-200, 200, 3)
        outs.append(app.step(k * CYCLE_NS, plant.cycle_frames(axle=(int(a[0]), int(a[1])),
                                                             body=tuple(int(x) for x in b))))
    assert app.faults["internal"] == 0
    assert app.last_classifier is not None and app.last_classifier.valid
    st = [_decode(f) for o in outs for f in o if f.can_id == dbc.FRAME_IDS[dbc.MSG_ECU_STATUS]]
    assert st[-1]["RoadLevel"] == app.last_classifier.level
    assert st[-1]["LogGdEstimate"] == app.last_classifier.log_gd_q10


def test_time_going_backwards_keeps_commands_and_status_flowing() -> None:
    app, _ = _app()
    plant = FakePlant()
    _run(app, plant, 300, t0=10_000 * CYCLE_NS)
    sent = _run(app, plant, 300)  # the clock restarted from 0
    assert all(len(_cmds(s)) == 1 for s in sent)
    st_id = dbc.FRAME_IDS[dbc.MSG_ECU_STATUS]
    assert sum(f.can_id == st_id for s in sent for f in s) >= 5
    assert app.faults["internal"] == 0


def test_lockstep_with_the_plant_app_no_bus() -> None:
    """PlantApp and EcuApp exchanging frames directly (lockstep, no bus), packaged tables:
    every cycle answered and applied, no faults, class C found, comfort better than passive."""
    from ecu.classifier.tables import load_transfer_tables
    from plant.app import PlantApp
    from plant.scenario import scenario_from_mapping, vehicle_params_for

    sc = scenario_from_mapping({"name": "C 50", "seed": 3, "mode": "lockstep",
                                "road": [{"level": "C", "length_m": 400.0, "v_kmh": 50.0}],
                                "sensors": {"sigma_mps2": 0.05, "bias_mps2": 0.0}})
    params = vehicle_params_for(sc)
    plant = PlantApp(sc, params)
    ecu = EcuApp(EcuConfig(), load_transfer_tables())
    back: list[Frame] = []
    for k in range(plant.n_cycles):
        back = ecu.step(k * plant.cycle_ns, plant.step(k * plant.cycle_ns, back))
    r = plant.results()
    assert r["deadline_misses"] == 0 and r["missing_commands_after_first"] == 0
    assert r["commands_applied"] == plant.n_cycles - 1
    assert all(v == 0 for v in ecu.faults.values()), ecu.faults
    # failsafe only at start-up (E2E INIT + recover_cycles)
    assert r["ecu_failsafe_cycles"] <= EcuConfig().recover_cycles + 5
    assert ecu.level == 2 and ecu.last_classifier.valid
    passive = PlantApp(sc, params, fixed_current_a=0.95, emit_frames=False)
    for k in range(passive.n_cycles):
        passive.step(k * passive.cycle_ns, [])
    # beta is 0.6 until C is confirmed (~12 s of the 29 s), so the gain is below the 0.2 of a
    # fixed beta = 1 (test_closed_loop_comfort)
    assert r["comfort"]["jacc"] < 0.9 * passive.comfort()["jacc"]


# ----------------------------------------------- gaps (docs/model.md#gaps-and-faults)
def test_lost_axle_frames_reach_the_classifier_as_missing_samples() -> None:
    """One classifier sample per plant cycle: lost frames (CycleCounter jump) become None."""
    app, fake = _app()
    plant = FakePlant()
    _run(app, plant, 100)
    n0 = len(fake.pushed)
    plant.cycle += 2                       # cycles 100 and 101 lost on the bus
    _run(app, plant, 5, t0=102 * CYCLE_NS)
    got = fake.pushed[n0:]
    assert [a for a, _s in got] == [None, None, 100, 100, 100, 100, 100]


def test_a_late_axle_frame_after_a_catch_up_cycle_is_not_answered_twice() -> None:
    """The catch-up cycle answered cycle 100 (it stands for it): the late frame of 100 is refused
    (late, not a fault), 101 is answered once; every CycleEcho once, the classifier fed once."""
    app, fake = _app()
    plant = FakePlant()
    _run(app, plant, 100)
    n0 = len(fake.pushed)
    late = plant.cycle_frames(axle=(7, 7))          # cycle 100, delivered 1.5 cycles late
    assert [c["CycleEcho"] for c in _cmds(app.step(100 * CYCLE_NS + CYCLE_NS // 2, []))] == [100]
    more = plant.cycle_frames(axle=(9, 9))          # cycle 101
    assert [c["CycleEcho"] for c in _cmds(app.step(101 * CYCLE_NS + CYCLE_NS // 2, late + more))] == [101]
    assert [a for a, _s in fake.pushed[n0:]] == [None, 9]
    assert app.rx_stats["late_frames"] == 1 and app.faults["stale_cycle"] == 0


def test_each_trigger_uses_its_own_axle_values() -> None:
    app, fake = _app()
    plant = FakePlant()
    _run(app, plant, 100)
    n0 = len(fake.pushed)
    frames = plant.cycle_frames(axle=(11, 0)) + plant.cycle_frames(axle=(22, 0))
    app.step(101 * CYCLE_NS, frames)
    assert [a for a, _s in fake.pushed[n0:]] == [11, 22]


def test_a_reused_body_frame_is_a_missing_sample_for_the_body_classifier() -> None:
    app, fake = _app(classifier_sensor="body")
    plant = FakePlant()
    _run(app, plant, 100)
    n0 = len(fake.pushed)
    _run(app, plant, 1, t0=100 * CYCLE_NS, send_body=False)   # controller reuses the old frame
    _run(app, plant, 1, t0=101 * CYCLE_NS)
    assert [a for a, _s in fake.pushed[n0:]] == [None, 5]
    assert app.last_output.mode.name == "NORMAL"


def test_realtime_like_dropouts_still_classify() -> None:
    """Single gaps do not restart a window (docs/model.md#gaps-and-faults), with the real
    classifier: 1 % of the axle frames lost, isolated -> windows complete."""
    import numpy as np

    from ecu.classifier.calib import assemble_tables
    from ecu.classifier.config import ClassifierConfig, band_plan

    ccfg = ClassifierConfig()
    h = {("axle", b.index, lvl): np.zeros(b.bin_hi - b.bin_lo + 1) for b in band_plan(ccfg) for lvl in range(8)}
    app = EcuApp(EcuConfig(classifier_sensor="axle"), assemble_tables({"axle": ccfg}, h, {}, {}))
    plant = FakePlant()
    rng = np.random.default_rng(5)
    for k in range(5500):
        a = rng.integers(-800, 800, 2)
        frames = plant.cycle_frames(axle=(int(a[0]), int(a[1])))
        if k % 97 == 50:
            frames = [f for f in frames if f.can_id != dbc.FRAME_IDS[dbc.MSG_ACCEL_AXLE]]
        app.step(k * CYCLE_NS, frames)
    assert app.faults["internal"] == 0
    assert app.classifier.hold.outages == 0 and app.classifier.hold.held_total == sum(k % 97 == 50 for k in range(5500))
    assert app.last_classifier is not None and app.last_classifier.valid


def test_fused_classifier_in_lockstep_with_the_plant_app() -> None:
    """classifier_sensor = "fused": both classifiers, class C found, SensorUsed 2 on ECU_Status."""
    from ecu.classifier.fused import FusedClassifier
    from ecu.classifier.tables import load_transfer_tables
    from plant.app import PlantApp
    from plant.scenario import scenario_from_mapping, vehicle_params_for

    sc = scenario_from_mapping({"name": "C 50", "seed": 3, "mode": "lockstep",
                                "road": [{"level": "C", "length_m": 400.0, "v_kmh": 50.0}],
                                "sensors": {"sigma_mps2": 0.05, "bias_mps2": 0.0}})
    plant = PlantApp(sc, vehicle_params_for(sc))
    ecu = EcuApp(EcuConfig(classifier_sensor="fused"), load_transfer_tables())
    assert isinstance(ecu.classifier, FusedClassifier)
    back: list[Frame] = []
    status = []
    for k in range(plant.n_cycles):
        back = ecu.step(k * plant.cycle_ns, plant.step(k * plant.cycle_ns, back))
        status += [_decode(f) for f in back if f.can_id == dbc.FRAME_IDS[dbc.MSG_ECU_STATUS]]
    assert all(v == 0 for v in ecu.faults.values()), ecu.faults
    assert ecu.level == 2 and ecu.last_classifier.valid and ecu.last_classifier.sensor == 2
    assert {s["SensorUsed"] for s in status} == {2} and status[-1]["RoadLevel"] == 2
    used = ecu.classifier.used_counts
    assert used["both"] > used["axle"] + used["body"]


def _corrupt(frames: list[Frame], flip: int) -> list[Frame]:
    """Copies of the axle and body frames with the CRC byte XOR ``flip`` (as fuzz crc_storm)."""
    ids = (dbc.FRAME_IDS[dbc.MSG_ACCEL_AXLE], dbc.FRAME_IDS[dbc.MSG_ACCEL_BODY])
    return [Frame(f.can_id, bytes([f.data[0] ^ flip]) + f.data[1:]) for f in frames if f.can_id in ids]


def test_crc_storm_runs_one_cycle_and_one_command_per_plant_cycle() -> None:
    # At most one control cycle and one command per plant cycle (docs/design.md#cycle):
    # two corrupted copies of each axle frame, in the same step as the real frame
    # (before and after it) and in a step of their own, must not run extra cycles
    app, _ = _app()
    plant = FakePlant()
    _run(app, plant, 150, axle=(0, 0), body=(0, 0, 0))  # at rest: the soft end, 1600 mA
    cycles0 = app.cycles
    t = 150 * CYCLE_NS
    n_cmds, currents = [], []
    for k in range(60):
        fr = plant.cycle_frames(axle=(0, 0), body=(0, 0, 0))
        bad = _corrupt(fr, 0x5A) + _corrupt(fr, 0x6B)
        batch = (bad + fr) if k % 2 else (fr + bad)
        out = app.step(t + k * CYCLE_NS, batch)
        out += app.step(t + k * CYCLE_NS + CYCLE_NS // 2, _corrupt(fr, 0x7C))  # late copy
        cmds = _cmds(out)
        n_cmds.append(len(cmds))
        currents.append(cmds[0]["I_Front_mA"])
        assert [c["CycleEcho"] for c in cmds] == [(150 + k) & 0xFFFF]
    assert n_cmds == [1] * 60 and app.cycles - cycles0 == 60
    assert app.faults["crc"] == 60 * 2 * 2 + 60 * 2 and app.faults["internal"] == 0
    # the storm makes the E2E window invalid: failsafe, ramping at its rate per plant cycle
    cfg = app.config
    assert app.last_output.failsafe_active and currents[0] == cfg.current_max_ma
    step = max(cfg.slew_ma_per_cycle, cfg.failsafe_ramp_ma_per_cycle)
    assert all(abs(a - b) <= step for a, b in zip(currents, currents[1:]))
    ramp = [a - b for a, b in zip(currents, currents[1:]) if b != a]
    assert ramp and all(abs(d) == cfg.failsafe_ramp_ma_per_cycle for d in ramp[1:-1])


def test_only_corrupt_frames_run_one_no_sample_cycle_per_step() -> None:
    # every axle frame corrupt, three copies each: one no-sample cycle per plant cycle, so the
    # failsafe ramp advances by its configured rate once per real cycle
    app, _ = _app(failsafe_hold_ns=0, failsafe_ramp_ma_per_cycle=10)
    plant = FakePlant()
    _run(app, plant, 50)
    i0 = app.last_output.i_front_ma
    t = 50 * CYCLE_NS
    for k in range(20):
        fr = plant.cycle_frames()
        out = app.step(t + k * CYCLE_NS, _corrupt(fr, 0x5A) + _corrupt(fr, 0x6B) + _corrupt(fr, 0x11))
        cmds = _cmds(out)
        assert [c["CycleEcho"] for c in cmds] == [(50 + k) & 0xFFFF]
        assert cmds[0]["CmdStatus"] & dbc.CMD_STATUS_INPUTS_DEGRADED
    expect = max(EcuConfig().failsafe_current_ma, i0 - 10 * 20) if i0 > 800 else min(800, i0 + 200)
    assert app.last_output.i_front_ma == expect


def test_a_clean_start_reports_no_failsafe() -> None:
    # start-up (E2E window not valid yet) commands the failsafe current without the
    # failsafe bit; a later loss of the axle frames is a fault and sets it
    app, _ = _app()
    plant = FakePlant()
    sent = _run(app, plant, 200)
    cmds = [c for fr in sent for c in _cmds(fr)]
    assert cmds[0]["I_Front_mA"] == app.config.failsafe_current_ma
    assert not any(c["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE for c in cmds)
    status = [_decode(f) for fr in sent for f in fr if f.can_id == dbc.FRAME_IDS[dbc.MSG_ECU_STATUS]]
    assert status and not any(s["FaultBits"] & dbc.FAULT_FAILSAFE for s in status)
    assert app.last_output.mode.name == "NORMAL"
    t = 200 * CYCLE_NS
    out = [app.step(t + k * CYCLE_NS, [f for f in plant.cycle_frames() if f.can_id != 0x110]) for k in range(100)]
    assert any(c["CmdStatus"] & dbc.CMD_STATUS_FAILSAFE for fr in out for c in _cmds(fr))


def test_a_stale_valid_copy_of_an_answered_cycle_runs_no_cycle() -> None:
    # a CRC-correct copy of an older cycle (as cdc-sil fuzz out_of_range/stale injections)
    # fails the E2E sequence check: it is a cycle already answered, not a new one
    app, _ = _app()
    plant = FakePlant()
    _run(app, plant, 140)
    stale = plant.cycle_frames()[0]  # cycle 140
    _run(app, plant, 15, t0=141 * CYCLE_NS)
    t = 156 * CYCLE_NS
    for k, batch in enumerate(([stale] + plant.cycle_frames(), plant.cycle_frames() + [stale])):
        cmds = _cmds(app.step(t + k * CYCLE_NS, batch))
        assert [c["CycleEcho"] for c in cmds] == [156 + k]
    assert _cmds(app.step(t + 2 * CYCLE_NS, [stale])) == []  # alone, within the grace time
    assert app.faults["counter"] >= 1 and app.faults["internal"] == 0
