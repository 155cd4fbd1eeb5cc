"""AUTOSAR SecOC-style authentication of the damper command: truncated AES-128-CMAC, freshness.

E2E protects against a corrupt or lost frame; it cannot tell the ECU from another sender
with the same CRC code. With SecOC on, the ECU sends ``ECU_DamperCmdSecured`` instead of
``ECU_DamperCmd`` and the plant applies nothing else (``docs/can-matrix.md#secoc``):

- **authentic PDU**: bytes 0..3 (CmdStatus, I_Front_mA, I_Rear_mA);
- **freshness value** (FV): the plant cycle the command answers, as a 32-bit count: the ECU
  unwraps the plant's 16-bit CycleCounter, the plant uses its own cycle index. Only its low
  8 bits travel (byte 4, ``FreshnessValue``); the receiver rebuilds the full value from them
  and its own cycle (:meth:`SecOcVerifier.verify`);
- **MAC**: AES-128-CMAC (NIST SP 800-38B, ``cryptography``'s implementation) over
  ``data ID (2 bytes, big-endian: the CAN ID) || authentic PDU || full FV (4 bytes,
  big-endian)``, truncated to its 24 most significant bits (bytes 5..7, ``SecOC_MAC``), as
  AUTOSAR's profile 1 ("24Bit-CMAC-8Bit-FV") does on classic CAN.

The receiver accepts a frame when its MAC verifies for a full FV inside the acceptance
window (the current cycle back to ``window`` cycles: 0 in lockstep, where the command must
answer the current cycle) and newer than the last FV it accepted: a replayed command (an old
FV, or the current one again) and a spoofed one (no key: a 2^-24 chance per frame to hit the
MAC) are never applied. The secured frame carries no E2E header: the 24-bit MAC detects
corruption better than CRC-8 (2^-24 against 2^-8 undetected) and the FV replaces the alive
counter.

The key is 16 bytes from a file (:func:`load_key`), raw or as 32 hex digits. The library is
an optional extra (``pip install 'cdc-sil[secoc]'``), imported only when SecOC is used.
"""

from __future__ import annotations

import enum
import os
import string
from typing import NamedTuple

from dbc.errors import DbcError

__all__ = ["SecOcError", "SecOcStatus", "KEY_BYTES", "MAC_BITS", "FV_TX_BITS", "load_key", "cmac24",
           "SecOcSigner", "SecOcVerifier", "Verified"]

#: AES-128 key length [bytes]
KEY_BYTES = 16
#: truncated MAC length on the bus [bits]
MAC_BITS = 24
#: freshness value bits on the bus (its low bits)
FV_TX_BITS = 8
_FV_MOD = 1 << FV_TX_BITS
_FV_FULL_MASK = 0xFFFFFFFF
#: the authentic PDU (bytes 0..3), the FV byte and the MAC bytes of ECU_DamperCmdSecured
AUTHENTIC = slice(0, 4)
FV_BYTE = 4
MAC = slice(5, 8)


class SecOcError(DbcError, ValueError):
    """A SecOC key file or setting is unusable (the message names the file or the field)."""


class SecOcStatus(enum.IntEnum):
    """What the verification of one secured frame found."""

    OK = 0  #: MAC right, freshness inside the window and new
    MAC_FAILED = 1  #: no full FV in the window makes the MAC verify: forged or corrupt
    NOT_FRESH = 2  #: the MAC verifies only for a FV already accepted or older: a replay
    WRONG_LENGTH = 3


