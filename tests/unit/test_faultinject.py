"""The fault generators, and the ECU app's answer to each kind without a bus (deterministic).

The app-level part drives :class:`ecu.app.EcuApp` with the frames of a real
:class:`plant.app.PlantApp` in lockstep (no processes), injects one kind at a time through
:func:`tools.faults.inject.frames_for_cycle` right after the plant's frames of a cycle, and
holds the ECU's own counts to the frames injected.
"""

from __future__ import annotations

import random

import pytest

import dbc
from dbc import e2e
from dbc.codec import RawCodec
from tools.faults import inject as fi

CODEC = RawCodec()


def _plant_frames():
    """The plant's latest frame of each ECU input, E2E-protected, as the injector holds them."""
    out = {}
    for name, raw in ((dbc.MSG_ACCEL_AXLE, [0, 0, 7, 100, -100]), (dbc.MSG_ACCEL_BODY, [0, 0, 10, -10, 5]),
                      (dbc.MSG_VEHICLE_SPEED, [0, 0, 5000])):
        out[name] = e2e.protected(e2e.DATA_IDS[name], CODEC[name].encode_raw(raw), 4)
    return out


LAST = _plant_frames()


def test_bus_limit_is_about_3700_frames_per_s() -> None:
    assert fi.bus_limit_frames_per_s() == pytest.approx(500_000 / 135)


def test_random_ids_avoid_the_matrix() -> None:
    frames = fi.gen_random_id(random.Random(3), 2000)
    ids = {f.can_id for f in frames if not f.is_extended_id}
    assert not ids & set(dbc.FRAME_IDS.values()) and fi.BURST_ID not in ids
    assert any(f.is_extended_id for f in frames) and {len(f.data) for f in frames} == set(range(9))


def test_every_wrong_length_of_every_input() -> None:
    frames = fi.gen_wrong_length(LAST)
    for name in fi.ECU_INPUTS:
        fid, dlc = dbc.FRAME_IDS[name], CODEC[name].length
        assert sorted(len(f.data) for f in frames if f.can_id == fid) == [n for n in range(9) if n != dlc]


def test_wrong_length_episode_covers_every_length_one_at_a_time() -> None:
    ep = fi.Episode(kind="wrong_length", start_s=0.0, end_s=1.0, every_cycles=4)
    got = [fi.frames_for_cycle(ep, k, random.Random(0), LAST) for k in range(4 * 24)]
    sent = [fs for fs in got if fs]
    assert all(len(fs) == 1 for fs in sent) and len(sent) == 24
    assert sorted((f.can_id, len(f.data)) for fs in sent for f in fs) == \
        sorted((f.can_id, len(f.data)) for f in fi.gen_wrong_length(LAST))
    ids = [fs[0].can_id for fs in sent]
    assert all(a != b for a, b in zip(ids, ids[1:]))  # the inputs take turns


def test_an_episode_aimed_at_one_message_sends_that_message_only() -> None:
    speed_id = dbc.FRAME_IDS[dbc.MSG_VEHICLE_SPEED]
    for kind in fi.MESSAGE_KINDS:
        ep = fi.Episode(kind=kind, start_s=0.0, end_s=1.0, message=dbc.MSG_VEHICLE_SPEED)
        sent = [f for k in range(6) for f in fi.frames_for_cycle(ep, k, random.Random(0), LAST)]
        assert len(sent) == 6 and {f.can_id for f in sent} == {speed_id}, kind
    with pytest.raises(ValueError, match="message applies"):
        fi.Episode(kind="random_id", start_s=0.0, end_s=1.0, message=dbc.MSG_VEHICLE_SPEED)
    with pytest.raises(ValueError, match="message applies"):
        fi.Episode(kind="repeated_counter", start_s=0.0, end_s=1.0, message=dbc.MSG_TRUTH)


def test_bad_crc_never_passes() -> None:
    for flip in range(1, 256):
        for f in fi.gen_bad_crc(LAST, flip=flip):
            assert not e2e.check_crc(f.can_id, f.data)
    with pytest.raises(ValueError):
        fi.gen_bad_crc(LAST, flip=0)


