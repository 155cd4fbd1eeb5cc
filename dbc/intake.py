"""The receive front end: each received frame classified, CRC-checked and decoded once.

A node looks at a received frame more than once: the lockstep ECU decides from the axle
frame whether to step and at which time, the lockstep plant whether the command answers the
cycle it waits for, and then their apps consume the same frames. :class:`FrameIntake` does
the work that depends on the frame alone, once, where the frame enters: what kind of frame
it is, the E2E length and CRC check (:func:`dbc.e2e.integrity`) and the raw decode into the
message's named fields. The result, a :class:`Received`, is what the driver decides on and
what the app consumes; the receiver state (counter sequence, window, deadline) stays with
the app, which passes the precomputed integrity to
:meth:`dbc.e2e.E2EReceiver.check_verified`.

Nothing here keeps state or raises on bus input: the same frame gives the same record.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from typing import Any, NamedTuple

from dbc.codec import RawCodec, RawFrameCodec
from dbc.e2e import DATA_IDS, E2EStatus, integrity

__all__ = ["RxKind", "Received", "FrameIntake"]


class RxKind(enum.IntEnum):
    """What a received object is, as far as the frame itself tells."""

    CONSUMED = 0  #: a message of the matrix this node consumes: integrity checked, fields decoded
    IGNORED = 1  #: a message of the matrix this node does not consume (no check, no decode)
    OWN_ID = 6  #: a message only this node sends (the DBC's sender): another sender masquerades
    UNKNOWN_ID = 2  #: an ID not in the matrix, or an extended (29-bit) ID
    ERROR_FRAME = 3  #: an error frame reported by the bus driver
    MALFORMED = 4  #: a frame whose payload is not bytes (never from a bus; from a caller's bug)
    NOT_A_FRAME = 5  #: not a frame at all (no ID, unhashable ID ...)


class Received(NamedTuple):
    """One received frame, checked and decoded once (:meth:`FrameIntake.__call__`).

    Attributes
    ----------
    frame : Frame
        The frame as it arrived (any object for NOT_A_FRAME).
    kind : RxKind
    can_id : int or None
        Its arbitration ID (None for NOT_A_FRAME).
    codec : RawFrameCodec or None
        Its message's codec for CONSUMED, IGNORED and OWN_ID (``codec.name``, ``codec.frame_id``).
    integrity : E2EStatus or None
        For CONSUMED: OK, WRONGLENGTH or WRONGCRC (:func:`dbc.e2e.integrity`).
    fields : NamedTuple or None
        For CONSUMED with the right length: the raw integers by signal name, also when the
        CRC is wrong (a receiver may still need the counter of a corrupt frame).
    """

    frame: Any
    kind: RxKind
    can_id: int | None = None
    codec: RawFrameCodec | None = None
    integrity: E2EStatus | None = None
    fields: Any = None


_CONSUMED, _IGNORED, _UNKNOWN, _ERROR, _MALFORMED, _NOT_A_FRAME, _OWN = (
    RxKind.CONSUMED, RxKind.IGNORED, RxKind.UNKNOWN_ID, RxKind.ERROR_FRAME, RxKind.MALFORMED,
    RxKind.NOT_A_FRAME, RxKind.OWN_ID)
_OK, _WRONGLENGTH = E2EStatus.OK, E2EStatus.WRONGLENGTH
_new = tuple.__new__


class FrameIntake:
    """Classifies, checks and decodes received frames for a node that consumes ``consumed``.

    Parameters
    ----------
    codec : RawCodec
        The matrix's raw codec (its messages and named fields).
    consumed : iterable of str
        Names of the messages this node acts on; other messages of the matrix are IGNORED
        (as a hardware acceptance filter would drop them) without a CRC check or decode.
    node : str, optional
        The node's name in the DBC (``"ECU"``, ``"PLANT"``): frames of the messages it is the
        sender of come out OWN_ID (no bus echoes a node's own frames back to it, so such a
        frame comes from another sender), without a check or decode.
    """

    def __init__(self, codec: RawCodec, consumed: Iterable[str], node: str | None = None) -> None:
        self.codec = codec
        names = tuple(consumed)
        # per consumed 11-bit ID: (codec, E2E data ID, DLC, decode)
        self._consumed = {codec[n].frame_id: (codec[n], DATA_IDS.get(n), codec[n].length, codec[n].decode_raw)
                          for n in names}
        own = frozenset(m.name for m in codec.db.messages if node is not None and node in m.senders)
        self._ignored = {m.frame_id: (codec[m.name], _OWN if m.name in own else _IGNORED) for m in codec.db.messages
                         if m.frame_id not in self._consumed and not m.is_extended_frame}
        self.consumed: frozenset[str] = frozenset(names)
        #: names of the messages only this node sends (OWN_ID when received)
        self.own: frozenset[str] = own

    def __call__(self, frame: Any) -> Received:
        """The :class:`Received` of ``frame`` (never raises)."""
        try:
            can_id = frame.can_id
            if frame.is_error_frame:
                hash(can_id)
                return Received(frame, _ERROR, can_id)
            data = frame.data
            if not isinstance(data, (bytes, bytearray)):
                hash(can_id)
                return Received(frame, _MALFORMED, can_id)
            extended = bool(frame.is_extended_id)
            entry = None if extended else self._consumed.get(can_id)
            if entry is None:
                ignored = None if extended else self._ignored.get(can_id)
                if ignored is not None:
                    return Received(frame, ignored[1], can_id, ignored[0])
                hash(can_id)
                return Received(frame, _UNKNOWN, can_id)
        except (AttributeError, TypeError, ValueError):
            return Received(frame, _NOT_A_FRAME)
        codec, data_id, length, decode = entry
        if len(data) != length:
            return Received(frame, _CONSUMED, can_id, codec, _WRONGLENGTH)
        if data_id is None:  # a message without E2E (authenticated by SecOC instead): length only
            return Received(frame, _CONSUMED, can_id, codec, _OK, decode(data))
        # the record of every input frame, made without the NamedTuple's Python-level __new__
        return _new(Received, (frame, _CONSUMED, can_id, codec, integrity(data_id, length, data), decode(data)))
