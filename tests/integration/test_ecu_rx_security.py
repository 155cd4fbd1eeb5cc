"""The ECU's receive path under attack: every hostile frame is detected, refused, counted, reported.

The attacker here is any other sender on the bus: it may send any ID, with a correct E2E CRC
and the next alive counter. The classifier is a test double (the receive path is under test).
"""

from __future__ import annotations

import pytest
from rxframes import CYCLE_NS, FakePlant, Sender, commands, decode

import dbc
from dbc.frame import Frame
from ecu.app import EcuApp
from ecu.classifier.types import ClassifierOutput
from ecu.config import EcuConfig


class FakeClassifier:
    def __init__(self) -> None:
        self.config = type("Cfg", (), {"sensor": "axle"})()
        self.reset()

    def reset(self) -> None:
        self.pushed: list[tuple[int | None, int | None]] = []

    def push_sample(self, acc_raw, speed_uq8_8):
        self.pushed.append((acc_raw, speed_uq8_8))
        if len(self.pushed) % 250:
            return None
        return ClassifierOutput(level=2, error_q6=10, log_gd_q10=-3700, first_pass_level=2, sensor=0,
                                valid=True, fault_bits=0)


def _app(**cfg) -> EcuApp:
    return EcuApp(EcuConfig(classifier_sensor="axle", **cfg), classifier=FakeClassifier())


def _run(app: EcuApp, plant: FakePlant, n: int, extra=lambda k: []) -> list[list[Frame]]:
    out = []
    for _ in range(n):
        k = plant.cycle
        out.append(app.step(k * CYCLE_NS, plant.cycle_frames() + list(extra(k))))
    return out


def _status(frames) -> list[dict[str, int]]:
    return [decode(f) for f in frames if f.can_id == dbc.FRAME_IDS[dbc.MSG_ECU_STATUS]]


# ----------------------------------------------------------------------------- 29-bit frames
_INVALID_BIT = {dbc.MSG_ACCEL_AXLE: dbc.FAULT_AXLE_INVALID, dbc.MSG_ACCEL_BODY: dbc.FAULT_BODY_INVALID,
                dbc.MSG_VEHICLE_SPEED: dbc.FAULT_SPEED_INVALID}


@pytest.mark.parametrize("name", list(_INVALID_BIT))
def test_a_29_bit_frame_with_an_inputs_id_does_not_stand_in_for_that_input(name) -> None:
    """The input stops; its frames keep coming with a 29-bit ID (the same payload): the input
    still times out and is flagged, and each imposter is counted as an unknown ID."""
    app = _app()
    plant = FakePlant()
    _run(app, plant, 100)
    fid = dbc.FRAME_IDS[name]
    out = []
    for _ in range(200):
        k = plant.cycle
        frames = plant.cycle_frames()
        imposters = [Frame(fid, f.data, is_extended_id=True) for f in frames if f.can_id == fid]
        out += app.step(k * CYCLE_NS, [f for f in frames if f.can_id != fid] + imposters)
    assert app.faults["timeout"] >= 1, app.faults
    assert app.faults["unknown_id"] == (20 if name == dbc.MSG_VEHICLE_SPEED else 200)
    # flagged once its deadline (20 ms, 200 ms for the speed) has passed, and from then on
    assert all(s["FaultBits"] & _INVALID_BIT[name] for s in _status(out)[-2:])