def test_repeated_and_skipped_counters_have_valid_crcs() -> None:
    for f in fi.gen_repeated_counter(LAST):
        assert e2e.check_crc(f.can_id, f.data) and f.data[1] & 0xF == 4
    for f in fi.gen_skipped_counter(LAST):
        assert e2e.check_crc(f.can_id, f.data) and f.data[1] & 0xF == (4 + fi.SKIP_STEP) % 15


def test_out_of_range_is_fresh_and_implausible() -> None:
    from dbc.signals import signal_spec

    for f in fi.gen_out_of_range(random.Random(1), LAST):
        assert e2e.check_crc(f.can_id, f.data) and f.data[1] & 0xF == 4 + fi.OOR_STEP
        c = CODEC.by_id(f.can_id)
        v = c.decode_raw(f.data)._asdict()
        # outside the DBC's range of at least one signal (the ECU's plausibility ranges)
        specs = {s: signal_spec(c.name, s) for s in v if not s.startswith("E2E")}
        assert any(not spec.raw_min <= v[s] <= spec.raw_max for s, spec in specs.items()), v
        if c.name == dbc.MSG_ACCEL_AXLE:
            assert v["CycleCounter"] == 7


def test_schedule_is_ordered_and_valid() -> None:
    for quick in (False, True):
        eps = fi.default_schedule(quick)
        assert [e.kind for e in eps] == list(fi.KINDS)
        assert all(a.end_s < b.start_s for a, b in zip(eps, eps[1:]))
    with pytest.raises(ValueError, match="kind"):
        fi.Episode(kind="nope", start_s=0, end_s=1)


# ------------------------------------------------------------------ app level, no bus
def _lockstep(kind: str, n_cycles: int = 700, start: int = 300, stop: int = 500, every: int = 5):
    """Plant and ECU apps in lockstep; ``kind`` injected in cycles [start, stop)."""
    from ecu.app import EcuApp
    from ecu.config import EcuConfig
    from ecu.drive import LockstepDriver
    from ecu.classifier.tables import load_transfer_tables
    from plant.app import PlantApp
    from plant.scenario import load_default_scenario, vehicle_params_for, with_overrides

    sc = with_overrides(load_default_scenario(), duration_s=n_cycles * 0.002)
    plant = PlantApp(sc, vehicle_params_for(sc))
    ecu = EcuApp(EcuConfig(), load_transfer_tables())
    drv = LockstepDriver(ecu)
    ep = fi.Episode(kind=kind, start_s=start * 0.002, end_s=stop * 0.002, every_cycles=every)
    rng = random.Random(5)
    last: dict[str, bytes] = {}
    names = {dbc.FRAME_IDS[n]: n for n in fi.ECU_INPUTS}
    injected, cmds, failsafe = 0, [], []
    to_plant: list = []
    for k in range(n_cycles):
        frames = plant.step(k * plant.cycle_ns, to_plant)
        for f in frames:
            if f.can_id in names:
                last[names[f.can_id]] = f.data
        extra = fi.frames_for_cycle(ep, k - start, rng, last) if start <= k < stop else []
        injected += len(extra)
        to_plant = []
        # the injector's frames reach the ECU after the plant's (it reacts to them)
        for f in frames + extra:
            out = drv.push(f)
            if out:
                to_plant += out
        for f in to_plant:
            if f.can_id == dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]:
                v = CODEC[dbc.MSG_DAMPER_CMD].decode_raw(f.data)
                cmds.append((v.I_Front_mA, v.I_Rear_mA))
                failsafe.append((k, v.CmdStatus & dbc.CMD_STATUS_FAILSAFE))
    return ecu, injected, cmds, failsafe


@pytest.mark.parametrize("kind,fault", [("random_id", "unknown_id"), ("wrong_length", "wrong_length"),
                                        ("bad_crc", "crc"), ("error_frame", "error_frames"),
                                        ("out_of_range", "out_of_range")])
def test_app_counts_each_injected_frame(kind: str, fault: str) -> None:
    ecu, injected, cmds, _fs = _lockstep(kind)
    assert injected > 0 and ecu.faults[fault] == injected and ecu.faults["internal"] == 0
    assert all(300 <= f <= 1600 and 300 <= r <= 1600 for f, r in cmds)


