"""Plant and ECU nodes wired on python-can's in-process ``virtual`` bus, and the plant app's
cycle semantics: lockstep determinism, one cycle of transport delay, valve lag, command
timeout (hold, then the plant's default current), E2E rejection, peer loss on both sides.

The ECU here is a test double (:class:`EchoEcu`): it answers every cycle with a command that
echoes the cycle counter and a current that is a known function of it, and sends ECU_Status
every 50 cycles, so every property of the nodes can be checked without the real ECU logic.
"""

from __future__ import annotations

import math
import signal
import threading
import uuid

import can
import numpy as np
import pytest

from dbc import FRAME_IDS, MSG_ACCEL_AXLE, MSG_DAMPER_CMD, MSG_ECU_STATUS
from dbc import e2e
from dbc.codec import RawCodec
from dbc.frame import Frame
from ecu.node import CycleClock, EcuNode
from plant.app import PlantApp
from plant.node import PlantNode
from plant.scenario import scenario_from_mapping, vehicle_params_for
from plant.sensors import axle_config, measure, raw_counts

from waits import wait_until

CODEC = RawCodec()
AXLE = CODEC[MSG_ACCEL_AXLE]
CMD = CODEC[MSG_DAMPER_CMD]
STATUS = CODEC[MSG_ECU_STATUS]


def scenario(duration_s: float = 1.0, tau_s: float = 0.012, timeout_s: float = 0.1, seed: int = 3,
             mode: str = "lockstep"):
    return scenario_from_mapping({
        "seed": seed, "mode": mode, "duration_s": duration_s,
        "road": [{"level": "C", "length_m": 60.0}, {"level": "E", "length_m": 60.0}],
        "speed": {"v_kmh": 72.0},
        "plant": {"valve_tau_s": tau_s, "command_timeout_s": timeout_s, "default_current_a": 0.95},
    })


def make_app(**kw) -> PlantApp:
    mode = kw.pop("app_mode", None)
    sc = scenario(**kw)
    return PlantApp(sc, vehicle_params_for(sc), mode=mode)


def current_ma_for(counter: int) -> int:
    """The double's command: a deterministic sawtooth inside the damper range."""
    return 300 + (counter * 37) % 1300


class EchoEcu:
    """ECU test double: one command per PLANT_AccelAxle, ECU_Status every 50 cycles."""

    def __init__(self, silent_from: int | None = None) -> None:
        self.n = 0
        self.cnt = {MSG_DAMPER_CMD: 0, MSG_ECU_STATUS: 0}
        self.inputs: list[tuple[int, tuple[Frame, ...]]] = []
        self.silent_from = silent_from

    def _protect(self, name: str, payload: bytes) -> Frame:
        c = self.cnt[name]
        self.cnt[name] = e2e.next_counter(c)
        return Frame(FRAME_IDS[name], e2e.protected(e2e.DATA_IDS[name], payload, c))

    def step(self, t_ns: int, frames):
        self.inputs.append((t_ns, tuple(frames)))
        axle = [f for f in frames if f.can_id == AXLE.frame_id and len(f.data) == 8]
        out = []
        if not axle:
            return out
        counter = AXLE.decode_raw(axle[-1].data).CycleCounter
        if self.silent_from is not None and counter >= self.silent_from:
            return out
        i_ma = current_ma_for(counter)
        # the command first on purpose: the node must reorder it behind the status
        out.append(self._protect(MSG_DAMPER_CMD, CMD.encode(CmdStatus=0, CycleEcho=counter, I_Front_mA=i_ma,
                                                            I_Rear_mA=i_ma)))
        if self.n % 50 == 0:
            out.append(self._protect(MSG_ECU_STATUS, STATUS.encode(
                RoadLevel=2, SensorUsed=0, ClassifierError=64, LogGdEstimate=-3600, Beta=128, FaultBits=0)))
        self.n += 1
        return out


