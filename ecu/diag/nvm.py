"""The NVM image of the diagnostic server: bytes in, bytes out (the node reads and writes the file).

Layout (big-endian), version 1::

    magic  b"CDNV"   4
    version uint8    1
    n_dtcs  uint8    1
    per DTC: code uint24, status uint8, occurrences uint8,
             snapshot valid uint8, speed uint16, level uint8, i_front uint16, i_rear uint16
    failed security attempts uint8
    calibration written by a tester uint8 (0: the block is unused, the configuration's applies)
    calibration (ecu.diag.calibration, 18 bytes), its CRC-32 uint32
    CRC-32 of everything before   uint32

Two checks: the image CRC guards the fault memory (a corrupt image loads as a blank memory,
reported by :attr:`NvmContent.image_ok`); the calibration CRC guards the calibration (a
wrong one loads the defaults and the calibration DTC fails). DTCs of the image that the
ECU no longer has are dropped; new ones start blank.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

from ecu.diag.calibration import SIZE_BYTES as CAL_BYTES, Calibration
from ecu.diag.dtc import DtcRecord, DtcSpec, Snapshot
from ecu.diag.errors import DiagError

MAGIC = b"CDNV"
VERSION = 1
_DTC = struct.Struct(">3sBBBHBHH")
_HEAD = struct.Struct(">4sBB")


@dataclass
class NvmContent:
    """What an image holds once loaded."""

    records: list[DtcRecord]
    failed_attempts: int = 0
    calibration: Calibration | None = None  #: None: none written, or its checksum is wrong
    image_ok: bool = True  #: False: no image, or a corrupt one (blank memory)
    calibration_ok: bool = True  #: False: a calibration was stored but its checksum is wrong
    notes: list[str] = field(default_factory=list)


def image_size(n_dtcs: int) -> int:
    """Bytes of an image of ``n_dtcs`` DTCs."""
    return _HEAD.size + n_dtcs * _DTC.size + 2 + CAL_BYTES + 4 + 4


def encode_image(specs: tuple[DtcSpec, ...], records: list[DtcRecord], failed_attempts: int,
                 calibration: Calibration, calibration_written: bool = True) -> bytes:
    """The image bytes of this state."""
    if len(records) != len(specs):
        raise DiagError(f"records must hold {len(specs)} DTCs, got {len(records)}")
    out = bytearray(_HEAD.pack(MAGIC, VERSION, len(specs)))
    for s, r in zip(specs, records):
        snap = r.snapshot
        out += _DTC.pack(s.code.to_bytes(3, "big"), r.status & 0xFF, min(255, r.occurrences),
                         snap is not None, *(snap if snap is not None else (0, 0, 0, 0)))
    out.append(min(255, failed_attempts))
    out.append(1 if calibration_written else 0)
    cal = calibration.to_bytes()
    out += cal + struct.pack(">I", zlib.crc32(cal))
    out += struct.pack(">I", zlib.crc32(bytes(out)))
    return bytes(out)


def decode_image(specs: tuple[DtcSpec, ...], data: bytes | None) -> NvmContent:
    """Load an image for the DTCs ``specs``; never raises on content (see the module doc)."""
    blank = [DtcRecord() for _ in specs]
    if not data:
        return NvmContent(blank, image_ok=False, calibration_ok=True, notes=["no NVM image: blank fault memory"])
    if len(data) < _HEAD.size + 4 + 2 + CAL_BYTES + 4 or zlib.crc32(data[:-4]) != struct.unpack(">I", data[-4:])[0]:
        return NvmContent(blank, image_ok=False, calibration_ok=False,
                          notes=["NVM image corrupt (length or CRC): blank fault memory, default calibration"])
    magic, version, n = _HEAD.unpack_from(data, 0)
    if magic != MAGIC or version != VERSION or len(data) != image_size(n):
        return NvmContent(blank, image_ok=False, calibration_ok=False,
                          notes=[f"NVM image of another format (magic {magic!r}, version {version}): blank"])
    by_code = {s.code: k for k, s in enumerate(specs)}
    records = blank
    pos = _HEAD.size
    for _ in range(n):
        code_b, status, occ, valid, speed, level, i_f, i_r = _DTC.unpack_from(data, pos)
        pos += _DTC.size
        k = by_code.get(int.from_bytes(code_b, "big"))
        if k is not None:
            records[k] = DtcRecord(status, occ, Snapshot(speed, level, i_f, i_r) if valid else None)
    attempts, written = data[pos], data[pos + 1]
    pos += 2
    cal_b = data[pos:pos + CAL_BYTES]
    (cal_crc,) = struct.unpack_from(">I", data, pos + CAL_BYTES)
    cal = None
    if zlib.crc32(cal_b) == cal_crc:
        try:
            cal = Calibration.from_bytes(cal_b)
        except DiagError:
            cal = None
    ok = cal is not None
    content = NvmContent(records, attempts, cal if written else None, image_ok=True, calibration_ok=ok)
    if not ok:
        content.notes.append("NVM calibration checksum wrong: default calibration")
    return content
