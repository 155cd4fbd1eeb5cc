"""The socketcand raw-mode wire format, as the SIL hub reads and writes it.

Pure functions, no sockets. The reference is linux-can/socketcand ``src/state_raw.c`` and
``src/state_nobus.c``; the client that must be satisfied is python-can 4.6's ``socketcand``
interface. What each side insists on:

- Commands are ``< word args... >`` with no line terminator; the server reads them by
  scanning for ``<`` and the next ``>``.
- ``< send ID DLC B0 B1 .. >``: ID in hex, 8 hex digits mean an extended (29-bit) ID, anything
  shorter a standard one; DLC 0..8; each byte 1-2 hex digits, either case (python-can writes
  ``f"{x:x}"``, so ``0x01`` arrives as ``1``).
- ``< frame ID SECONDS.MICROS HEXDATA >``: ID ``%03X`` or ``%08X``, data as upper-case hex
  pairs run together, then `` >``. A frame without data therefore reads
  ``< frame 123 1.000000  >`` (two spaces): python-can splits on single spaces and needs the
  empty third field, and it tells standard from extended IDs by the ID's length (3 or not).
"""

from __future__ import annotations

from typing import Final

#: longest command the hub accepts before ``>``; a CAN FD ``fdsend`` is ~220 bytes, a
#: classic ``send`` at most 43: anything longer without ``>`` is garbage.
MAX_COMMAND_BYTES: Final = 256

#: the words of a refusal after which the client should simply connect again (its handshake
#: slot went to a newer connection); the nodes' client (``dbc.link.wire.TRY_AGAIN``) knows them
TRY_AGAIN: Final = "try again"

HI: Final = b"< hi >"
OK: Final = b"< ok >"
ECHO: Final = b"< echo >"

MAX_STD_ID: Final = 0x7FF
MAX_EXT_ID: Final = 0x1FFFFFFF


class ProtocolError(ValueError):
    """A command the hub cannot accept; the message goes back as ``< error MESSAGE >``."""


def _byte_table() -> dict[bytes, bytes]:
    """Every spelling of a data byte a client may send (1-2 hex digits, any case) -> ``%02X``."""
    table: dict[bytes, bytes] = {}
    for value in range(256):
        canon = b"%02X" % value
        for text in {b"%x" % value, b"%X" % value, b"%02x" % value, canon}:
            table[text] = canon
        if value < 16:
            continue
        hi, lo = b"%x" % (value >> 4), b"%x" % (value & 15)
        for a in {hi, hi.upper()}:
            for b in {lo, lo.upper()}:
                table[a + b] = canon
    return table


#: data byte token -> upper-case hex pair, the per-byte hot path of ``parse_send``
BYTE_HEX: Final[dict[bytes, bytes]] = _byte_table()
_DLC: Final = {b"%d" % n: n for n in range(9)}
_ID_CACHE_MAX: Final = 8192
_id_cache: dict[bytes, bytes] = {}


def canonical_id(token: bytes) -> bytes:
    """Normalise a ``send`` ID token to the ``frame`` spelling (``%03X`` or ``%08X``).

    Raises
    ------
    ProtocolError
        Not hex, or out of range for its kind (standard <= 0x7FF, extended <= 0x1FFFFFFF).
    """
    cached = _id_cache.get(token)
    if cached is not None:
        return cached
    try:
        value = int(token, 16)
    except ValueError:
        raise ProtocolError(f"bad CAN ID {token[:16]!r}") from None
    if not token.isalnum():  # int() also accepts '0x', '_' and signs: socketcand does not
        raise ProtocolError(f"bad CAN ID {token[:16]!r}")
    if len(token) == 8:
        if value > MAX_EXT_ID:
            raise ProtocolError(f"extended CAN ID {token.decode()} exceeds 1FFFFFFF")
        canon = b"%08X" % value
    elif len(token) <= 3:
        if value > MAX_STD_ID:
            raise ProtocolError(f"standard CAN ID {token.decode()} exceeds 7FF")
        canon = b"%03X" % value
    else:
        raise ProtocolError(f"CAN ID {token[:16]!r} must have 1-3 (standard) or 8 (extended) hex digits")
    if len(_id_cache) < _ID_CACHE_MAX:
        _id_cache[token] = canon
    return canon


#: ``send`` ID token -> ``b"< frame ID "``, filled by :func:`frame_head` (the hub's hot path
#: looks here first; bounded like the ID cache)
FRAME_HEADS: dict[bytes, bytes] = {}
#: DLC token -> DLC
DLC: Final = _DLC


def frame_head(token: bytes) -> bytes:
    """``b"< frame ID "`` for a ``send`` ID token, validated by :func:`canonical_id` and cached."""
    head = b"< frame " + canonical_id(token) + b" "
    if len(FRAME_HEADS) < _ID_CACHE_MAX:
        FRAME_HEADS[token] = head
    return head


def send_error(tokens: list[bytes]) -> str:
    """Why :func:`parse_send` rejects these tokens ("" if it does not)."""
    try:
        parse_send(tokens)
    except ProtocolError as exc:
        return str(exc)
    return ""


def parse_send(tokens: list[bytes]) -> tuple[bytes, bytes]:
    """Parse the tokens of ``< send ID DLC B0 .. >`` into ``(frame_id, hex_data)``.

    ``tokens`` is the whitespace split of the command up to (without) its closing ``>``:
    ``[b"<", b"send", ID, DLC, B0, ...]``. Returns the ID and the data already spelt as the
    ``< frame >`` line needs them.

    Raises
    ------
    ProtocolError
        Wrong number of bytes for the DLC, a DLC above 8, a bad ID or byte.
    """
    n = len(tokens)
    if n < 4:
        raise ProtocolError("syntax: < send ID DLC B0 .. >")
    dlc = _DLC.get(tokens[3])
    if dlc is None:
        raise ProtocolError(f"bad DLC {tokens[3][:8]!r} (classic CAN: 0..8)")
    if n != dlc + 4:
        raise ProtocolError(f"DLC {dlc} but {n - 4} data bytes")
    frame_id = canonical_id(tokens[2])
    try:
        data = b"".join([BYTE_HEX[t] for t in tokens[4:]])
    except KeyError as exc:
        raise ProtocolError(f"bad data byte {exc.args[0][:8]!r}") from None
    return frame_id, data


def timestamp_text(t_us: int) -> bytes:
    """``SECONDS.MICROS`` as socketcand prints a ``struct timeval`` (``%ld.%06ld``)."""
    sec, usec = divmod(t_us, 1_000_000)
    return b"%d.%06d" % (sec, usec)


def frame_line(frame_id: bytes, stamp: bytes, hex_data: bytes) -> bytes:
    """One ``< frame ID SECONDS.MICROS HEXDATA >`` line (two spaces before ``>`` if no data)."""
    return b"< frame " + frame_id + b" " + stamp + b" " + hex_data + b" >"


def error_line(message: str) -> bytes:
    """``< error MESSAGE >``; ``<`` and ``>`` in the message are replaced so it stays one element."""
    safe = message.replace("<", "(").replace(">", ")").encode("ascii", "replace")
    return b"< error " + safe + b" >"


def valid_channel(name: bytes) -> bool:
    """Channel names as an interface name: 1-15 chars of letters, digits, ``_ - .``."""
    return 0 < len(name) <= 15 and all(c in _CHANNEL_CHARS for c in name)


_CHANNEL_CHARS: Final = frozenset(b"abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")