def cmd_frame(echo: int, i_front_ma: int, i_rear_ma: int, counter: int) -> Frame:
    payload = CMD.encode(CmdStatus=0, CycleEcho=echo, I_Front_mA=i_front_ma, I_Rear_mA=i_rear_ma)
    return Frame(FRAME_IDS[MSG_DAMPER_CMD], e2e.protected(e2e.DATA_IDS[MSG_DAMPER_CMD], payload, counter))


def virtual(channel: str):
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False, ignore_config=True)


class Recorder:
    """Wraps a bus and records every frame sent through it, in order."""

    def __init__(self, bus) -> None:
        self._bus = bus
        self.sent: list[tuple[int, bytes]] = []

    def send(self, msg, timeout=None):
        self.sent.append((msg.arbitration_id, bytes(msg.data)))
        self._bus.send(msg, timeout)

    def recv(self, timeout=None):
        return self._bus.recv(timeout)

    def shutdown(self):
        self._bus.shutdown()


def run_pair(app: PlantApp, ecu, *, plant_kw=None, ecu_kw=None):
    """Plant node (this thread) and ECU node (a thread) on a fresh virtual channel."""
    ch = f"sil-{uuid.uuid4().hex}"
    pbus, ebus = Recorder(virtual(ch)), Recorder(virtual(ch))
    enode = EcuNode(ebus, ecu, mode=app.mode, **(ecu_kw or {}))
    th = threading.Thread(target=enode.run, daemon=True)
    th.start()
    try:
        pnode = PlantNode(pbus, app, **(plant_kw or {}))
        pstats = pnode.run()
    finally:
        enode.stop.signum = signal.SIGTERM
        th.join(5.0)
        pbus.shutdown()
        ebus.shutdown()
    assert not th.is_alive()
    return pstats, enode.stats(), pbus.sent, ebus.sent


# -- lockstep on the virtual bus ---------------------------------------------------------------

