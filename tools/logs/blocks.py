"""A block of frames read from a log, as parallel numpy arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: frame kinds of :attr:`FrameBlock.kind`
CLASSIC, REMOTE, FD, ERROR = 0, 1, 2, 3
#: keys of frames: the CAN ID with bit 31 set for a 29-bit ID (the ID itself is below 2**29)
EXTENDED_KEY_BIT = 1 << 31


def frame_key(can_id: int, is_extended: bool) -> int:
    """Key of a frame ID: the ID, with bit 31 set for an extended (29-bit) ID."""
    return int(can_id) | (EXTENDED_KEY_BIT if is_extended else 0)


@dataclass
class FrameBlock:
    """Frames of one chunk of a log, in log order.

    Attributes
    ----------
    ts_text : ndarray of uint8, shape (n, width)
        Timestamp text in seconds as the CSV prints it, left-aligned; the bytes after a
        row's text (``ts_len``) are zero and never part of it.
    key : ndarray of int64
        Frame key (:func:`frame_key`).
    dlc : ndarray of int16
        Payload length in bytes.
    payload : ndarray of uint64
        First eight payload bytes, byte 0 least significant, zero-padded.
    kind : ndarray of uint8
        CLASSIC, REMOTE, FD or ERROR.
    ts_len : ndarray of int64
        Bytes of timestamp text in each row of ``ts_text`` (rows of one block may differ:
        ``9.998000`` then ``10.000000``).
    malformed : list of (int, str)
        The first malformed lines of the chunk: 1-based line number and text.
    n_malformed : int
        Malformed lines in the chunk (blank lines are not counted).
    first_malformed_row : int or None
        Rows of the block that come before its first malformed line (None: none is).
    """

    ts_text: np.ndarray
    key: np.ndarray
    dlc: np.ndarray
    payload: np.ndarray
    kind: np.ndarray
    ts_len: np.ndarray
    malformed: list[tuple[int, str]] = field(default_factory=list)
    n_malformed: int = 0
    first_malformed_row: int | None = None

    def __len__(self) -> int:
        return int(self.key.shape[0])

    def timestamps_s(self) -> np.ndarray:
        """Timestamps [s] as float64 (the text parsed; its zero padding ends each row's text)."""
        width = self.ts_text.shape[1]
        if len(self) == 0 or width == 0:
            return np.zeros(len(self))
        return np.ascontiguousarray(self.ts_text).view(f"S{width}").ravel().astype(np.float64)

    def timestamps_us(self) -> np.ndarray:
        """Timestamps in whole microseconds (int64), exact for the 6-digit text of candump -L."""
        return np.rint(self.timestamps_s() * 1e6).astype(np.int64)

    def payload_bytes(self) -> np.ndarray:
        """Payloads as an (n, 8) uint8 matrix."""
        return self.payload.astype("<u8", copy=False).view(np.uint8).reshape(-1, 8)
