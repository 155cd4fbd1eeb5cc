"""Received python-can messages into the app layer's frames."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbc.frame import Frame

if TYPE_CHECKING:
    import can


def frame_of(msg: "can.Message") -> Frame:
    """The app-layer frame of a received python-can message."""
    return Frame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id, msg.is_error_frame)
