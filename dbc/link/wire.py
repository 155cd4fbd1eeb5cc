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
ERROR: Final = b"< error "
#: an element longer than this without its ``>`` is garbage (a classic ``frame`` is ~45 bytes)
MAX_ELEMENT_BYTES: Final = 4096
#: notices (server texts, bad elements) kept between two reports of the bus; more are counted only
MAX_NOTICES: Final = 16
#: longest ``SECONDS.MICROS`` stamp taken (socketcand's ``%ld.%06ld`` is at most 26 characters)
_STAMP_MAX: Final = 26
_HEX_DIGITS: Final = b"0123456789abcdefABCDEF"

MAX_STD_ID: Final = 0x7FF
MAX_EXT_ID: Final = 0x1FFFFFFF
_DLC: Final = tuple(b"%d " % n for n in range(9))
_HEADS_MAX: Final = 4096
_heads: dict[int, bytes] = {}


class WireError(can.CanOperationError, ValueError):
    """A message that socketcand raw mode cannot carry (remote, CAN FD, ID out of range)."""


#: what the SIL hub's refusal says when the client should simply connect again (its handshake
#: slot went to a newer connection): ``< error ... try again >``
TRY_AGAIN: Final = b"try again"
#: a hub token: letters and digits (``secrets.token_hex`` writes 32 of them)
_TOKEN_CHARS: Final = frozenset("0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ")


def auth_command(token: str) -> bytes:
    """``< auth TOKEN >``: the SIL hub's extension that gives the run's own clients their
    reserved slots; sent before anything else (socketcand has no such command)."""
    if not 16 <= len(token) <= 128 or not set(token) <= _TOKEN_CHARS:
        raise ValueError("a hub token is 16 to 128 letters and digits")
    return b"< auth " + token.encode("ascii") + b" >"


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
    in :attr:`notices` for the bus to log.

    The server is not trusted: a ``frame`` element is taken only if it is exactly what
    socketcand writes (ID of 3 hex digits up to 7FF or 8 up to 1FFFFFFF, a ``SECONDS.MICROS``
    stamp, 0..8 data bytes as hex pairs). Anything else (a malformed or oversized frame, text
    outside ``< >``, a stray ``>``, an element longer than :data:`MAX_ELEMENT_BYTES`) is
    counted in :attr:`bad_elements` and skipped, and parsing goes on at the next element: a
    hostile server can waste its own bytes, not close the connection or grow the buffers
    (the unparsed rest is at most :data:`MAX_ELEMENT_BYTES`, :attr:`notices` at most
    :data:`MAX_NOTICES` between two reports).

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
        self._skipping = False  # inside an oversized element: discard up to its '>'
        self._ids: dict[bytes, tuple[int, bool]] = {}

    def _bad(self, text: bytes) -> None:
        self.bad_elements += 1
        if len(self.notices) < MAX_NOTICES:
            self.notices.append(text[:64])

    def feed(self, chunk: bytes) -> None:
        """Parse one read's bytes (see the class doc)."""
        data = self._rest + chunk if self._rest else chunk
        if self._skipping:  # the rest of an oversized element (already counted) up to its end
            end, start = data.find(b">"), data.find(b"<")
            if 0 <= start and (end < 0 or start < end):
                data = data[start:]  # a new element begins before the old one ended
            elif end < 0:
                self._rest = b""
                return
            else:
                data = data[end + 1:]
            self._skipping = False
        parts = data.split(b">")
        rest = parts.pop()
        if len(rest) > MAX_ELEMENT_BYTES:
            self._bad(rest)
            rest = b""
            self._skipping = True
        self._rest = rest
        append = self.messages.append
        channel = self.channel
        ids = self._ids
        # the hub stamps every frame of one of its reads alike: check and convert a stamp once
        last_stamp, last_t = b"", 0.0
        for part in parts:
            # the last '<' starts the element: text before it is garbage (or the head of an
            # element the server never closed), and must not swallow the frame behind it
            start = part.rfind(b"<")
            if start < 0:
                self._bad(part)
                continue
            if start and part[:start].strip():
                self._bad(part[:start])
            fields = part[start + 1:].split()
            if not fields:
                self._bad(part)
                continue
            kind = fields[0]
            if kind == b"frame":
                n = len(fields)
                if n != 3 and n != 4:
                    self._bad(part[start:])
                    continue
                ident = fields[1]
                known = ids.get(ident)
                if known is None:
                    known = _parse_id(ident)
                    if known is None:
                        self._bad(part[start:])
                        continue
                    if len(ids) < _HEADS_MAX:
                        ids[ident] = known
                stamp = fields[2]
                if stamp != last_stamp:
                    if len(stamp) > _STAMP_MAX or not stamp.replace(b".", b"", 1).isdigit():
                        self._bad(part[start:])
                        continue
                    last_stamp, last_t = stamp, float(stamp)
                if n == 4:
                    hexdata = fields[3]
                    if len(hexdata) > 16:
                        self._bad(part[start:])
                        continue
                    try:
                        payload = binascii.a2b_hex(hexdata)
                    except (ValueError, binascii.Error):
                        self._bad(part[start:])
                        continue
                else:
                    payload = b""
                # positional: (timestamp, arbitration_id, is_extended_id, is_remote_frame,
                # is_error_frame, channel, dlc, data); keywords cost a third of the frame here
                append(can.Message(last_t, known[0], known[1], False, False, channel, None, payload))
            elif kind == b"error":
                msg = _error_frame(fields, channel)
                if msg is not None:
                    append(msg)
                elif len(self.notices) < MAX_NOTICES:
                    self.notices.append(part[start:start + 64] + b">")
            elif len(self.notices) < MAX_NOTICES:
                self.notices.append(part[start:start + 64] + b">")

    def buffered(self) -> int:
        """Bytes kept for the next :meth:`feed` or :meth:`next_element`."""
        return len(self._rest)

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


def _parse_id(token: bytes) -> tuple[int, bool] | None:
    """``(arbitration_id, is_extended_id)`` of a frame's ID token, None if socketcand would not
    write it: 3 hex digits up to 7FF (standard) or 8 up to 1FFFFFFF (extended)."""
    n = len(token)
    if (n != 3 and n != 8) or token.strip(_HEX_DIGITS):  # int() would also take '0x', '_', signs
        return None
    value = int(token, 16)
    if value > (MAX_STD_ID if n == 3 else MAX_EXT_ID):
        return None
    return value, n == 8


def _error_frame(fields: list[bytes], channel: str) -> can.Message | None:
    """``< error CLASS SECONDS.MICROS ... >`` (class as 8 hex digits, as socketcand writes it)
    as an error frame; None for anything else (a server's error text)."""
    if len(fields) < 3:
        return None
    token, stamp = fields[1], fields[2]
    if len(token) != 8 or token.strip(_HEX_DIGITS):
        return None
    if len(stamp) > _STAMP_MAX or not stamp.replace(b".", b"", 1).isdigit():
        return None
    class_id = int(token, 16)
    return can.Message(timestamp=float(stamp), arbitration_id=class_id & MAX_EXT_ID, is_extended_id=True,
                       is_error_frame=True, channel=channel, is_rx=True)
