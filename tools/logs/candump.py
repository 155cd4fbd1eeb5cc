"""The one reader of candump ``-L`` logs (python-can's ``.log`` format), vectorised.

Lines look like ``(1700000000.123456) vcan0 110#0011223344556677 R``: the trailing direction
(``R``/``T``, candump ``-L -x`` and python-can) is optional. A chunk of the file is parsed as
a whole: the positions of newlines, ``#``, spaces and ``)`` are found with numpy, and the
timestamp, ID and data of every line are gathered from fixed-size windows around them. Lines
that do not fit that fast path (remote frames ``123#R``, CAN FD ``123##1...``, odd spacing)
go through a per-line regular expression; lines that fit neither are malformed and reported
with their line number. :mod:`tools.logs.reader` turns the blocks into frames for replay
and the checks; ``cdc-sil decode`` formats the blocks directly.
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from tools.logs.blocks import CLASSIC, ERROR, FD, REMOTE, FrameBlock

#: bytes read per chunk: ~85 000 lines of python-can output, ~25 MB of working arrays; larger
#: chunks are slower (fresh memory is page-faulted in for every chunk, caches miss)
CHUNK_BYTES = 4 * 1024 * 1024
#: malformed lines kept (with their text) per chunk for the report
MAX_MALFORMED_KEPT = 5
#: longest timestamp text accepted
MAX_TS_CHARS = 32

_NL, _CR, _SP, _HASH = 10, 13, 32, 35
_LPAREN, _RPAREN, _DOT = 40, 41, 46
_R, _T = ord("R"), ord("T")
#: the error-frame flag of a 29-bit candump ID (Linux can.h CAN_ERR_FLAG)
CAN_ERR_FLAG = 0x20000000

_HEXVAL = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789"):
    _HEXVAL[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEXVAL[_c] = 10 + _i
    _HEXVAL[_c - 32] = 10 + _i

_LINE_RE = re.compile(
    rb"^\((\d{1,20}\.\d{1,12})\)\s+(\S+)\s+([0-9A-Fa-f]{1,8})#(\S*)(?:\s+([RT]))?$"
)
_HEX_RE = re.compile(rb"^(?:[0-9A-Fa-f]{2})*$")


class TruncatedLogError(ValueError):
    """A log that ends early: cut mid-line, a gzip stream without its end, a short BLF."""


def _first_at_or_after(positions: np.ndarray, points: np.ndarray, limit: np.ndarray):
    """Position of the first element of ``positions`` >= each point, and whether it is < limit."""
    if positions.size == 0:
        return np.zeros_like(points), np.zeros(points.shape, dtype=bool)
    i = np.searchsorted(positions, points)
    found = i < positions.size
    pos = positions[np.minimum(i, positions.size - 1)]
    return pos, found & (pos < limit)


#: bytes of zero padding before and after a chunk, so every window stays inside the buffer
_PAD_FRONT, _PAD_BACK = 16, 64
#: window widths: "(" + timestamp + ")" + " "; " " + up to 8 ID digits; data + " R" + "\n"
_W_TS, _W_ID, _W_DATA = 24, 9, 20
#: payload masks by length in bytes, and ID masks by number of hex digits
_DLC_MASK = np.array([(1 << (8 * k)) - 1 for k in range(9)], dtype=np.uint64)
_ID_MASK = np.array([(1 << (4 * k)) - 1 for k in range(9)], dtype=np.uint32)


def _hex_pair_table() -> np.ndarray:
    """Two ASCII hex digits read as a little-endian uint16 -> byte value, 0xFFFF if not hex."""
    table = np.full(65536, 0xFFFF, dtype=np.uint16)
    for hi in b"0123456789abcdefABCDEF":
        for lo in b"0123456789abcdefABCDEF":
            table[hi | (lo << 8)] = (int(_HEXVAL[hi]) << 4) | int(_HEXVAL[lo])
    return table


_HEX_PAIR = _hex_pair_table()
_DATA_PAIRS = 9  # 8 data bytes and the terminator
_TS_CLASS = np.full(256, 2, dtype=np.uint8)  # 0 digit, 1 point, 2 anything else
_TS_CLASS[48:58] = 0
_TS_CLASS[_DOT] = 1


def _hash_positions(pb: np.ndarray, starts: np.ndarray, ends: np.ndarray):
    """Position of each line's first "#" and whether the line has one.

    Most logs put it at the same offset on every line (one timestamp width, one channel,
    one ID length): that is checked with a single gather, without scanning the chunk.
    """
    n = starts.size
    if n:
        s0, e0 = int(starts[0]), int(ends[0])
        first = np.flatnonzero(pb[s0:e0] == _HASH)
        if first.size:
            guess = starts + int(first[0])
            if np.all(pb[guess] == _HASH):
                # the guess is a "#", but is it the line's first? only if the window
                # before it (timestamp, channel, ID) holds none
                before = _windows(pb, starts, int(first[0]))
                if not np.any(before == _HASH):
                    return guess, guess < ends
    return _first_at_or_after(np.flatnonzero(pb == _HASH), starts, ends)


def _windows(buf: np.ndarray, base: np.ndarray, width: int) -> np.ndarray:
    # a row gather from a strided view copies `width` bytes per line without an index matrix
    return sliding_window_view(buf, width)[base]


def parse_chunk(buf: np.ndarray, first_line: int) -> tuple[FrameBlock, int]:
    """Parse whole lines.

    Parameters
    ----------
    buf : ndarray of uint8
        Text that ends with a newline.
    first_line : int
        1-based line number of the first line of ``buf``.

    Returns
    -------
    block : FrameBlock
    n_lines : int
        Lines in ``buf``.
    """
    pb = np.zeros(buf.size + _PAD_FRONT + _PAD_BACK, dtype=np.uint8)
    pb[_PAD_FRONT:_PAD_FRONT + buf.size] = buf
    nl = np.flatnonzero(pb == _NL)
    n = nl.size
    starts = np.empty(n, dtype=np.int64)
    if n:
        starts[0] = _PAD_FRONT
        starts[1:] = nl[:-1] + 1
    ends = nl.astype(np.int64)
    ends -= pb[ends - 1] == _CR  # an empty line's previous byte is "\n" or padding, never CR
    hpos, ok = _hash_positions(pb, starts, ends)

    # "(" digits "." digits ")" " ": the ")" is the first in the window
    tsw = _windows(pb, starts, _W_TS)
    rp = np.argmax(tsw == _RPAREN, axis=1)
    ok &= (tsw[:, 0] == _LPAREN) & (rp >= 4)
    ok &= (pb[starts + rp + 1] == _SP) & (pb[starts + rp - 1] != _DOT)
    ok &= (tsw[:, 1] - np.uint8(48)) <= 9
    rp0 = int(rp[0]) if n else 0
    if n and rp0 >= 4 and np.all(rp == rp0):
        # one timestamp width (the usual case): check the digits column-wise, with the point
        # in the first line's column
        sub = tsw[:, 1:rp0]
        good = (sub - np.uint8(48)) <= 9
        dots = np.flatnonzero(sub[0] == _DOT)
        col = int(dots[0]) if dots.size else 0
        good[:, col] = sub[:, col] == _DOT
        if not good.all():  # one reduction over the block; per line only if something is off
            ok &= good.all(axis=1)
    else:
        cls = _TS_CLASS[tsw]
        pos = np.arange(_W_TS)[None, :]
        inside = (pos >= 1) & (pos < rp[:, None])
        ok &= np.count_nonzero((cls == 1) & inside, axis=1) == 1
        ok &= ~np.any((cls == 2) & inside, axis=1)

    # ID: the hex digits right before "#", preceded by a space
    if n and np.all(pb[hpos - 4] == _SP):  # all 11-bit IDs written as three digits
        id_len = np.full(n, 3, dtype=np.int64)
        idn = _HEXVAL[_windows(pb, hpos - 3, 3)]
        if not np.all(idn <= 15):
            ok &= np.all(idn <= 15, axis=1)
        idn = idn.astype(np.int64) & 0xF
        can_id = (idn[:, 0] << 8) | (idn[:, 1] << 4) | idn[:, 2]
    else:
        base = np.maximum(hpos - _W_ID, 0)
        idn = _HEXVAL[_windows(pb, base, _W_ID)]
        id_len = np.argmax(idn[:, ::-1] > 15, axis=1)
        ok &= (id_len >= 1) & (pb[hpos - id_len - 1] == _SP)
        idb = np.ascontiguousarray((idn[:, 1:9:2] << 4) | idn[:, 2:9:2])
        can_id = (idb.view(">u4").reshape(n) & _ID_MASK[np.minimum(id_len, 8)]).astype(np.int64)
    ok &= starts + rp + 1 < hpos - id_len - 1  # a non-empty channel name between the spaces

    # data: pairs of hex digits (one 16-bit table lookup each), then the line end or " R"/" T"
    pairs = _HEX_PAIR[_windows(pb, hpos + 1, 2 * _DATA_PAIRS).view("<u2")]
    bad = pairs > 255
    nbytes = np.argmax(bad, axis=1)
    data_end = hpos + 1 + 2 * nbytes
    direction = pb[data_end + 1]
    ok &= bad[np.arange(n), nbytes] & (nbytes <= 8)
    ok &= (data_end == ends) | ((data_end + 2 == ends) & (pb[data_end] == _SP)
                                & ((direction == _R) | (direction == _T)))
    data = pairs[:, :8].astype(np.uint8)
    dlc = np.minimum(nbytes, 8).astype(np.int16)
    payload = data.view("<u8").reshape(n) & _DLC_MASK[dlc]

    ext = id_len > 3
    key = can_id | (ext.astype(np.int64) << 31)
    kind = np.where(ext & ((can_id & CAN_ERR_FLAG) != 0), ERROR, CLASSIC).astype(np.uint8)
    ts_len = (rp - 1).astype(np.int64)
    widths = ts_len[ok]
    ts_width = int(widths.max()) if widths.size else 17
    if widths.size and widths.min() == ts_width:  # the usual case: one timestamp width
        ts_text = tsw[:, 1:1 + ts_width]
    else:
        ts_text = np.where(np.arange(ts_width)[None, :] < ts_len[:, None],
                           tsw[:, 1:1 + ts_width], 0).astype(np.uint8)

    keep = ok.copy()
    malformed: list[tuple[int, str]] = []
    n_malformed = 0
    first_malformed_row = None
    slow = np.flatnonzero(~ok)
    if slow.size:
        raw = pb.tobytes() if slow.size > 64 else None
        for i in slow:
            s, e = int(starts[i]), int(ends[i])
            line = raw[s:e] if raw is not None else pb[s:e].tobytes()
            parsed = _parse_line_slow(line)
            if parsed is None:
                if line.strip():
                    if first_malformed_row is None:  # rows before it are final: slow lines go in order
                        first_malformed_row = int(np.count_nonzero(keep[:i]))
                    n_malformed += 1
                    if len(malformed) < MAX_MALFORMED_KEPT:
                        malformed.append((first_line + int(i), line.decode("ascii", "replace")))
                continue
            ts, k, length, pl, knd = parsed
            if len(ts) > ts_text.shape[1]:
                ts_text = np.pad(ts_text, ((0, 0), (0, len(ts) - ts_text.shape[1])))
            if not ts_text.flags.writeable or ts_text.base is tsw:
                ts_text = ts_text.copy()
            ts_text[i, :] = 0
            ts_text[i, :len(ts)] = np.frombuffer(ts, dtype=np.uint8)
            ts_len[i] = len(ts)
            key[i], dlc[i], payload[i], kind[i] = k, length, pl, knd
            keep[i] = True
    if not keep.all():
        ts_text, key, dlc, payload, kind, ts_len = (a[keep] for a in (ts_text, key, dlc, payload, kind, ts_len))
    block = FrameBlock(ts_text=ts_text, key=key, dlc=dlc, payload=payload, kind=kind, ts_len=ts_len,
                       malformed=malformed, n_malformed=n_malformed,
                       first_malformed_row=first_malformed_row)
    return block, n


def _parse_line_slow(line: bytes):
    """(ts_text, key, dlc, payload, kind) of one line, or None if it is not a frame line."""
    m = _LINE_RE.match(line.strip())
    if m is None:
        return None
    ts, _channel, id_hex, data, _direction = m.groups()
    can_id = int(id_hex, 16)
    ext = len(id_hex) > 3
    key = can_id | (1 << 31 if ext else 0)
    if data[:1] == b"R":
        rest = data[1:]
        if rest and not rest.isdigit():
            return None
        return ts, key, int(rest or 0), 0, REMOTE
    if data[:1] == b"#":
        body = data[2:]
        if len(data) < 2 or _HEXVAL[data[1]] > 15 or not _HEX_RE.match(body) or len(body) > 128:
            return None
        head = bytes.fromhex(body[:16].decode()).ljust(8, b"\0")
        return ts, key, len(body) // 2, int.from_bytes(head, "little"), FD
    if not _HEX_RE.match(data) or len(data) > 16:
        return None
    payload = int.from_bytes(bytes.fromhex(data.decode()).ljust(8, b"\0"), "little")
    kind = ERROR if ext and can_id & CAN_ERR_FLAG else CLASSIC
    return ts, key, len(data) // 2, payload, kind


def open_log(path: Path) -> BinaryIO:
    """Open a ``.log`` (or ``.log.gz``) file for binary reading."""
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rb")
    return open(path, "rb")


def open_stream(stream: BinaryIO) -> BinaryIO:
    """A binary stream (standard input, a FIFO) of candump text, gunzipped if it is gzip."""
    import io

    if not hasattr(stream, "peek"):
        stream = io.BufferedReader(stream)
    if stream.peek(2)[:2] == b"\x1f\x8b":
        return gzip.GzipFile(fileobj=stream, mode="rb")
    return stream


def iter_text_chunks(stream: BinaryIO, chunk_bytes: int = CHUNK_BYTES, *, live: bool = False,
                     ended_early: list[str] | None = None) -> Iterator[tuple[bytes, int, int]]:
    """Chunks of whole lines: ``(text, first line number, input bytes consumed)``.

    ``text`` ends with a newline. With ``live`` (a pipe: ``candump -L can0 | ...``) a chunk
    is whatever has arrived, up to ``chunk_bytes``, so lines flow on as they come instead of
    waiting for a full chunk.

    A log that ends early (a writer killed or out of disk) is noticed: a last line without
    its newline is cut (it may even parse, as a shorter frame) and is not yielded, and a gzip
    stream that stops before its end marker ends the text where it stops. With
    ``ended_early`` the reason is appended there and reading ends normally; without it
    :class:`TruncatedLogError` is raised after the last whole line.
    """
    leftover = b""
    line_no = 1
    read = _reader(stream, live)
    reasons: list[str] = []
    while True:
        try:
            data = read(chunk_bytes)
        except EOFError:  # gzip: "Compressed file ended before the end-of-stream marker"
            reasons.append("the gzip stream stops before its end")
            data = b""
        eof = not data
        text = leftover + data
        if eof:
            if text and not text.endswith(b"\n"):
                nl = text.rfind(b"\n") + 1
                tail = text[nl:]
                whole = tail.rstrip().endswith((b" R", b" T")) and _parse_line_slow(tail) is not None
                if whole or not (tail[:1] == b"(" and tail.isascii()):
                    # a direction flag after the data: the line is whole, only its newline is
                    # missing; and what does not start like a frame line is judged as a line
                    text += b"\n"
                else:
                    text = text[:nl]
                    reasons.append(f"its last line is cut: {tail[:40].decode('ascii', 'replace')!r}")
            if reasons:
                if ended_early is None:
                    whole = line_no - 1 + text.count(b"\n")
                    raise TruncatedLogError(f"ended early ({'; '.join(reasons)}) after line {whole}")
                ended_early.extend(reasons)
            if not text:
                return
            cut = len(text)
        else:
            cut = text.rfind(b"\n") + 1
            if cut == 0:  # no newline yet: one very long line, keep reading
                leftover = text
                continue
        leftover = text[cut:]
        chunk = text if cut == len(text) else text[:cut]
        n_lines = yield chunk, line_no, len(data)
        # the consumer may send the chunk's line count (it parsed it anyway) to save a pass
        line_no += n_lines if n_lines is not None else chunk.count(b"\n")
        if eof:
            return


def _reader(stream: BinaryIO, live: bool):
    """``read(n)`` for :func:`iter_text_chunks`: what has arrived (live), or ``n`` bytes; for
    gzip, the text before a cut-off end first, then EOFError (``GzipFile.read`` would drop it)."""
    if live:
        return getattr(stream, "read1", stream.read)
    if not isinstance(stream, gzip.GzipFile):
        return stream.read
    ended = [False]

    def read(n: int) -> bytes:
        if ended[0]:
            raise EOFError("the gzip stream ended before its end marker")
        parts, size = [], 0
        while size < n:
            try:
                d = stream.read1(n - size)
            except EOFError:
                ended[0] = True
                if parts:
                    break
                raise
            if not d:
                break
            parts.append(d)
            size += len(d)
        return b"".join(parts)

    return read


def iter_blocks(stream: BinaryIO, chunk_bytes: int = CHUNK_BYTES, *, live: bool = False,
                ended_early: list[str] | None = None) -> Iterator[tuple[FrameBlock, int]]:
    """Parsed blocks of whole lines and the number of input bytes consumed by each
    (``ended_early``: as :func:`iter_text_chunks`)."""
    chunks = iter_text_chunks(stream, chunk_bytes, live=live, ended_early=ended_early)
    item = next(chunks, None)
    while item is not None:
        text, first_line, nbytes = item
        block, n_lines = parse_chunk(np.frombuffer(text, dtype=np.uint8), first_line)
        yield block, nbytes
        try:
            item = chunks.send(n_lines)
        except StopIteration:
            item = None
