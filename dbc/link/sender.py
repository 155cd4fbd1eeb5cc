"""App frames onto a python-can bus: counted per ID, batched where the bus can, never raising."""

from __future__ import annotations

import logging
from typing import Iterable

import can

from dbc.frame import Frame
from dbc.link.lograte import RateLimitedLog

log = logging.getLogger(__name__)


class FrameSender:
    """Sends app frames on a python-can bus, counting them per ID; bus faults never raise.

    One ``can.Message`` per arbitration ID is built once and refilled for every send (the
    app's frames are valid by construction), which saves the constructor on the 2 ms path;
    interfaces that keep a reference to a sent message (none of python-can's synchronous
    ones do) would need ``reuse=False``. A bus with ``send_many`` (as
    :class:`~dbc.link.bus.SocketcandRawBus`) gets all frames of one call in one write.

    A refused send is counted in :attr:`errors`, kept in :attr:`last_error` and logged
    (rate-limited: a dead bus fails every cycle).
    """

    def __init__(self, bus: can.BusABC, *, reuse: bool = True, batch: bool = True) -> None:
        self.bus = bus
        self.reuse = reuse
        self._msgs: dict[int, can.Message] = {}
        self.sent: dict[int, int] = {}
        self.errors = 0
        self.last_error: str | None = None
        self._log = RateLimitedLog(log)
        send_many = getattr(bus, "send_many", None) if batch else None
        self._send_many = send_many if callable(send_many) else None

    def _message(self, f: Frame) -> can.Message:
        if not self.reuse:
            return can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=f.is_extended_id)
        m = self._msgs.get(f.can_id)
        if m is None or m.is_extended_id != f.is_extended_id:
            m = can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=f.is_extended_id)
            self._msgs[f.can_id] = m
        else:
            m.data = bytearray(f.data)
            m.dlc = len(f.data)
        return m

    def _refused(self, n: int, exc: Exception) -> None:
        self.errors += n
        self.last_error = f"{type(exc).__name__}: {exc}"
        self._log.warning("send", "%s: send refused (%d frame(s)): %s", self.bus, n, self.last_error)

    def send(self, frames: Iterable[Frame]) -> bool:
        """Send frames in order; False (and counted) if the bus refused one."""
        if self._send_many is not None:
            return self._send_batch(list(frames))
        ok = True
        for f in frames:
            try:
                self.bus.send(self._message(f))
            except (can.CanError, OSError, ValueError) as exc:
                self._refused(1, exc)
                ok = False
                continue
            self.sent[f.can_id] = self.sent.get(f.can_id, 0) + 1
        return ok

    def _send_batch(self, frames: list[Frame]) -> bool:
        if not frames:
            return True
        msgs = []
        in_batch: set[int] = set()
        for f in frames:
            if f.can_id in in_batch:  # the reused message already carries this batch's earlier frame
                msgs.append(can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=f.is_extended_id))
                continue
            in_batch.add(f.can_id)
            msgs.append(self._message(f))
        try:
            self._send_many(msgs)
        except (can.CanError, OSError, ValueError) as exc:
            self._refused(len(frames), exc)
            return False
        sent = self.sent
        for f in frames:
            sent[f.can_id] = sent.get(f.can_id, 0) + 1
        return True
