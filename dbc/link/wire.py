"""The socketcand raw-mode wire format, client side: commands out, frames in.

socketcand (linux-can/socketcand, ``doc/protocol.md``) and the SIL hub speak ASCII elements
``< word args... >`` over TCP with no line terminator. A client in raw mode

- is greeted with ``< hi >``, sends ``< open CHANNEL >`` (answer ``< ok >``), then
  ``< rawmode >`` (answer ``< ok >``);
- sends ``< send ID DLC B0 .. >``: ID in hex (3 digits standard, 8 extended), DLC 0..8, one
  hex token per data byte;
- receives ``< frame ID SECONDS.MICROS HEXDATA >`` (data as hex pairs run together, nothing
  between the stamp and `` >`` for an empty frame) and ``< error ... >``: an error frame
  (``< error ID SECONDS.MICROS >``) or a message about a command the server refused.

Pure functions and a parser object, no sockets: :class:`~dbc.link.bus.SocketcandRawBus`
does the I/O. The frame parser splits a whole TCP read at once and caches the ID tokens, so
a received frame costs one ``split`` of its element, one hex decode and the
``can.Message``.
"""

from __future__ import annotations

import binascii
from collections import deque
from typing import Final

import can

HI: Final = b"< hi >"
OK: Final = b"< ok >"
RAWMODE: Final = b"< rawmode >"
#: an element longer than this without its ``>`` is garbage (a classic ``frame`` is ~45 bytes)
MAX_ELEMENT_BYTES: Final = 4096

MAX_STD_ID: Final = 0x7FF
MAX_EXT_ID: Final = 0x1FFFFFFF
_DLC: Final = tuple(b"%d " % n for n in range(9))
_HEADS_MAX: Final = 4096
_heads: dict[int, bytes] = {}


class WireError(can.CanOperationError, ValueError):
    """A message that socketcand raw mode cannot carry (remote, CAN FD, ID out of range)."""


def open_command(channel: str) -> bytes:
    """``< open CHANNEL >``."""
    if not channel or any(c.isspace() or c in "<>" for c in channel):
        raise ValueError(f"channel must be a name without spaces or angle brackets, got {channel!r}")
    return b"< open " + channel.encode("ascii") + b" >"


def _head(can_id: int, is_extended_id: bool) -> bytes:
    if is_extended_id:
        if not 0 <= can_id <= MAX_EXT_ID:
            raise WireError(f"extended arbitration_id 0x{can_id:X} exceeds 0x1FFFFFFF")
        head = b"< send %08X " % can_id
        key = can_id | 0x80000000
    else:
        if not 0 <= can_id <= MAX_STD_ID:
            raise WireError(f"standard arbitration_id 0x{can_id:X} exceeds 0x7FF")
        head = b"< send %03X " % can_id
        key = can_id
    if len(_heads) < _HEADS_MAX:
        _heads[key] = head
    return head


def send_command(msg: can.Message) -> bytes:
    """One ``< send ID DLC B0 .. >`` for ``msg``.

    An error frame goes out as a data frame of its ID (socketcand has no client-side form
    for one; python-can's socketcand client does the same). Raises :class:`WireError` for what
    raw mode cannot carry at all: remote frames, CAN FD, more than 8 bytes, an ID out of range.
    """
    if msg.is_remote_frame or msg.is_fd:
        raise WireError("socketcand raw mode carries classic data frames only (no remote or CAN FD frames)")
    data = msg.data
    if msg.dlc != len(data):
        data = data[:msg.dlc]
    n = len(data)
    if n > 8:
        raise WireError(f"dlc {n} exceeds 8 (classic CAN)")
    can_id = msg.arbitration_id
    head = _heads.get(can_id | 0x80000000 if msg.is_extended_id else can_id)
    if head is None:
        head = _head(can_id, msg.is_extended_id)
    return head + _DLC[n] + data.hex(" ").encode("ascii") + b" >"


