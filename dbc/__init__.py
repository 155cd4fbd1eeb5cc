"""The CAN matrix (suspension.dbc), its loader, codec helpers, E2E protection and bus load.

Everything outside this package reads the matrix through :func:`load_database` and the
helpers in :mod:`dbc.codec` (raw integers as named fields), :mod:`dbc.signals` (each
signal's LSB, Q format and range, and the one quantiser), :mod:`dbc.e2e` and
:mod:`dbc.intake` (each received frame checked and decoded once); nothing else hard-codes
bit positions or scaling. The names and IDs below are the ones the DBC defines (a unit test
holds them equal).
"""

from __future__ import annotations

import functools
import importlib.resources
import os
from typing import TYPE_CHECKING

from dbc.errors import DatabaseLoadError

if TYPE_CHECKING:  # cantools is imported lazily so ``import dbc`` stays cheap
    import cantools.database

__all__ = [
    "DEFAULT_DBC_NAME", "BITRATE_BPS", "load_database", "default_dbc_path",
    "MSG_DAMPER_CMD", "MSG_DAMPER_CMD_SECURED", "MSG_ACCEL_AXLE", "MSG_ACCEL_BODY", "MSG_VEHICLE_SPEED",
    "MSG_ECU_STATUS", "MSG_FAULT_COUNTERS", "MSG_SECURITY_COUNTERS", "MSG_TRUTH", "MSG_PLANT_COUNTERS",
    "FRAME_IDS",
    "E2E_PROTECTED",
    "ROAD_LEVEL_UNKNOWN", "SENSOR_AXLE", "SENSOR_BODY", "SENSOR_FUSED",
    "CMD_STATUS_FAILSAFE", "CMD_STATUS_LEVEL_UNKNOWN", "CMD_STATUS_INPUTS_DEGRADED",
    "CMD_STATUS_CURRENT_LIMITED",
    "FAULT_AXLE_INVALID", "FAULT_BODY_INVALID", "FAULT_SPEED_INVALID", "FAULT_FAILSAFE",
    "FAULT_CLASSIFIER_NOT_READY", "FAULT_SPEED_OUT_OF_BAND", "FAULT_BAD_FRAMES", "FAULT_INTRUSION",
    "MSG_DIAG_REQ_PHYS", "MSG_DIAG_REQ_FUNC", "MSG_DIAG_RESP", "DIAG_IDS",
]

#: file name of the matrix inside the package (installed as package data)
DEFAULT_DBC_NAME = "suspension.dbc"
#: nominal bit rate of the matrix (the DBC's ``Baudrate`` attribute)
BITRATE_BPS = 500_000

# Message names (ECU_ / PLANT_ prefix = sender).
MSG_DAMPER_CMD = "ECU_DamperCmd"
MSG_DAMPER_CMD_SECURED = "ECU_DamperCmdSecured"
MSG_ACCEL_AXLE = "PLANT_AccelAxle"
MSG_ACCEL_BODY = "PLANT_AccelBody"
MSG_VEHICLE_SPEED = "PLANT_VehicleSpeed"
MSG_ECU_STATUS = "ECU_Status"
MSG_FAULT_COUNTERS = "ECU_FaultCounters"
MSG_SECURITY_COUNTERS = "ECU_SecurityCounters"
MSG_TRUTH = "PLANT_Truth"
MSG_PLANT_COUNTERS = "PLANT_RxCounters"

#: message name -> 11-bit arbitration ID
FRAME_IDS: dict[str, int] = {
    MSG_DAMPER_CMD: 0x100,
    MSG_DAMPER_CMD_SECURED: 0x101,
    MSG_ACCEL_AXLE: 0x110,
    MSG_ACCEL_BODY: 0x111,
    MSG_VEHICLE_SPEED: 0x120,
    MSG_ECU_STATUS: 0x300,
    MSG_FAULT_COUNTERS: 0x301,
    MSG_SECURITY_COUNTERS: 0x302,
    MSG_TRUTH: 0x310,
    MSG_PLANT_COUNTERS: 0x311,
}