def test_lockstep_two_runs_identical_and_complete() -> None:
    runs = [run_pair(make_app(duration_s=1.0), EchoEcu()) for _ in range(2)]
    (p1, e1, ps1, es1), (p2, e2_, ps2, es2) = runs
    assert ps1 == ps2 and es1 == es2
    assert p1["app"]["comfort"] == p2["app"]["comfort"]
    n = 500
    assert p1["complete"] and p1["app"]["cycles"] == n
    assert p1["app"]["deadline_misses"] == 0
    assert p1["app"]["commands_applied"] == n
    assert p1["frames_sent_bus"] == {"PLANT_AccelAxle": n, "PLANT_AccelBody": n, "PLANT_Truth": n // 50,
                                     "PLANT_RxCounters": n // 50,
                                     "PLANT_VehicleSpeed": n // 10}
    assert e1["steps"] == n and e1["frames_received_bus"]["PLANT_AccelAxle"] == n
    # the ECU sent its status before the command in the cycles that have both
    ids = [i for i, _ in es1]
    for k, i in enumerate(ids):
        if i == FRAME_IDS[MSG_ECU_STATUS]:
            assert ids[k + 1] == FRAME_IDS[MSG_DAMPER_CMD]
    # the plant's group of a cycle ends with AccelAxle, whose counter runs 0..n-1
    axle = [AXLE.decode_raw(d).CycleCounter for i, d in ps1 if i == AXLE.frame_id]
    assert axle == list(range(n))
    assert ps1[-1][0] == AXLE.frame_id
    # lockstep time of the ECU is the plant's simulated time
    assert e1["sim_time_s"] == pytest.approx((n - 1) * 0.002)
    assert p1["timing_us"]["round_trip"]["count"] == n  # the last cycle waits for its command too


def test_lockstep_commands_apply_one_cycle_late_over_the_bus() -> None:
    app = make_app(duration_s=0.2, tau_s=0.0)
    run_pair(app, EchoEcu())
    tr = app.trace()
    # target during cycle k is the command computed for cycle k-1 (default before the first)
    expect = [0.95] + [current_ma_for(k) / 1000.0 for k in range(app.n_cycles - 1)]
    assert np.allclose(tr["target_front_a"], expect, atol=1e-6)


# -- app semantics without a bus ---------------------------------------------------------------

def drive(app: PlantApp, commands) -> None:
    """commands(k) -> (front_ma, rear_ma) or None, applied as the answer to cycle k."""
    c = 0
    while not app.done:
        k = app.cycle
        app.begin_cycle()
        app.integrate()
        cmd = commands(k)
        frames = []
        if cmd is not None:
            frames.append(cmd_frame(k, cmd[0], cmd[1], c))
            c = e2e.next_counter(c)
        app.end_cycle(frames)


def test_one_cycle_transport_delay_ideal_valve() -> None:
    app = make_app(duration_s=0.1, tau_s=0.0)
    drive(app, lambda k: (1600, 300) if k >= 10 else (300, 1600))
    tr = app.trace()
    # the valve current at the start of cycle k is the target of cycle k-1 (ideal valve)
    assert tr["target_front_a"][10] == pytest.approx(0.3)
    assert tr["target_front_a"][11] == pytest.approx(1.6)
    assert tr["target_rear_a"][11] == pytest.approx(0.3)
    assert tr["i_front_a"][11] == pytest.approx(0.3) and tr["i_front_a"][12] == pytest.approx(1.6)


def test_valve_lag_is_first_order_with_tau() -> None:
    tau = 0.012
    app = make_app(duration_s=0.2, tau_s=tau)
    drive(app, lambda k: (300, 300) if k < 20 else (1600, 1600))
    tr = app.trace()
    # from t = 21 cycles (0.042 s) the target is 1.6 A; start value is what the lag reached
    k0 = 21
    i0 = tr["i_front_a"][k0]
    for k in range(k0, app.n_cycles):
        t = (k - k0) * 0.002
        want = 1.6 + (i0 - 1.6) * math.exp(-t / tau)
        assert tr["i_front_a"][k] == pytest.approx(want, abs=2e-6)
    assert tr["i_front_a"][k0 + 6] == pytest.approx(1.6 + (i0 - 1.6) * math.exp(-1.0), abs=1e-5)


def test_missing_commands_hold_then_default_then_recover() -> None:
    app = make_app(duration_s=0.6, tau_s=0.0, timeout_s=0.1)
    # commands until cycle 49, none for 100 cycles, then again
    drive(app, lambda k: (1500, 400) if k < 50 or k >= 150 else None)
    tr = app.trace()
    res = app.results()
    assert tr["target_front_a"][50] == pytest.approx(1.5)  # cycle 49's command
    # held for the timeout (50 cycles = 0.1 s after the last command at cycle 49) ...
    assert np.allclose(tr["target_front_a"][51:99], 1.5)
    assert np.allclose(tr["target_rear_a"][51:99], 0.4)
    # ... then the plant's default current until the commands return
    assert np.allclose(tr["target_front_a"][100:151], 0.95)
    assert tr["target_front_a"][151] == pytest.approx(1.5)
    assert res["deadline_misses"] == 100
    kinds = [e["event"] for e in res["events"]]
    assert kinds == ["command_timeout", "commands_resumed"]
    assert res["events"][0]["t_s"] == pytest.approx(0.198)


def test_corrupt_stale_and_out_of_range_commands() -> None:
    app = make_app(duration_s=0.02, tau_s=0.0)
    good = cmd_frame(0, 1000, 1000, 0)
    bad = Frame(good.can_id, bytes([good.data[0] ^ 0xFF]) + good.data[1:])
    app.begin_cycle(); app.integrate(); app.end_cycle([bad])
    assert app.targets_a == (0.95, 0.95)
    app.begin_cycle(); app.integrate(); app.end_cycle([cmd_frame(0, 1000, 1000, 1)])  # echoes cycle 0
    assert app.targets_a == (0.95, 0.95)
    app.begin_cycle(); app.integrate(); app.end_cycle([cmd_frame(2, 2500, 0, 2)])
    assert app.targets_a == (0.95, 0.95)  # refused, not clipped: the last current holds
    app.begin_cycle(); app.integrate(); app.end_cycle([cmd_frame(3, 1200, 1100, 3)])
    assert app.targets_a == pytest.approx((1.2, 1.1))
    r = app.results()
    assert r["faults"]["e2e"]["wrongcrc"] == 1
    assert r["stale_commands"] == 1 and r["out_of_range_commands"] == 1
    assert r["deadline_misses"] == 3 and r["commands_applied"] == 1


def test_realtime_app_applies_late_commands() -> None:
    app = make_app(duration_s=0.02, tau_s=0.0, app_mode="realtime")
    app.begin_cycle(); app.integrate(); app.end_cycle([])
    app.begin_cycle(); app.integrate(); app.end_cycle([cmd_frame(0, 1200, 1200, 0)])  # one cycle late
    assert app.targets_a == pytest.approx((1.2, 1.2))
    assert app.results()["late_commands"] == 1


def test_step_equals_split_cycle_and_reset_reproduces() -> None:
    a, b = make_app(duration_s=0.1), make_app(duration_s=0.1)
    out_a, out_b = [], []
    prev: list[Frame] = []
    for k in range(a.n_cycles):
        out_a.append(a.step(k * a.cycle_ns, prev))
        prev = [cmd_frame(k, 700, 900, k % 15)]
    c = 0
    while not b.done:
        out_b.append(b.begin_cycle())
        b.integrate()
        b.end_cycle([cmd_frame(b.cycle, 700, 900, c)])
        c = e2e.next_counter(c)
    assert out_a == out_b
    b.reset()
    assert b.begin_cycle() == out_b[0]
    a.reset()
    assert a.step(0, []) == out_a[0]
    with pytest.raises(ValueError, match="next cycle"):
        a.step(0, [])


def test_sensor_frames_match_the_sensors_module() -> None:
    # the app's scalar fast path against plant.sensors.measure with the same noise draw
    app = make_app(duration_s=0.1)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([app.scenario.seed, 0x5E4])))
    xi = rng.standard_normal((app.n_cycles, 5))
    cfg = axle_config(0.05, 0.0)
    for k in range(20):
        s = app._sample
        frames = app.begin_cycle()
        axle = AXLE.decode_raw(frames[-1].data)
        ref = raw_counts(measure(np.array([s.acc_y1_mps2]) + 0.05 * xi[k, 0], axle_config(0.0, 0.0), None), cfg)
        assert axle.AccAxleFront == int(ref[0])
        app.integrate()
        app.end_cycle([])