class FrameParser:
    """Turns the byte stream of a raw-mode connection into ``can.Message`` objects.

    :meth:`feed` takes whatever one TCP read returned; complete ``frame`` (and error-frame)
    elements land in :attr:`messages` in order, the rest of a split element waits for the
    next read. Other elements (``< error >`` text from the server, anything unexpected) land
    in :attr:`notices` for the bus to log; unparseable ones are counted in :attr:`bad_elements`.

    Parameters
    ----------
    channel : str
        Set as ``Message.channel`` of every message.
    """

    def __init__(self, channel: str) -> None:
        self.channel = channel
        self.messages: deque[can.Message] = deque()
        self.notices: list[bytes] = []
        self.bad_elements = 0
        self._rest = b""
        self._ids: dict[bytes, tuple[int, bool]] = {}

    def feed(self, chunk: bytes) -> None:
        """Parse one read's bytes (see the class doc)."""
        parts = (self._rest + chunk if self._rest else chunk).split(b">")
        rest = parts.pop()
        if len(rest) > MAX_ELEMENT_BYTES:
            self.bad_elements += 1
            self.notices.append(rest[:64])
            rest = b""
        self._rest = rest
        append = self.messages.append
        channel = self.channel
        ids = self._ids
        for part in parts:
            start = part.find(b"<")
            fields = part[start + 1:].split() if start >= 0 else None
            if not fields:
                self.bad_elements += 1
                self.notices.append(part[:64])
                continue
            kind = fields[0]
            if kind == b"frame" and 3 <= len(fields) <= 4:
                ident = fields[1]
                known = ids.get(ident)
                try:
                    if known is None:
                        known = _parse_id(ident)
                        if len(ids) < _HEADS_MAX:
                            ids[ident] = known
                    data = binascii.a2b_hex(fields[3]) if len(fields) == 4 else b""
                    stamp = float(fields[2])
                except (ValueError, binascii.Error):
                    self.bad_elements += 1
                    self.notices.append(part[:64])
                    continue
                # positional: (timestamp, arbitration_id, is_extended_id, is_remote_frame,
                # is_error_frame, channel, dlc, data); keywords cost a third of the frame here
                append(can.Message(stamp, known[0], known[1], False, False, channel, None, data))
            elif kind == b"error":
                msg = _error_frame(fields, channel)
                if msg is None:
                    self.notices.append(part[start:] + b">")
                else:
                    append(msg)
            else:
                self.notices.append(part[start:] + b">")

    def next_element(self) -> bytes | None:
        """The next complete element of the buffered bytes (the handshake's), or None."""
        end = self._rest.find(b">")
        if end < 0:
            return None
        element, self._rest = self._rest[:end + 1], self._rest[end + 1:]
        start = element.find(b"<")
        return element[start:] if start >= 0 else element

    def buffer(self, chunk: bytes) -> None:
        """Keep bytes without parsing them (the handshake reads elements one at a time)."""
        self._rest += chunk

    def take_buffered(self) -> None:
        """Parse what :meth:`buffer` kept (frames that came right behind the handshake)."""
        rest, self._rest = self._rest, b""
        if rest:
            self.feed(rest)


def _parse_id(token: bytes) -> tuple[int, bool]:
    """``(arbitration_id, is_extended_id)`` of a frame's ID token (8 hex digits: extended)."""
    if not token.isalnum():  # int() would also take '0x', '_' and signs
        raise ValueError(f"bad CAN ID {token[:16]!r}")
    return int(token, 16), len(token) != 3


def _error_frame(fields: list[bytes], channel: str) -> can.Message | None:
    """``< error ID SECONDS.MICROS ... >`` as an error frame; None for a server's error text."""
    if len(fields) < 3:
        return None
    try:
        class_id = int(fields[1], 16) if fields[1].isalnum() else None
        stamp = float(fields[2])
    except ValueError:
        return None
    if class_id is None:
        return None
    return can.Message(timestamp=stamp, arbitration_id=class_id & MAX_EXT_ID, is_extended_id=True,
                       is_error_frame=True, channel=channel, is_rx=True)