@pytest.mark.parametrize("kind", ["repeated_counter", "skipped_counter"])
def test_app_counts_counter_faults(kind: str) -> None:
    ecu, injected, _cmds, _fs = _lockstep(kind)
    # a repeat is one REPEATED; a skip is WRONGSEQUENCE, and the plant's next frame too
    want = injected if kind == "repeated_counter" else 2 * injected
    assert ecu.faults["counter"] == want and ecu.faults["internal"] == 0


def test_app_storm_failsafe_then_recovery() -> None:
    from ecu.config import EcuConfig

    cfg = EcuConfig()
    ecu, injected, cmds, fs = _lockstep("crc_storm", n_cycles=800, start=300, stop=450, every=1)
    entered = next(k for k, f in fs if k >= 300 and f)
    cleared = next(k for k, f in fs if k >= 450 and not f)
    assert (entered - 300) * cfg.cycle_ns <= cfg.failsafe_hold_ns + 3 * cfg.cycle_ns
    assert cleared - 450 <= 8 + cfg.recover_cycles + 5
    assert ecu.faults["crc"] == injected and all(300 <= f <= 1600 and 300 <= r <= 1600 for f, r in cmds)


def test_cycle_clock_ignores_stale_and_duplicated_axle_frames() -> None:
    """A stale or duplicated (valid-CRC) PLANT_AccelAxle is no cycle: the time neither moves
    ahead nor back; a real restart (counter back to 0) is taken only after a silence."""
    from ecu.drive import CycleClock

    c = CycleClock(1, silence_ns=10)
    seq = [1138, 1139, 1140, 1141, 1130, 1142, 1143, 1143, 1144, 1120, 1145]
    ts = [c.t_ns(k) for k in seq]
    assert ts == [0, 1, 2, 3, None, 4, 5, None, 6, None, 7]
    assert (c.restarts, c.stale, c.repeats, c.jumps) == (0, 2, 1, 0)
    assert c.t_ns(0) is None and c.t_ns(2045) is None and c.jumps == 1  # no silence: refused
    for _ in range(10):  # the node steps alone (plant lost) for the silence
        c.free_run()
    assert [c.t_ns(k) for k in (0, 1, 2)] == [18, 19, 20] and c.restarts == 1  # restarted plant


def test_a_late_injector_keeps_the_episodes_spacing() -> None:
    """The injector of a per-cycle kind follows the plant's cycles on the bus; when a loaded
    machine lets it see a cycle late (it skips the cycles it missed), the next injection still
    comes ``every_cycles`` after that one, not at the next multiple of ``every_cycles``: two
    spoofed frames a few cycles apart are a denser fault than the episode says."""
    import can

    from tools.faults.inject import Episode
    from tools.faults.injector import Injector

    axle = CODEC[dbc.MSG_ACCEL_AXLE]
    ep = Episode(kind="out_of_range", start_s=0.0, end_s=1.0, every_cycles=50, message=dbc.MSG_ACCEL_BODY)
    with can.Bus(interface="virtual", channel="late-injector", receive_own_messages=False) as bus, \
            can.Bus(interface="virtual", channel="late-injector") as plant:
        inj = Injector(bus, [ep])
        sent_at: list[int] = []
        seen = 0
        ctr = 0
        # the plant's cycles as the injector sees them: cycle 46 is the first (0..45 missed),
        # then every cycle until 150, but 96..99 are missed as well
        body = CODEC[dbc.MSG_ACCEL_BODY]
        for cycle in [46, *range(47, 96), *range(100, 151)]:
            # the plant's body frame, then its axle frame (the cycle's trigger)
            inj._take(can.Message(arbitration_id=body.frame_id, is_extended_id=False,
                                  data=e2e.protected(e2e.DATA_IDS[body.name], body.encode_raw([0, 0, 10, -10, 5]), ctr)))
            msg = can.Message(arbitration_id=axle.frame_id, is_extended_id=False,
                              data=e2e.protected(e2e.DATA_IDS[axle.name], axle.encode_raw([0, 0, cycle, 0, 0]), ctr))
            ctr = e2e.next_counter(ctr)
            if inj._take(msg):
                inj._on_cycle()
            while plant.recv(0.0) is not None:
                seen += 1
            if inj.ep_stats[0]["frames"] > len(sent_at):
                sent_at.append(inj.cycle)
    assert sent_at == [46, 100, 150], sent_at  # 96 was due, 100 the first seen: then 150
    assert seen == 3
