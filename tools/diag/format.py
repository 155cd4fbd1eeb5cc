"""Text for DID values and DTCs (what ``cdc-sil diag`` prints)."""

from __future__ import annotations

from ecu.diag import dids as D
from ecu.diag.dtc import DTCS

LEVEL_NAMES = "ABCDEFGH"
#: ISO 14229-1 DTC status bits, bit 0 first
STATUS_BITS = ("testFailed", "testFailedThisOperationCycle", "pendingDTC", "confirmedDTC",
               "testNotCompletedSinceLastClear", "testFailedSinceLastClear",
               "testNotCompletedThisOperationCycle", "warningIndicatorRequested")
_TEXT = {s.code: s.text for s in DTCS}
_FAULT_KINDS = ("unknown_id", "wrong_length", "crc", "counter", "timeout", "out_of_range", "error_frames",
                "internal")


def level_text(level: int) -> str:
    return f"{LEVEL_NAMES[level]}" if 0 <= level <= 7 else "unknown"


def did_text(did: int, value) -> str:
    """One line for a decoded DID value (raw integers as :mod:`ecu.diag.dids` defines them)."""
    if did in (D.DID_SW_VERSION, D.DID_CAL_ID):
        return str(value)
    if did == D.DID_CAL_CHECKSUM:
        return f"0x{value:08X}"
    if did == D.DID_LEVEL:
        return f"{level_text(value)} ({value})"
    if did == D.DID_LOG_GD:
        return "none yet" if value == -32768 else f"{value / 1024:.3f} log10(m^3)"
    if did == D.DID_BETA:
        return f"{value / 32768:.4f}"
    if did == D.DID_CURRENTS:
        return f"front {value[0]} mA, rear {value[1]} mA"
    if did == D.DID_SPEED:
        return "no valid speed" if value == 0xFFFF else f"{value / 256 * 3.6:.1f} km/h ({value / 256:.3f} m/s)"
    if did == D.DID_FAULT_COUNTERS:
        return ", ".join(f"{k}={v}" for k, v in zip(_FAULT_KINDS, value))
    if did == D.DID_BETA_TABLE:
        return " ".join(f"{LEVEL_NAMES[k]}={b / 32768:.4f}" for k, b in enumerate(value))
    if did == D.DID_CONFIRM_MARGIN:
        return f"{value / 64:.4f} decade^2"
    if isinstance(value, (bytes, bytearray)):
        return value.hex(" ").upper() or "(empty)"
    return repr(value)


def status_text(status: int) -> str:
    """The set status bits by name."""
    return ",".join(n for k, n in enumerate(STATUS_BITS) if status >> k & 1) or "-"


def dtc_line(code: int, status: int) -> str:
    return f"{code:06X}  status 0x{status:02X}  {status_text(status):<60}  {_TEXT.get(code, '?')}"