#: messages carrying E2E_CRC (byte 0) and E2E_Counter (byte 1 low nibble): all but the SecOC
#: variant of the command, which a truncated MAC and a freshness value protect instead
E2E_PROTECTED: frozenset[str] = frozenset(FRAME_IDS) - {MSG_DAMPER_CMD_SECURED}

# Diagnostic messages (UDS over ISO-TP, no E2E, sent only while a tester is attached). They
# are not in FRAME_IDS, which lists the E2E-protected application messages.
MSG_DIAG_REQ_PHYS = "TESTER_DiagReqPhys"
MSG_DIAG_REQ_FUNC = "TESTER_DiagReqFunc"
MSG_DIAG_RESP = "ECU_DiagResp"
#: diagnostic message name -> 11-bit ID (the lowest priorities of the matrix: diagnostics
#: never win arbitration against a control frame)
DIAG_IDS: dict[str, int] = {
    MSG_DIAG_REQ_FUNC: 0x7DF,
    MSG_DIAG_REQ_PHYS: 0x7E0,
    MSG_DIAG_RESP: 0x7E8,
}

#: RoadLevel / TrueLevel value for "no level" (A..H are 0..7)
ROAD_LEVEL_UNKNOWN = 15
# ECU_Status.SensorUsed values
SENSOR_AXLE = 0
SENSOR_BODY = 1
SENSOR_FUSED = 2

# ECU_DamperCmd.CmdStatus bit masks (meaning in the DBC comment)
CMD_STATUS_FAILSAFE = 1 << 0
CMD_STATUS_LEVEL_UNKNOWN = 1 << 1
CMD_STATUS_INPUTS_DEGRADED = 1 << 2
CMD_STATUS_CURRENT_LIMITED = 1 << 3

# ECU_Status.FaultBits bit masks (meaning in the DBC comment)
FAULT_AXLE_INVALID = 1 << 0
FAULT_BODY_INVALID = 1 << 1
FAULT_SPEED_INVALID = 1 << 2
FAULT_FAILSAFE = 1 << 3
FAULT_CLASSIFIER_NOT_READY = 1 << 4
FAULT_SPEED_OUT_OF_BAND = 1 << 5
FAULT_BAD_FRAMES = 1 << 6
FAULT_INTRUSION = 1 << 7


def default_dbc_path() -> str:
    """Filesystem path of the packaged ``suspension.dbc`` (for ``cantools decode`` etc.)."""
    with importlib.resources.as_file(importlib.resources.files(__name__) / DEFAULT_DBC_NAME) as p:
        return str(p)


def load_database(path: str | os.PathLike[str] | None = None) -> "cantools.database.can.Database":
    """Load the CAN matrix with cantools in strict mode (cached per resolved path).

    Parameters
    ----------
    path : str or PathLike, optional
        A DBC file; default the packaged ``suspension.dbc``.

    Returns
    -------
    cantools.database.can.Database
        The loaded database. It is shared between callers: treat it as read-only.

    Raises
    ------
    DatabaseLoadError
        The file is missing, unreadable, not a DBC, or fails cantools' strict checks
        (overlapping signals, signals beyond the frame); the message is one line naming the file.
    """
    resolved = default_dbc_path() if path is None else os.path.realpath(os.fspath(path))
    return _load_cached(resolved)


@functools.lru_cache(maxsize=8)
def _load_cached(path: str) -> "cantools.database.can.Database":
    import cantools.database

    try:
        db = cantools.database.load_file(path, database_format="dbc", strict=True)
    except Exception as exc:  # cantools raises many types (ParseError, OSError, ValueError ...)
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise DatabaseLoadError(f"cannot load CAN database {path!r}: {type(exc).__name__}: {detail}") from exc
    if not isinstance(db, cantools.database.can.Database):  # pragma: no cover - dbc format forced
        raise DatabaseLoadError(f"cannot load CAN database {path!r}: not a CAN database")
    if not db.messages:  # cantools accepts an empty or comment-only file
        raise DatabaseLoadError(f"cannot load CAN database {path!r}: it defines no messages")
    return db
