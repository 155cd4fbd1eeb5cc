"""A udsoncan client over can-isotp on a python-can bus, configured for the ECU's DIDs and DTCs.

:func:`open_client` is a context manager: a ``can.Notifier`` on the bus, an
``isotp.NotifierBasedCanStack`` on the DBC's physical request/response IDs (other readers of
the same bus keep working), udsoncan's ``PythonIsoTpConnection`` and a ``Client`` whose
``data_identifiers`` decode every DID of the ECU (:mod:`ecu.diag.dids`) and whose
``security_algo`` is the ECU's documented key function. The bus stays the caller's.
"""

from __future__ import annotations

import contextlib
import struct
from typing import TYPE_CHECKING, Iterator

import dbc
from ecu.diag import dids as D
from ecu.diag.security import key_for_seed
from ecu.diag.transport import PADDING_BYTE

if TYPE_CHECKING:
    import can
    from udsoncan.client import Client

#: DID names of ``cdc-sil diag read/write`` -> DID
DID_NAMES: dict[str, int] = {
    "sw-version": D.DID_SW_VERSION, "cal-id": D.DID_CAL_ID, "cal-checksum": D.DID_CAL_CHECKSUM,
    "level": D.DID_LEVEL, "log-gd": D.DID_LOG_GD, "beta": D.DID_BETA, "currents": D.DID_CURRENTS,
    "speed": D.DID_SPEED, "fault-counters": D.DID_FAULT_COUNTERS, "beta-table": D.DID_BETA_TABLE,
    "confirm-margin": D.DID_CONFIRM_MARGIN,
}
_STRUCT = {D.DID_CAL_CHECKSUM: ">L", D.DID_LEVEL: ">B", D.DID_LOG_GD: ">h", D.DID_BETA: ">H",
           D.DID_CURRENTS: ">HH", D.DID_SPEED: ">H", D.DID_FAULT_COUNTERS: ">8H", D.DID_BETA_TABLE: ">8H",
           D.DID_CONFIRM_MARGIN: ">H"}


def _codecs() -> dict:
    import udsoncan

    class Ascii(udsoncan.DidCodec):
        """ASCII, NUL padded to 16 bytes."""

        def encode(self, text: str) -> bytes:
            return D.ascii_field(text)

        def decode(self, data: bytes) -> str:
            return data.rstrip(b"\0").decode("ascii", "replace")

        def __len__(self) -> int:
            return 16

    class Raw(udsoncan.DidCodec):
        """The bytes as they come (a DID this tester does not know; read it alone)."""

        def encode(self, value: bytes) -> bytes:
            return bytes(value)

        def decode(self, data: bytes) -> bytes:
            return bytes(data)

        def __len__(self) -> int:
            raise udsoncan.DidCodec.ReadAllRemainingData

    class Struct(udsoncan.DidCodec):
        """Big-endian integers; a tuple for several (struct format)."""

        def __init__(self, fmt: str) -> None:
            self.fmt = fmt

        def encode(self, value) -> bytes:
            return struct.pack(self.fmt, *(value if isinstance(value, (tuple, list)) else (value,)))

        def decode(self, data: bytes):
            v = struct.unpack(self.fmt, data)
            return v[0] if len(v) == 1 else v

        def __len__(self) -> int:
            return struct.calcsize(self.fmt)

    out: dict = {D.DID_SW_VERSION: Ascii(), D.DID_CAL_ID: Ascii()}
    out.update({"raw": Raw()})
    out.update({did: Struct(fmt) for did, fmt in _STRUCT.items()})
    return out


def add_raw_did(client: "Client", did: int) -> None:
    """Let ``client`` read ``did`` as raw bytes (a DID without a codec here)."""
    dids = client.config["data_identifiers"]
    if did not in dids:
        dids[did] = dids["raw"]


def security_algo(level: int, seed: bytes, params=None) -> bytes:
    """udsoncan's ``security_algo``: the ECU's level-1 key (:func:`ecu.diag.security.key_for_seed`)."""
    return key_for_seed(int.from_bytes(seed, "big")).to_bytes(4, "big")


def client_config(timeout_s: float = 2.0) -> dict:
    """udsoncan client configuration for this ECU."""
    import udsoncan.configs

    cfg = dict(udsoncan.configs.default_client_config)
    cfg.update(data_identifiers=_codecs(), security_algo=security_algo, request_timeout=timeout_s,
               p2_timeout=timeout_s, p2_star_timeout=timeout_s, use_server_timing=False,
               dtc_snapshot_did_size=2)
    return cfg


@contextlib.contextmanager
def open_client(bus: "can.BusABC", *, timeout_s: float = 2.0, db=None, listeners=()) -> Iterator["Client"]:
    """A connected udsoncan ``Client`` to the ECU on ``bus`` (see the module doc); the
    ``listeners`` (python-can ``Listener`` objects) get every frame the notifier reads too."""
    import can
    import isotp
    from udsoncan.client import Client
    from udsoncan.connections import PythonIsoTpConnection

    ids = dict(dbc.DIAG_IDS)
    if db is not None:
        ids = {n: db.get_message_by_name(n).frame_id for n in ids}
    address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=ids[dbc.MSG_DIAG_REQ_PHYS],
                            rxid=ids[dbc.MSG_DIAG_RESP])
    params = {"tx_padding": PADDING_BYTE, "tx_data_min_length": 8, "stmin": 0, "blocksize": 8,
              "rx_flowcontrol_timeout": 1000, "rx_consecutive_frame_timeout": 1000}
    notifier = can.Notifier(bus, list(listeners), timeout=0.05)
    try:
        stack = isotp.NotifierBasedCanStack(bus, notifier, address=address, params=params)
        conn = PythonIsoTpConnection(stack, name="cdc-sil-tester")
        with Client(conn, config=client_config(timeout_s), request_timeout=timeout_s) as client:
            yield client
    finally:
        notifier.stop()
