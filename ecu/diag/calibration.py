"""The calibration a tester may write: the beta table and the classifier's confirmation margin.

Held as the integers a C port stores (beta Q1.15 per level A..H, margin in the classifier
cost's LSB 2^-6 decade^2) with a CRC-32 over their big-endian bytes: the calibration
checksum the tester reads (DID 0xF1A1) and the ECU checks at power-on (the calibration
DTC when the stored block is corrupt).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from ecu.diag.errors import DiagError

N_LEVELS = 8
BETA_ONE_Q15 = 1 << 15
#: largest confirmation margin accepted [LSB 2^-6 decade^2] (100 decade^2, the classifier's own limit)
MARGIN_MAX_Q6 = 100 * 64
_FMT = ">8HH"
SIZE_BYTES = struct.calcsize(_FMT)


@dataclass(frozen=True)
class Calibration:
    """Writable calibration values.

    Attributes
    ----------
    beta_q15 : tuple of 8 int
        Hybrid weight beta for levels A..H, Q1.15, 0..32768.
    confirm_margin_q6 : int
        The classifier's confirmation margin, LSB 2^-6 decade^2, 0..MARGIN_MAX_Q6.
    """

    beta_q15: tuple[int, ...]
    confirm_margin_q6: int

    def __post_init__(self) -> None:
        b = self.beta_q15
        if not isinstance(b, tuple) or len(b) != N_LEVELS:
            raise DiagError(f"beta_q15 must be a tuple of {N_LEVELS} ints, got {b!r}")
        for k, v in enumerate(b):
            if not isinstance(v, int) or not 0 <= v <= BETA_ONE_Q15:
                raise DiagError(f"beta_q15[{k}] must be an int in [0, {BETA_ONE_Q15}], got {v!r}")
        m = self.confirm_margin_q6
        if not isinstance(m, int) or not 0 <= m <= MARGIN_MAX_Q6:
            raise DiagError(f"confirm_margin_q6 must be an int in [0, {MARGIN_MAX_Q6}], got {m!r}")

    @classmethod
    def from_physical(cls, beta_by_level: tuple[float, ...], confirm_margin: float) -> "Calibration":
        """From the configuration's floats (beta 0..1, margin in decade^2), rounded."""
        return cls(tuple(int(round(b * BETA_ONE_Q15)) for b in beta_by_level), int(round(confirm_margin * 64)))

    def beta_by_level(self) -> tuple[float, ...]:
        """Beta per level as floats (what :class:`ecu.config.EcuConfig` takes)."""
        return tuple(b / BETA_ONE_Q15 for b in self.beta_q15)

    @property
    def confirm_margin(self) -> float:
        """The margin in decade^2."""
        return self.confirm_margin_q6 / 64

    def to_bytes(self) -> bytes:
        """Big-endian: 8 x uint16 beta, uint16 margin."""
        return struct.pack(_FMT, *self.beta_q15, self.confirm_margin_q6)

    @classmethod
    def from_bytes(cls, data: bytes) -> "Calibration":
        """Inverse of :meth:`to_bytes`; DiagError on a wrong length or out-of-range value."""
        if len(data) != SIZE_BYTES:
            raise DiagError(f"calibration must be {SIZE_BYTES} bytes, got {len(data)}")
        *beta, margin = struct.unpack(_FMT, data)
        return cls(tuple(beta), margin)

    def checksum(self) -> int:
        """CRC-32 (IEEE 802.3, as zlib) of :meth:`to_bytes`."""
        return zlib.crc32(self.to_bytes()) & 0xFFFF_FFFF
