"""Data identifiers (ReadDataByIdentifier 0x22, WriteDataByIdentifier 0x2E) and routines.

Every value is the integer a C port holds, big-endian on the wire:

======  ==============================  =====  =========================================
DID     value                           bytes  encoding
======  ==============================  =====  =========================================
F195    software version                16     ASCII, NUL padded
F1A0    calibration ID                  16     ASCII, NUL padded
F1A1    calibration checksum            4      uint32 CRC-32 of the calibration block
0101    current road level              1      uint8, A..H = 0..7, 15 = unknown
0102    log10 Gd(n0) estimate           2      int16, LSB 2^-10 decade (-32768: none yet)
0103    beta in use                     2      uint16 Q1.15
0104    damper currents front, rear     4      2 x uint16 [mA]
0105    vehicle speed                   2      uint16 UQ8.8 [m/s] (0xFFFF: no valid speed)
0106    fault counters                  16     8 x uint16 saturating, in the order of
                                               ``ecu.app.FAULT_KINDS``
0201    beta table (writable)           16     8 x uint16 Q1.15, levels A..H, <= 32768
0202    confirmation margin (writable)  2      uint16, LSB 2^-6 decade^2, <= 6400
======  ==============================  =====  =========================================

Writable DIDs need the extended session and SecurityAccess level 1; a written value goes
into the NVM image at once and is applied by the ECU at its next start (power-on or
ECUReset), as a workshop expects of a calibration change.

Routines (RoutineControl 0x31, extended session): 0x0201 classifier reset (start; needs
SecurityAccess), 0x0202 self-test (start, request results): one status byte, bit0
calibration checksum wrong, bit1 axle frame missing, bit2 body frame missing, bit3 speed
frame missing, bit4 failsafe active; 0 = all passed.
"""

from __future__ import annotations

from typing import NamedTuple

DID_SW_VERSION = 0xF195
DID_CAL_ID = 0xF1A0
DID_CAL_CHECKSUM = 0xF1A1
DID_LEVEL = 0x0101
DID_LOG_GD = 0x0102
DID_BETA = 0x0103
DID_CURRENTS = 0x0104
DID_SPEED = 0x0105
DID_FAULT_COUNTERS = 0x0106
DID_BETA_TABLE = 0x0201
DID_CONFIRM_MARGIN = 0x0202
#: bytes of each DID's value (the tester's codecs use the same sizes)
DID_SIZES: dict[int, int] = {
    DID_SW_VERSION: 16, DID_CAL_ID: 16, DID_CAL_CHECKSUM: 4, DID_LEVEL: 1, DID_LOG_GD: 2,
    DID_BETA: 2, DID_CURRENTS: 4, DID_SPEED: 2, DID_FAULT_COUNTERS: 16, DID_BETA_TABLE: 16,
    DID_CONFIRM_MARGIN: 2,
}
WRITABLE_DIDS = frozenset({DID_BETA_TABLE, DID_CONFIRM_MARGIN})
#: DIDs of snapshot record 1 (ReadDTCInformation 0x04), in this order
SNAPSHOT_DIDS = (DID_SPEED, DID_LEVEL, DID_CURRENTS)
N_FAULT_COUNTERS = 8

RID_CLASSIFIER_RESET = 0x0201
RID_SELF_TEST = 0x0202
SELF_TEST_CALIBRATION = 0x01
SELF_TEST_AXLE_MISSING = 0x02
SELF_TEST_BODY_MISSING = 0x04
SELF_TEST_SPEED_MISSING = 0x08
SELF_TEST_FAILSAFE = 0x10


class LiveData(NamedTuple):
    """The ECU's live values the app hands to the diagnostic server each step (raw integers)."""

    level: int = 15
    log_gd_q10: int = -32768
    beta_q15: int = 0
    i_front_ma: int = 0
    i_rear_ma: int = 0
    speed_uq8_8: int = 0xFFFF
    fault_counts: tuple[int, ...] = (0,) * N_FAULT_COUNTERS


def ascii_field(text: str, size: int = 16) -> bytes:
    """``text`` as ASCII, cut or NUL padded to ``size`` bytes."""
    return text.encode("ascii", "replace")[:size].ljust(size, b"\0")


def u16(v: int) -> bytes:
    return (min(max(int(v), 0), 0xFFFF)).to_bytes(2, "big")


def live_value(did: int, live: LiveData) -> bytes | None:
    """The value bytes of a live-data DID (None: not a live DID)."""
    if did == DID_LEVEL:
        return bytes([live.level & 0xFF])
    if did == DID_LOG_GD:
        return max(-32768, min(32767, int(live.log_gd_q10))).to_bytes(2, "big", signed=True)
    if did == DID_BETA:
        return u16(live.beta_q15)
    if did == DID_CURRENTS:
        return u16(live.i_front_ma) + u16(live.i_rear_ma)
    if did == DID_SPEED:
        return u16(live.speed_uq8_8)
    if did == DID_FAULT_COUNTERS:
        counts = tuple(live.fault_counts)[:N_FAULT_COUNTERS]
        counts += (0,) * (N_FAULT_COUNTERS - len(counts))
        return b"".join(u16(c) for c in counts)
    return None
