"""Small synthetic bus logs for verdict tests: truth, status and speed frames, E2E protected."""

from __future__ import annotations

from pathlib import Path

import can

import dbc
from dbc.codec import RawCodec
from dbc.e2e import protected


def write_log(path: Path, rows) -> Path:
    """Write ``rows`` = (t_s, message name, signal values, corrupt) as a candump log (in time
    order); each message gets its own alive counter; ``corrupt`` flips the CRC byte."""
    codec = RawCodec()
    counters: dict[str, int] = {}
    with can.Logger(str(path)) as w:
        for t, name, values, corrupt in sorted(rows, key=lambda r: r[0]):
            c = codec[name]
            k = counters.get(name, 0)
            counters[name] = (k + 1) % 15
            data = bytearray(protected(c.frame_id, c.encode(**values), k))
            if corrupt:
                data[0] ^= 0xFF
            w(can.Message(timestamp=t, arbitration_id=c.frame_id, data=bytes(data), is_extended_id=False,
                          channel="cdc0"))
    return path


def status(level: int, faults: int = 0, err: int = 100, lg: int = -3000, sensor: int = 0) -> dict:
    """ECU_Status raw values."""
    return dict(RoadLevel=level, SensorUsed=sensor, ClassifierError=err, LogGdEstimate=lg, Beta=128,
                FaultBits=faults)


def truth(level: int, x_m: float) -> dict:
    """PLANT_Truth raw values at distance ``x_m``."""
    return dict(TrueLevel=level, TrueLogGd=-3000, Distance=int(round(x_m * 16)))


def drive(levels_by_x, ecu_by_x, *, speed_mps: float = 10.0, duration_s: float = 60.0, failsafe_by_x=None):
    """Rows of a drive at constant speed: truth, status every 100 ms, speed every 200 ms.

    ``levels_by_x(x)``, ``ecu_by_x(x)`` give the true and the ECU's level at distance x;
    ``failsafe_by_x(x)`` whether the failsafe bit is set.
    """
    rows = []
    for k in range(int(round(duration_s / 0.1))):
        t = 0.1 * k
        x = speed_mps * t
        rows.append((t, dbc.MSG_TRUTH, truth(levels_by_x(x), x), False))
        fs = dbc.FAULT_FAILSAFE if failsafe_by_x is not None and failsafe_by_x(x) else 0
        rows.append((t + 0.001, dbc.MSG_ECU_STATUS, status(ecu_by_x(x), fs, err=100 + k // 10), False))
        if k % 2 == 0:
            rows.append((t + 0.002, dbc.MSG_VEHICLE_SPEED, dict(VehicleSpeed=int(speed_mps * 256)), False))
    return rows
