"""Vectorised reader of candump ``-L`` logs (python-can's ``.log`` format).

Lines look like ``(1700000000.123456) vcan0 110#0011223344556677 R``: the trailing direction
(``R``/``T``, candump ``-L -x`` and python-can) is optional. A chunk of the file is parsed as
a whole: the positions of newlines, ``#``, spaces and ``)`` are found with numpy, and the
timestamp, ID and data of every line are gathered from fixed-size windows around them. Lines
that do not fit that fast path (remote frames ``123#R``, CAN FD ``123##1...``, odd spacing)
go through a per-line regular expression; lines that fit neither are malformed and reported
with their line number.
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np

from tools.logdecode.frames import CLASSIC, ERROR, FD, REMOTE, FrameBlock

#: bytes read per chunk: ~330 000 lines of python-can output, ~100 MB of peak working memory
CHUNK_BYTES = 16 * 1024 * 1024
#: malformed lines kept (with their text) per chunk for the report
MAX_MALFORMED_KEPT = 5
#: longest timestamp text accepted
MAX_TS_CHARS = 32

_NL, _CR, _SP, _HASH = 10, 13, 32, 35
_LPAREN, _RPAREN, _DOT = 40, 41, 46
_R, _T = ord("R"), ord("T")
_CAN_ERR_FLAG = 0x20000000

_HEXVAL = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789"):
    _HEXVAL[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEXVAL[_c] = 10 + _i
    _HEXVAL[_c - 32] = 10 + _i
_IS_DIGIT = np.zeros(256, dtype=bool)
_IS_DIGIT[48:58] = True

_LINE_RE = re.compile(
    rb"^\((\d{1,20}\.\d{1,12})\)\s+(\S+)\s+([0-9A-Fa-f]{1,8})#(\S*)(?:\s+([RT]))?$"
)
_HEX_RE = re.compile(rb"^(?:[0-9A-Fa-f]{2})*$")


def _first_at_or_after(positions: np.ndarray, points: np.ndarray, limit: np.ndarray):
    """Position of the first element of ``positions`` >= each point, and whether it is < limit."""
    if positions.size == 0:
        return np.zeros_like(points), np.zeros(points.shape, dtype=bool)
    i = np.searchsorted(positions, points)
    found = i < positions.size
    pos = positions[np.minimum(i, positions.size - 1)]
    return pos, found & (pos < limit)


def _gather(buf: np.ndarray, base: np.ndarray, width: int) -> np.ndarray:
    idx = base[:, None] + np.arange(width, dtype=np.int64)[None, :]
    np.clip(idx, 0, buf.size - 1, out=idx)
    return buf[idx]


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
    nl = np.flatnonzero(buf == _NL)
    n = nl.size
    starts = np.empty(n, dtype=np.int64)
    if n:
        starts[0] = 0
        starts[1:] = nl[:-1] + 1
    ends = nl.astype(np.int64)
    ends -= (ends > starts) & (buf[ends - 1] == _CR)

    hpos, ok = _first_at_or_after(np.flatnonzero(buf == _HASH), starts, ends)
    spaces = np.flatnonzero(buf == _SP)
    if spaces.size:
        si = np.searchsorted(spaces, hpos)
        sp_before = spaces[np.maximum(si - 1, 0)]
        ok &= (si > 0) & (sp_before > starts)
        sp_after = spaces[np.minimum(si, spaces.size - 1)]
        has_after = (si < spaces.size) & (sp_after < ends)
        data_end = np.where(has_after, sp_after, ends)
    else:
        ok[:] = False
        sp_before = data_end = ends
    trailer = ends - data_end
    direction = buf[np.minimum(data_end + 1, buf.size - 1)]
    ok &= (trailer == 0) | ((trailer == 2) & ((direction == _R) | (direction == _T)))

    rpos, has_rp = _first_at_or_after(np.flatnonzero(buf == _RPAREN), starts, ends)
    ok &= has_rp & (buf[starts] == _LPAREN) & (rpos + 1 < sp_before)
    ok &= buf[np.minimum(rpos + 1, buf.size - 1)] == _SP
    ts_len = rpos - starts - 1
    ok &= (ts_len >= 3) & (ts_len <= MAX_TS_CHARS)

    id_len = hpos - sp_before - 1
    data_len = data_end - hpos - 1
    ok &= (id_len >= 1) & (id_len <= 8) & (data_len >= 0) & (data_len <= 16) & (data_len % 2 == 0)

    ts_width = int(ts_len[ok].max()) if ok.any() else 17
    ts_win = _gather(buf, starts + 1, ts_width)
    ts_mask = np.arange(ts_width)[None, :] < ts_len[:, None]
    is_dot = (ts_win == _DOT) & ts_mask
    ts_good = np.all(_IS_DIGIT[ts_win] | is_dot | ~ts_mask, axis=1) & (is_dot.sum(axis=1) == 1)
    ok &= ts_good & _IS_DIGIT[buf[np.minimum(starts + 1, buf.size - 1)]]
    ok &= _IS_DIGIT[buf[np.maximum(rpos - 1, 0)]]

    id_nib = _HEXVAL[_gather(buf, hpos - 8, 8)]
    id_mask = np.arange(8)[None, :] >= (8 - id_len)[:, None]
    ok &= ~np.any((id_nib > 15) & id_mask, axis=1)
    id_nib = np.where(id_mask, id_nib, 0).astype(np.int64)
    can_id = np.zeros(n, dtype=np.int64)
    for j in range(8):
        can_id |= id_nib[:, j] << (4 * (7 - j))

    d_nib = _HEXVAL[_gather(buf, hpos + 1, 16)]
    d_mask = np.arange(16)[None, :] < data_len[:, None]
    ok &= ~np.any((d_nib > 15) & d_mask, axis=1)
    d_nib = np.where(d_mask, d_nib, 0)
    data = np.ascontiguousarray((d_nib[:, 0::2] << 4) | d_nib[:, 1::2])
    payload = data.view("<u8").reshape(n).astype(np.uint64)

    ext = id_len > 3
    key = can_id | (ext.astype(np.int64) << 31)
    kind = np.where(ext & ((can_id & _CAN_ERR_FLAG) != 0), ERROR, CLASSIC).astype(np.uint8)
    dlc = (data_len // 2).astype(np.int16)
    ts_text = np.where(ts_mask, ts_win, 0).astype(np.uint8)

    keep = ok.copy()
    malformed: list[tuple[int, str]] = []
    n_malformed = 0
    slow = np.flatnonzero(~ok)
    if slow.size:
        raw = buf.tobytes() if slow.size > 64 else None
        for i in slow:
            s, e = int(starts[i]), int(ends[i])
            line = raw[s:e] if raw is not None else buf[s:e].tobytes()
            parsed = _parse_line_slow(line)
            if parsed is None:
                if line.strip():
                    n_malformed += 1
                    if len(malformed) < MAX_MALFORMED_KEPT:
                        malformed.append((first_line + int(i), line.decode("ascii", "replace")))
                continue
            ts, k, length, pl, knd = parsed
            if len(ts) > ts_text.shape[1]:
                ts_text = np.pad(ts_text, ((0, 0), (0, len(ts) - ts_text.shape[1])))
            ts_text[i, :] = 0
            ts_text[i, :len(ts)] = np.frombuffer(ts, dtype=np.uint8)
            key[i], dlc[i], payload[i], kind[i] = k, length, pl, knd
            keep[i] = True
    if not keep.all():
        ts_text, key, dlc, payload, kind = (a[keep] for a in (ts_text, key, dlc, payload, kind))
    block = FrameBlock(ts_text=ts_text, key=key, dlc=dlc, payload=payload, kind=kind,
                       malformed=malformed, n_malformed=n_malformed)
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
    kind = ERROR if ext and can_id & _CAN_ERR_FLAG else CLASSIC
    return ts, key, len(data) // 2, payload, kind


def open_log(path: Path) -> BinaryIO:
    """Open a ``.log`` (or ``.log.gz``) file for binary reading."""
    if path.suffix == ".gz":
        return gzip.open(path, "rb")
    return open(path, "rb")


def iter_blocks(stream: BinaryIO, chunk_bytes: int = CHUNK_BYTES
                ) -> Iterator[tuple[FrameBlock, int]]:
    """Blocks of whole lines and the number of input bytes consumed by each."""
    leftover = b""
    line_no = 1
    while True:
        data = stream.read(chunk_bytes)
        eof = not data
        text = leftover + data
        if eof:
            if not text:
                return
            if not text.endswith(b"\n"):
                text += b"\n"
            cut = len(text)
        else:
            cut = text.rfind(b"\n") + 1
            if cut == 0:  # no newline yet: one very long line, keep reading
                leftover = text
                continue
        leftover = text[cut:]
        buf = np.frombuffer(text, dtype=np.uint8, count=cut)
        block, n_lines = parse_chunk(buf, line_no)
        line_no += n_lines
        yield block, len(data)
        if eof:
            return
