"""The plant's command intake under attack: refused, not clipped; masquerade and second senders counted.

The attacker is any other sender on the bus, with a correct CRC and the next alive counter.
"""

from __future__ import annotations

import pytest
from rxframes import Sender, decode

import dbc
from dbc.frame import Frame
from plant.app import PlantApp
from plant.scenario import scenario_from_mapping, vehicle_params_for


def _app(vehicle: str | None = None) -> PlantApp:
    sc = scenario_from_mapping({"seed": 3, "mode": "lockstep", "duration_s": 1.0,
                                "road": [{"level": "C", "length_m": 60.0}], "speed": {"v_kmh": 72.0},
                                "plant": {"valve_tau_s": 0.0, "command_timeout_s": 0.1,
                                          "default_current_a": 0.95}})
    return PlantApp(sc, vehicle_params_for(sc))


class Ecu(Sender):
    def cmd(self, echo: int, front: int, rear: int, counter: int | None = None) -> Frame:
        return self.frame(dbc.MSG_DAMPER_CMD, counter=counter, CmdStatus=0, CycleEcho=echo, I_Front_mA=front,
                          I_Rear_mA=rear)


def _cycle(app: PlantApp, frames) -> list[Frame]:
    out = app.begin_cycle()
    app.integrate()
    app.end_cycle(frames)
    return out


@pytest.mark.parametrize("front, rear", [(4095, 800), (2501, 800), (800, 299), (1601, 800), (0, 0)])
def test_a_command_outside_the_range_is_refused_not_clipped(front, rear) -> None:
    """The damper's range is [300, 1600] mA (DBC: 0..2500): the plant holds its last current."""
    app, ecu = _app(), Ecu()
    _cycle(app, [ecu.cmd(0, 1000, 1000)])
    assert app.targets_a == pytest.approx((1.0, 1.0))
    _cycle(app, [ecu.cmd(1, front, rear)])  # packed raw, as a hostile sender may (4095 fits 12 bits)
    assert app.targets_a == pytest.approx((1.0, 1.0))  # held, as for a missing command
    _cycle(app, [ecu.cmd(2, 1200, 1300)])
    assert app.targets_a == pytest.approx((1.2, 1.3))
    r = app.results()
    assert r["out_of_range_commands"] == 1 and r["commands_applied"] == 2 and r["deadline_misses"] == 1


def test_the_rejected_count_reaches_the_log() -> None:
    app, ecu = _app(), Ecu()
    sent = []
    for k in range(120):
        sent += _cycle(app, [ecu.cmd(k, 3000 if k == 10 else 1000, 1000)])
    rows = [decode(f) for f in sent if f.can_id == dbc.FRAME_IDS[dbc.MSG_PLANT_COUNTERS]]
    assert rows[0]["CmdRejected"] == 0 and rows[-1]["CmdRejected"] == 1


def test_a_frame_with_a_plant_id_from_another_sender_is_counted() -> None:
    app, ecu = _app(), Ecu()
    spoof = Sender().frame(dbc.MSG_ACCEL_AXLE, CycleCounter=5)
    _cycle(app, [spoof, ecu.cmd(0, 1000, 1000)])
    r = app.results()
    assert r["own_id_frames"] == 1 and r["commands_applied"] == 1
    assert r["faults"]["security"]["own_id_frames"] == 1


def test_two_valid_commands_for_one_cycle_apply_neither() -> None:
    """Issue: the plant took the last of two valid commands for one cycle. A spoofer's command
    with the next alive counter and the ECU's own: which is the ECU's is unknown."""
    app, ecu, attacker = _app(), Ecu(), Ecu()
    _cycle(app, [ecu.cmd(0, 1000, 1000)])
    ctr = ecu.ctr[dbc.MSG_DAMPER_CMD]
    _cycle(app, [attacker.cmd(1, 300, 300, counter=ctr), ecu.cmd(1, 1100, 1100)])
    assert app.targets_a == pytest.approx((1.0, 1.0))
    assert app.results()["second_sender_commands"] == 1


def test_a_spoof_applied_first_is_flagged_when_the_ecus_own_command_follows() -> None:
    """Lockstep: the spoof ends the cycle; the ECU's command for the same cycle arrives in the
    next one: a second valid command for a cycle already applied, with other data."""
    app, ecu, attacker = _app(), Ecu(), Ecu()
    _cycle(app, [ecu.cmd(0, 1000, 1000)])
    ctr = ecu.ctr[dbc.MSG_DAMPER_CMD]
    _cycle(app, [attacker.cmd(1, 300, 300, counter=ctr)])
    assert app.targets_a == pytest.approx((0.3, 0.3))  # without SecOC a spoof can win a cycle ...
    _cycle(app, [ecu.cmd(1, 1100, 1100), ecu.cmd(2, 1200, 1200)])
    r = app.results()
    assert r["second_sender_commands"] == 1  # ... but not unseen