# -- peer loss -------------------------------------------------------------------------------

def test_plant_detects_lost_ecu_and_recovers() -> None:
    app = make_app(duration_s=0.6, timeout_s=0.05)

    class FlakyEcu(EchoEcu):
        def step(self, t_ns, frames):
            k = round(t_ns / 2e6)
            return [] if 100 <= k < 200 else super().step(t_ns, frames)

    # the wait for a command is a real deadline (an echo in this process takes well under
    # 1 ms); once the ECU counts as lost the plant waits only lost_wait_s per cycle, so on a
    # loaded machine a few answers after the silent stretch may miss it too
    p, e, _, _ = run_pair(app, FlakyEcu(), plant_kw={"lockstep_timeout_s": 0.25, "lost_after_misses": 3,
                                                    "lost_wait_s": 0.002})
    kinds = [ev["event"] for ev in p["peer_events"]]
    assert kinds == ["ecu_lost", "ecu_back"]
    assert 100 <= p["app"]["deadline_misses"] < 200  # each silent cycle counted once
    app_events = [ev["event"] for ev in p["app"]["events"]]
    assert app_events == ["command_timeout", "commands_resumed"]
    assert p["complete"]


def test_ecu_node_free_runs_when_the_plant_is_lost() -> None:
    ch = f"sil-{uuid.uuid4().hex}"
    pbus, ebus = virtual(ch), virtual(ch)
    ecu = EchoEcu()
    # the peer timeout is far above a loaded machine's scheduling gaps between the 5 cycles
    node = EcuNode(ebus, ecu, mode="lockstep", peer_timeout_s=0.5)
    th = threading.Thread(target=node.run, daemon=True)
    th.start()
    try:
        app = make_app(duration_s=0.02)
        for _ in range(5):
            for f in app.begin_cycle():
                pbus.send(can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=False))
            app.integrate()
            msg = pbus.recv(1.0)
            assert msg is not None and msg.arbitration_id in FRAME_IDS.values()
            app.end_cycle([])
        # now silence: the node declares the plant lost and steps on its own
        wait_until(lambda: node.plant_lost, "the ECU node to declare the plant lost")
        wait_until(lambda: node.self_steps >= 20, "20 self steps of the ECU node")
    finally:
        node.stop.signum = signal.SIGTERM
        th.join(5.0)
        pbus.shutdown()
        ebus.shutdown()
    st = node.stats()
    assert [e["event"] for e in st["peer_events"]] == ["plant_lost"]
    # time went on by one cycle per self step, never backwards
    times = [t for t, _ in ecu.inputs]
    assert times == sorted(times) and len(set(times)) == len(times)


