"""The plant's per-cycle sensor frames compiled with numba: PLANT_AccelBody and PLANT_AccelAxle
of a cycle, from the sample's accelerations to the E2E-protected payload bytes, in one call.

A second implementation of :meth:`plant.app.sensor_channels.SensorChannels.raw` (bias, noise,
:func:`dbc.signals.quantise`: half away from zero, saturated), of the raw codec's packing of
those two messages (:class:`dbc.codec.RawFrameCodec`: saturation to the signal's raw range,
counted, little-endian two's complement) and of :func:`dbc.e2e.protected` (alive counter in
byte 1's low nibble, CRC-8 0x1D with start 0 and no final XOR over the data ID's low and high
byte and payload bytes 1..7, table-driven). tests/unit/test_plant_kernels.py holds the bytes
against the pure path. No int64 can wrap: a count is saturated as a float to its channel's
limits (checked to be within +-2**31 by :class:`plant.app.sensor_frames.CompiledSensorFrames`)
before it becomes an integer, the codec's limits are 16-bit, the cycle counter is masked to
16 bits and the CRC works on bytes.

Importing this module imports numba (only the compiled path does, see :mod:`plant.kernels`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: the layout array (int64): the integrator's output index of each channel's acceleration
#: (SENSOR_ORDER), then per message (AccelBody, AccelAxle) its data ID and three slots of
#: (source, first byte, raw min, raw max); source 0..4 = a channel, 5 = the cycle counter
N_CHANNELS = 5
SOURCE_CYCLE = 5
L_MSG = N_CHANNELS
L_MSG_LEN = 1 + 3 * 4
N_LAYOUT = N_CHANNELS + 2 * L_MSG_LEN


def crc8_table() -> np.ndarray:
    """CRC-8, polynomial 0x1D, MSB first: the byte table."""
    table = np.empty(256, dtype=np.uint8)
    for b in range(256):
        c = b
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[b] = c
    return table


@numba.njit(cache=True, nogil=True)
def sensor_frames(ch, acc, xi, rel, k, lay, ctr, table, buf):
    """Both sensor frames of cycle ``k`` into ``buf`` (16 bytes: AccelBody, AccelAxle).

    ``ch`` is (5, 5): bias, sigma, lsb, min and max count of each channel; ``xi[rel]`` the
    cycle's noise; ``ctr`` the two alive counters (advanced). Returns the mask of the slots
    the codec saturated (bit ``3 * message + slot``), or -1 if a value was not finite
    (nothing written, counters unchanged: the pure path raises).
    """
    raw0 = raw1 = raw2 = raw3 = raw4 = 0
    for c in range(N_CHANNELS):
        # SensorChannels.raw: quantise(a + bias + sigma * n, lsb, lo, hi)
        y = (acc[lay[c]] + ch[c, 0] + ch[c, 1] * xi[rel, c]) / ch[c, 2]
        if not math.isfinite(y):
            return -1
        f = math.floor(y + 0.5) if y >= 0.0 else -math.floor(0.5 - y)
        r = ch[c, 4] if f > ch[c, 4] else (ch[c, 3] if f < ch[c, 3] else f)
        v = int(r)
        if c == 0:
            raw0 = v
        elif c == 1:
            raw1 = v
        elif c == 2:
            raw2 = v
        elif c == 3:
            raw3 = v
        else:
            raw4 = v
    clamped = 0
    for m in range(2):
        base = L_MSG + m * L_MSG_LEN
        o = 8 * m
        for i in range(8):
            buf[o + i] = 0
        for slot in range(3):
            s = base + 1 + 4 * slot
            src = lay[s]
            v = k & 0xFFFF if src == SOURCE_CYCLE else (
                raw0 if src == 0 else raw1 if src == 1 else raw2 if src == 2 else raw3 if src == 3 else raw4)
            if v < lay[s + 2]:
                v = lay[s + 2]
                clamped |= 1 << (3 * m + slot)
            elif v > lay[s + 3]:
                v = lay[s + 3]
                clamped |= 1 << (3 * m + slot)
            v &= 0xFFFF
            buf[o + lay[s + 1]] = v & 0xFF
            buf[o + lay[s + 1] + 1] = v >> 8
        buf[o + 1] = (buf[o + 1] & 0xF0) | ctr[m]
        ctr[m] = 0 if ctr[m] >= 14 else ctr[m] + 1
        data_id = lay[base]
        crc = table[data_id & 0xFF]
        crc = table[crc ^ ((data_id >> 8) & 0xFF)]
        for i in range(1, 8):
            crc = table[crc ^ buf[o + i]]
        buf[o] = crc
    return clamped
