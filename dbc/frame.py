"""The frame type of the app layers: frames in, frames out, no python-can objects.

The app layers (``plant.app``, ``ecu.app``) are pure and never see python-can; the node
layer converts between :class:`Frame` and ``can.Message``.
"""

from __future__ import annotations

from typing import NamedTuple


class Frame(NamedTuple):
    """A classic CAN data frame with an 11-bit identifier.

    Attributes
    ----------
    can_id : int
        Arbitration ID (0..0x7FF for this matrix; extended IDs are rejected by receivers).
    data : bytes
        Payload, 0..8 bytes.
    is_extended_id : bool
        True for a 29-bit identifier (never sent by this project, counted as unknown when received).
    is_error_frame : bool
        True for an error frame reported by the bus driver.
    """

    can_id: int
    data: bytes
    is_extended_id: bool = False
    is_error_frame: bool = False