def test_ecu_node_exits_when_the_plant_is_gone_whatever_else_the_bus_carries() -> None:
    """--exit-when-plant-gone: failsafe first (plant lost), then the node ends by itself, though
    another sender (a tester) keeps the bus busy."""
    ch = f"sil-{uuid.uuid4().hex}"
    pbus, ebus = virtual(ch), virtual(ch)
    # the gone limit is far above a loaded machine's scheduling gaps between the 5 cycles
    node = EcuNode(ebus, EchoEcu(), mode="lockstep", peer_timeout_s=0.5, plant_gone_exit_s=3.0)
    th = threading.Thread(target=node.run, daemon=True)
    th.start()
    try:
        app = make_app(duration_s=0.02)
        for _ in range(5):
            for f in app.begin_cycle():
                pbus.send(can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=False))
            app.integrate()
            assert pbus.recv(1.0) is not None
            app.end_cycle([])
        tester = can.Message(arbitration_id=0x7DF, data=bytes([2, 0x3E, 0, 0, 0, 0, 0, 0]), is_extended_id=False)

        def ended() -> bool:
            pbus.send(tester)  # a frame every poll: never idle, but no plant cycle
            return not th.is_alive()

        wait_until(ended, "the ECU node to stop once the plant was gone")
    finally:
        node.stop.signum = signal.SIGTERM
        th.join(5.0)
        pbus.shutdown()
        ebus.shutdown()
    st = node.stats()
    assert st["exit_reason"] == "plant_gone"
    assert [e["event"] for e in st["peer_events"]] == ["plant_lost", "plant_gone"]
    assert node.self_steps > 0  # it went through failsafe before it stopped


def test_cycle_clock_unwraps_and_never_runs_back() -> None:
    c = CycleClock(2_000_000)
    ts = [c.t_ns(k & 0xFFFF) for k in range(65530, 65540)]
    assert ts == [i * 2_000_000 for i in range(10)]
    assert c.t_ns(0) is None and c.restarts == 0  # back to 0 without a silence: refused
    for _ in range(10):  # 20 ms stepped alone: the axle deadline, a silence
        c.free_run()
    assert c.t_ns(0) == 20 * 2_000_000 and c.restarts == 1  # a restarted plant
    assert c.t_ns(1) == 21 * 2_000_000
    assert c.t_ns(4) == 24 * 2_000_000  # two frames lost