def test_a_29_bit_frame_with_the_commands_id_is_no_command() -> None:
    app, ecu = _app(), Ecu()
    good = ecu.cmd(0, 1200, 1200)
    _cycle(app, [Frame(good.can_id, good.data, is_extended_id=True)])
    assert app.targets_a == pytest.approx((0.95, 0.95))
    assert app.results()["faults"]["unknown_ids"] == 1


def test_the_lockstep_wait_ends_only_on_a_command_the_plant_would_apply() -> None:
    app, ecu = _app(), Ecu()
    app.begin_cycle()
    app.integrate()
    good = ecu.cmd(0, 1000, 1000)
    corrupt = Frame(good.can_id, bytes([good.data[0] ^ 0x55]) + good.data[1:])
    assert not app.answers_cycle(app.receive(corrupt))
    assert not app.answers_cycle(app.receive(Ecu().cmd(0, 4000, 1000)))
    assert not app.answers_cycle(app.receive(Ecu().cmd(1, 1000, 1000)))
    assert app.answers_cycle(app.receive(good))


# ----------------------------------------------------------------------------- SecOC
KEY = bytes(range(16))


def _secured_pair(seconds: float = 2.0):
    from ecu.app import EcuApp
    from ecu.classifier.tables import load_transfer_tables
    from ecu.config import EcuConfig

    sc = scenario_from_mapping({"seed": 3, "mode": "lockstep", "duration_s": seconds,
                                "road": [{"level": "C", "length_m": 200.0}], "speed": {"v_kmh": 50.0}})
    plant = PlantApp(sc, vehicle_params_for(sc), secoc_key=KEY)
    ecu = EcuApp(EcuConfig(), load_transfer_tables(), secoc_key=KEY)
    return plant, ecu


def _lockstep(plant, ecu, attack=lambda k, back: []) -> list[Frame]:
    back: list[Frame] = []
    log: list[Frame] = []
    for k in range(plant.n_cycles):
        frames = plant.step(k * plant.cycle_ns, back)
        back = ecu.step(k * plant.cycle_ns, frames)
        back = list(attack(k, back)) + back  # the attacker is first (it wins the race)
        log += frames + back
    return log


def test_with_secoc_every_authenticated_command_applies() -> None:
    plant, ecu = _secured_pair()
    log = _lockstep(plant, ecu)
    r = plant.results()
    assert r["commands_applied"] == plant.n_cycles - 1 and r["deadline_misses"] == 0
    assert all(v == 0 for k, v in r["faults"]["security"].items()), r["faults"]["security"]
    assert not any(f.can_id == dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD] for f in log)  # never the plain one
    assert sum(f.can_id == dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD_SECURED] for f in log) == plant.n_cycles


def test_with_secoc_a_spoofed_command_is_never_applied() -> None:
    """The spoofer has no key: a plain command, or the secured layout with a guessed MAC, for
    every cycle, before the ECU's. None applies; the ECU's own apply in every cycle."""
    import random

    from dbc.codec import RawCodec

    sec = RawCodec()[dbc.MSG_DAMPER_CMD_SECURED]
    rng = random.Random(5)
    attacker = Ecu()
    plant, ecu = _secured_pair()

    def attack(k, back):
        payload = bytearray(sec.encode(CmdStatus=0, I_Front_mA=300, I_Rear_mA=300, FreshnessValue=(k + 1) & 0xFF,
                                       SecOC_MAC=rng.getrandbits(24)))
        return [attacker.cmd((k + 1) & 0xFFFF, 300, 300), Frame(sec.frame_id, bytes(payload))]

    _lockstep(plant, ecu, attack)
    r = plant.results()
    sec_counts = r["faults"]["security"]
    n = plant.n_cycles - 1
    assert sec_counts["secoc_unauthenticated"] == n and sec_counts["secoc_mac_failures"] == n
    assert r["commands_applied"] == n  # the ECU's, every cycle
    ref_plant, ref_ecu = _secured_pair()
    _lockstep(ref_plant, ref_ecu)
    for name in ("target_front_a", "target_rear_a"):  # the attack changed nothing at the valves
        assert (plant.trace()[name] == ref_plant.trace()[name]).all()


def test_with_secoc_a_replayed_command_is_never_applied() -> None:
    """The attacker replays the ECU's authenticated commands: the one just sent (same
    freshness), and ones recorded 256 cycles earlier (the same 8-bit freshness byte)."""
    plant, ecu = _secured_pair(3.0)
    seen: list[Frame] = []
    sid = dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD_SECURED]

    def attack(k, back):
        out = [f for f in seen[-1:]]  # the previous cycle's command again
        if len(seen) > 256:
            out.append(seen[-256])  # cycle k - 255 + 1: FV byte of cycle k + 1
        seen.extend(f for f in back if f.can_id == sid)
        return out

    _lockstep(plant, ecu, attack)
    r = plant.results()
    s = r["faults"]["security"]
    assert s["secoc_not_fresh"] + r["stale_commands"] >= plant.n_cycles - 2
    assert s["secoc_mac_failures"] >= plant.n_cycles - 258  # old FV byte, new cycle: MAC fails
    assert r["commands_applied"] == plant.n_cycles - 1 and r["deadline_misses"] == 0