class Verified(NamedTuple):
    status: SecOcStatus
    freshness: int | None  #: the full FV the MAC verified for (None when it did not)


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 16-byte AES key of a key file: 16 raw bytes, or 32 hex digits (whitespace ignored).

    Raises
    ------
    SecOcError
        The file is missing or unreadable, or holds anything else (one line naming the file).
    """
    try:
        with open(path, "rb") as fh:
            data = fh.read(4096)
    except OSError as exc:
        raise SecOcError(f"--secoc-key {os.fspath(path)}: cannot read the key file: {exc.strerror or exc}") from None
    if len(data) == KEY_BYTES:
        return bytes(data)
    text = "".join(data.decode("ascii", "replace").split())
    if len(text) == 2 * KEY_BYTES and all(ch in string.hexdigits for ch in text):
        return bytes.fromhex(text)
    raise SecOcError(f"--secoc-key {os.fspath(path)}: need {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hex digits "
                     f"(an AES-128 key), got {len(data)} bytes")


def _cmac_factory(key: bytes):
    if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_BYTES:
        raise SecOcError(f"SecOC key must be {KEY_BYTES} bytes, got {len(key) if hasattr(key, '__len__') else key!r}")
    try:
        from cryptography.hazmat.primitives import cmac
        from cryptography.hazmat.primitives.ciphers import algorithms
    except ImportError as exc:  # the optional extra is missing
        raise SecOcError("SecOC needs the 'cryptography' package: pip install 'cdc-sil[secoc]'") from exc
    algo = algorithms.AES(bytes(key))

    def mac(message: bytes) -> bytes:
        c = cmac.CMAC(algo)
        c.update(message)
        return c.finalize()

    return mac


def cmac24(key: bytes, data_id: int, authentic: bytes, freshness: int) -> bytes:
    """The 3-byte truncated AES-128-CMAC of ``data_id || authentic || freshness`` (module doc)."""
    return _cmac_factory(key)(_message(data_id, authentic, freshness))[: MAC_BITS // 8]


def _message(data_id: int, authentic: bytes, freshness: int) -> bytes:
    return data_id.to_bytes(2, "big") + bytes(authentic) + (freshness & _FV_FULL_MASK).to_bytes(4, "big")


class SecOcSigner:
    """The sender's side: the FV byte and the MAC into a secured payload.

    Parameters
    ----------
    key : bytes
        16-byte AES-128 key.
    data_id : int
        The secured message's data ID (its CAN ID).
    """

    def __init__(self, key: bytes, data_id: int) -> None:
        self._mac = _cmac_factory(key)
        self.data_id = int(data_id)

    def sign(self, payload: bytes, freshness: int) -> bytes:
        """``payload`` (8 bytes, authentic PDU in bytes 0..3) with FV byte and MAC filled in."""
        buf = bytearray(payload)
        buf[FV_BYTE] = freshness % _FV_MOD
        buf[MAC] = self._mac(_message(self.data_id, bytes(buf[AUTHENTIC]), freshness))[: MAC_BITS // 8]
        return bytes(buf)


class SecOcVerifier:
    """The receiver's side: rebuild the full FV, check the window and the MAC, refuse replays.

    Parameters
    ----------
    key : bytes
        16-byte AES-128 key.
    data_id : int
        The secured message's data ID (its CAN ID).
    window : int
        Acceptance window [cycles]: a command may answer the current cycle or up to this many
        before it (0: the current cycle only, lockstep); at most 2^8 - 1.
    length : int
        The secured frame's DLC.

    Attributes
    ----------
    last_accepted : int or None
        The full FV of the last frame accepted (:meth:`accept`).
    """

    def __init__(self, key: bytes, data_id: int, *, window: int = 0, length: int = 8) -> None:
        if not 0 <= window < _FV_MOD:
            raise SecOcError(f"SecOC acceptance window must be 0..{_FV_MOD - 1} cycles, got {window}")
        self._mac = _cmac_factory(key)
        self.data_id = int(data_id)
        self.window = int(window)
        self.length = int(length)
        self.last_accepted: int | None = None

    def reset(self) -> None:
        self.last_accepted = None

    def verify(self, data: bytes, cycle: int) -> Verified:
        """Verify ``data`` received in plant cycle ``cycle`` (the receiver's full count); no state change.

        The full FV is the newest value at or before ``cycle`` whose low 8 bits are the FV byte;
        outside the window, or not newer than :attr:`last_accepted`, it is refused (NOT_FRESH
        when the MAC verifies for it: a replay).
        """
        if len(data) != self.length:
            return Verified(SecOcStatus.WRONG_LENGTH, None)
        fv_low = data[FV_BYTE]
        fv = cycle - ((cycle - fv_low) % _FV_MOD)
        if fv < 0 or not self._mac_ok(data, fv):
            return Verified(SecOcStatus.MAC_FAILED, None)
        if cycle - fv > self.window or (self.last_accepted is not None and fv <= self.last_accepted):
            return Verified(SecOcStatus.NOT_FRESH, fv)
        return Verified(SecOcStatus.OK, fv)

    def accept(self, freshness: int) -> None:
        """Record ``freshness`` as used (a frame with it was applied)."""
        self.last_accepted = freshness

    def _mac_ok(self, data: bytes, fv: int) -> bool:
        import hmac

        want = self._mac(_message(self.data_id, bytes(data[AUTHENTIC]), fv))[: MAC_BITS // 8]
        return hmac.compare_digest(want, bytes(data[MAC]))
