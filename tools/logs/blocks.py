"""A block of frames read from a log, as parallel numpy arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: frame kinds of :attr:`FrameBlock.kind`
CLASSIC, REMOTE, FD, ERROR = 0, 1, 2, 3


@dataclass
class FrameBlock:
    """Frames of one chunk of a log, in log order.

    Attributes
    ----------
    ts_text : ndarray of uint8, shape (n, width)
        Timestamp text in seconds as the CSV prints it, padded with zero bytes.
    key : ndarray of int64
        Frame key (:func:`tools.logs.decode.signals.frame_key`).
    dlc : ndarray of int16
        Payload length in bytes.
    payload : ndarray of uint64
        First eight payload bytes, byte 0 least significant, zero-padded.
    kind : ndarray of uint8
        CLASSIC, REMOTE, FD or ERROR.
    malformed : list of (int, str)
        The first malformed lines of the chunk: 1-based line number and text.
    n_malformed : int
        Malformed lines in the chunk (blank lines are not counted).
    """

    ts_text: np.ndarray
    key: np.ndarray
    dlc: np.ndarray
    payload: np.ndarray
    kind: np.ndarray
    malformed: list[tuple[int, str]] = field(default_factory=list)
    n_malformed: int = 0

    def __len__(self) -> int:
        return int(self.key.shape[0])

    def payload_bytes(self) -> np.ndarray:
        """Payloads as an (n, 8) uint8 matrix."""
        return self.payload.astype("<u8", copy=False).view(np.uint8).reshape(-1, 8)
