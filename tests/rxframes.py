"""Frames the way the plant and the ECU put them on the bus, and the way an attacker would.

A small sender with its own alive counters (CRC-valid frames built with :mod:`dbc.e2e`), for
the receive-path tests of the ECU and the plant: every attack in these tests is a frame a
hostile process could send, with a correct CRC and, where it wants, the next counter.
"""

from __future__ import annotations

import dbc
from dbc.codec import RawCodec
from dbc.e2e import DATA_IDS, next_counter, protect
from dbc.frame import Frame

CODEC = RawCodec()
CYCLE_NS = 2_000_000
#: 50 km/h as PLANT_VehicleSpeed raw (UQ8.8 m/s)
SPEED_RAW = int(50 / 3.6 * 256)


def decode(frame: Frame) -> dict[str, int]:
    """The raw fields of a frame of the matrix, by name."""
    return CODEC.by_id(frame.can_id).decode_raw(frame.data)._asdict()


class Sender:
    """Encodes and E2E-protects frames of any message, one alive counter per message."""

    def __init__(self) -> None:
        self.ctr: dict[str, int] = {}

    def frame(self, name: str, counter: int | None = None, **values: int) -> Frame:
        from tools.faults.inject import pack_unchecked  # any raw value, as a sender may put it

        c = CODEC[name]
        buf = bytearray(pack_unchecked(name, {n: values.get(n, 0) for n in c.signal_names}))
        ctr = self.ctr.get(name, 0) if counter is None else counter
        protect(DATA_IDS[name], buf, ctr)
        self.ctr[name] = next_counter(ctr)
        return Frame(c.frame_id, bytes(buf))


class FakePlant(Sender):
    """The plant's input frames of the ECU, cycle by cycle (body, speed every 10th, axle last)."""

    def __init__(self) -> None:
        super().__init__()
        self.cycle = 0
        self.speed_raw = SPEED_RAW

    def cycle_frames(self, axle=(100, -50), body=(20, -10, 5), speed: bool = True) -> list[Frame]:
        out = []
        if speed and self.cycle % 10 == 0:
            out.append(self.frame(dbc.MSG_VEHICLE_SPEED, VehicleSpeed=self.speed_raw))
        out.append(self.frame(dbc.MSG_ACCEL_BODY, AccBodyFront=body[0], AccBodyRear=body[1], AccBodyCoM=body[2]))
        out.append(self.frame(dbc.MSG_ACCEL_AXLE, CycleCounter=self.cycle & 0xFFFF, AccAxleFront=axle[0],
                              AccAxleRear=axle[1]))
        self.cycle += 1
        return out


def commands(frames) -> list[dict[str, int]]:
    """The ECU_DamperCmd frames of a list, decoded."""
    cid = dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]
    return [decode(f) for f in frames if f.can_id == cid]
