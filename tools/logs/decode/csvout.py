"""CSV chunks from frame blocks: one row per frame, ``timestamp`` plus one column per signal.

Columns: ``timestamp`` (the log's text, seconds), then ``Message.Signal`` for every signal of
every selected message (messages by frame ID, signals in DBC order), then, with
``keep_raw``, ``raw_id`` (hex, 3 digits for 11-bit IDs, 8 for 29-bit IDs) and ``raw_data``
(hex bytes). A decoded frame fills its own message's cells; the other cells are empty, or
with ``fill`` hold the last value seen of that signal (empty before its first frame). A
multiplexed signal is empty in frames whose multiplexer selects another group. Frames with
an unknown ID or a length other than the DBC's are rows only with ``keep_raw`` (their signal
cells empty, or filled with ``fill``).

How a chunk is built without Python code per row or per cell: every cell is the text
``,value``, left-aligned in a 16-, 32- or 64-byte block padded with commas, its length
alongside (for signals of up to 16 bits both come from a table of every raw value). Blocks
are numpy items of a void dtype of that size, because ``np.take`` and 1-D assignment copy
such items in specialised loops, several times faster than copying rows of a uint8 matrix. Rows are
assembled in a scratch matrix prefilled with commas, one row per CSV line: each cell block
is written at the row's running cursor (a strided view turns "write these n blocks at
these n offsets" into one numpy assignment); a block's padding lands where the next cell
goes or where empty cells (commas) belong anyway, and a newline ends the row. The rows are
then copied the same way into the output buffer, each at the end of the one before,
which leaves the CSV text with nothing to remove.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from tools.logs.blocks import CLASSIC, FrameBlock
from tools.logs.decode.signals import MessagePlan, SignalPlan, extract_raw, physical_float
from tools.logs.decode.textfmt import (COMMA, NEWLINE, PAD, compact, fixed_width, write_fixed,
                                     write_hex, write_hex_bytes, write_repr)

#: signals up to this many bits are formatted through a table of all their raw values
TABLE_MAX_BITS = 16
#: output buffers an encoder cycles through; the caller must be done with a chunk's bytes
#: before this many further chunks are encoded
OUTPUT_BUFFERS = 4
_RAW_ID_WIDTH, _RAW_DATA_WIDTH = 8, 16


@dataclass
class ChunkCounts:
    """What one chunk held, for the report."""

    frames: int
    decoded: np.ndarray          # per selected message
    unknown: dict[int, int]      # frame key -> count
    bad_length: dict[tuple[int, int], int]  # (frame key, dlc) -> count
    other_message: int           # frames of DBC messages not selected by --message
    non_classic: dict[int, int]  # kind -> count
    rows: int


def _block_bytes(width: int) -> int:
    """Item size holding ``width`` bytes of cell text."""
    for size in (16, 32, 64):
        if width <= size:
            return size
    raise ValueError(f"a cell of {width} bytes is too wide")


@dataclass
class _Cells:
    """``,value`` texts and their lengths in bytes.

    Attributes
    ----------
    items : ndarray of void (16, 32 or 64 bytes)
        One block per cell: the text, left-aligned, then commas.
    length : ndarray of int64
        Bytes of text in each block.
    present : ndarray of bool or None
        For a multiplexed signal, the frames that carry it.
    """

    items: np.ndarray
    length: np.ndarray
    present: np.ndarray | None = None

    @classmethod
    def from_matrix(cls, text: np.ndarray, length: np.ndarray) -> "_Cells":
        """From an (n, width) uint8 matrix whose bytes after the text are commas."""
        n, w = text.shape
        size = _block_bytes(w)
        block = np.full((n, size), COMMA, dtype=np.uint8)
        block[:, :w] = text
        return cls(block.view(f"V{size}").reshape(n), length)

    def matrix(self) -> np.ndarray:
        return self.items.view(np.uint8).reshape(self.items.size, self.items.itemsize)

    def take(self, index: np.ndarray) -> "_Cells":
        return _Cells(np.take(self.items, index), np.take(self.length, index))


def _cells_from_fixed(padded: np.ndarray) -> _Cells:
    """Cells from :func:`write_fixed` slots (``[-]`` then pads, digits, trailing pads)."""
    n, w = padded.shape
    keep = padded != PAD
    neg = keep[:, 0]
    length = keep.sum(axis=1).astype(np.int64)
    # the text starts after the sign slot and the leading pads; a '-' stays in front
    shift = np.argmax(keep[:, 1:], axis=1) + 1 - neg
    text = np.full((n, w + 1), COMMA, dtype=np.uint8)
    for sh in np.unique(shift):  # at most int_digits + 1 distinct shifts
        rows = np.flatnonzero(shift == sh)
        sub = padded[rows]
        moved = sub[:, sh:]
        if sh:  # a negative number: its sign moves next to the first digit
            moved = moved.copy()
            neg_rows = sub[:, 0] != PAD
            moved[neg_rows, 0] = sub[neg_rows, 0]
        text[rows, 1:1 + w - sh] = moved
    # everything after the text (trailing pads) is comma padding
    cols = np.arange(w + 1)[None, :]
    text[cols > length[:, None]] = COMMA
    return _Cells.from_matrix(text, length + 1)


def _cells_from_repr(padded: np.ndarray) -> _Cells:
    """Cells from :func:`write_repr` slots (left-aligned already, pads at the end)."""
    n, w = padded.shape
    text = np.empty((n, w + 1), dtype=np.uint8)
    text[:, 0] = COMMA
    text[:, 1:] = np.where(padded == PAD, COMMA, padded)
    return _Cells.from_matrix(text, (padded != PAD).sum(axis=1).astype(np.int64) + 1)


def _value_cells(raw: np.ndarray, sig: SignalPlan) -> _Cells:
    out = np.zeros((raw.shape[0], sig.width), dtype=np.uint8)
    if sig.exact:  # exact: the scaled values fit in int64 (or raw is the uint64 value)
        vals = raw * np.int64(sig.mult) + np.int64(sig.add) if (sig.mult != 1 or sig.add) else raw
        write_fixed(out, vals, sig.int_digits, sig.frac_digits)
        return _cells_from_fixed(out)
    write_repr(out, physical_float(raw, sig))
    return _cells_from_repr(out)


def _text_table(sig: SignalPlan) -> _Cells | None:
    """The cells of every raw bit pattern of a short exact signal, else None (cached)."""
    if not sig.exact or sig.length > TABLE_MAX_BITS:
        return None
    # signals that print alike share a table (the E2E bytes of every message, for instance)
    return _text_table_for(sig.length, sig.signed, sig.mult, sig.add, sig.int_digits,
                           sig.frac_digits)


@functools.lru_cache(maxsize=256)
def _text_table_for(length: int, signed: bool, mult: int, add: int, int_digits: int,
                    frac_digits: int) -> _Cells:
    bits = np.arange(1 << length, dtype=np.uint64)
    raw = bits.view(np.int64).copy()
    if signed:
        sign = np.int64(1 << (length - 1))
        raw = (raw ^ sign) - sign
    vals = raw * np.int64(mult) + np.int64(add) if (mult != 1 or add) else raw
    out = np.zeros((raw.shape[0], fixed_width(int_digits, frac_digits)), dtype=np.uint8)
    write_fixed(out, vals, int_digits, frac_digits)
    return _cells_from_fixed(out)


def _scatter(flat: np.ndarray, pos: np.ndarray, items: np.ndarray) -> None:
    """``flat[pos[i]:pos[i]+size] = items[i]`` for every i, as one assignment.

    ``flat`` is seen as overlapping items of the blocks' void dtype, one starting at every
    byte (unaligned, which numpy copies bytewise).
    """
    if pos.size == 0:
        return
    size = items.dtype.itemsize
    view = np.ndarray((flat.size - size + 1,), dtype=items.dtype, buffer=flat, strides=(1,))
    view[pos] = items


def _rows_as_items(mat: np.ndarray) -> np.ndarray:
    """The rows of a 2-D uint8 array (contiguous within a row) as a 1-D array of void items."""
    return mat.view(f"V{mat.shape[1]}").reshape(mat.shape[0])


class CsvEncoder:
    """Turns :class:`FrameBlock` objects into CSV bytes (stateful only with ``fill``).

    Parameters
    ----------
    plans : list of MessagePlan
        Selected messages (sorted by key).
    all_keys : sequence of int
        Keys of every message of the DBC (to tell a filtered frame from an unknown ID).
    all_lengths : sequence of int
        Lengths of those messages.
    fill : bool
        Forward-fill cells from the last frame carrying each signal.
    keep_raw : bool
        Write unknown-ID and wrong-length frames as rows with ``raw_id``/``raw_data``.
    """

    def __init__(self, plans: list[MessagePlan], all_keys, all_lengths, fill: bool = False,
                 keep_raw: bool = False) -> None:
        self.plans = plans
        self.fill = fill
        self.keep_raw = keep_raw
        order = np.argsort(np.asarray(all_keys, dtype=np.int64), kind="stable")
        self._all_keys = np.asarray(all_keys, dtype=np.int64)[order]
        self._all_lengths = np.asarray(all_lengths, dtype=np.int16)[order]
        selected = {p.key for p in plans}
        self._selected_pos = {int(k): i for i, k in enumerate(self._all_keys) if int(k) in selected}
        self._n_signal_cols = sum(len(p.signals) for p in plans)
        self._cell_widths = [[1 + s.width for s in p.signals] for p in plans]
        # fill: per signal, the cell of the last frame that carried it (initially empty)
        self._carry = [[_Cells.from_matrix(np.full((1, w), COMMA, dtype=np.uint8),
                                           np.ones(1, np.int64))
                        for w in widths] for widths in self._cell_widths]
        self._scratch = np.empty(0, dtype=np.uint8)
        # output buffers, reused round-robin: a consumer may hold the last few (a writer
        # thread with two queued chunks and one being written) while the next is built
        self._outputs = [np.empty(0, dtype=np.uint8) for _ in range(OUTPUT_BUFFERS)]
        self._next_output = 0

    @property
    def columns(self) -> list[str]:
        cols = ["timestamp"] + [s.column for p in self.plans for s in p.signals]
        if self.keep_raw:
            cols += ["raw_id", "raw_data"]
        return cols

    def header(self) -> bytes:
        return (",".join(self.columns) + "\n").encode()

    # -- cells ----------------------------------------------------------------------------
    def _message_cells(self, m: int, payload: np.ndarray) -> list[_Cells]:
        """The cells of every signal of message ``m`` for these payloads."""
        plan = self.plans[m]
        be = payload.byteswap() if any(s.big_endian for s in plan.signals) else None
        mux_names = {s.mux_signal for s in plan.signals if s.mux_signal is not None}
        mux_raw = {s.name: extract_raw(payload, be, s) for s in plan.signals
                   if s.name in mux_names}
        cells = []
        for s in plan.signals:
            table = _text_table(s)  # built on first use: messages absent from a log cost nothing
            if table is not None:
                src = be if s.big_endian else payload
                bits = (src >> np.uint64(s.shift)) & np.uint64((1 << s.length) - 1)
                c = table.take(bits.astype(np.intp))
            else:
                c = _value_cells(extract_raw(payload, be, s), s)
            if s.mux_signal is not None and s.mux_signal in mux_raw:
                present = np.isin(mux_raw[s.mux_signal], np.asarray(s.mux_ids, dtype=np.int64))
                text = np.where(present[:, None], c.matrix(), COMMA)
                c = _Cells(text.view(c.items.dtype).reshape(present.size),
                           np.where(present, c.length, 1), present)  # absent: just ","
                c.present = present
            cells.append(c)
        return cells

    def _raw_cells(self, block: FrameBlock, idx: np.ndarray) -> list[_Cells]:
        key = block.key[idx]
        n = idx.size
        ident = np.full((n, 1 + _RAW_ID_WIDTH), COMMA, dtype=np.uint8)
        hex8 = np.empty((n, _RAW_ID_WIDTH), dtype=np.uint8)
        write_hex(hex8, key & 0x1FFFFFFF, _RAW_ID_WIDTH)
        std = key < (1 << 31)
        ident[:, 1:] = hex8
        ident[std, 1:4] = hex8[std, 5:8]  # 11-bit IDs as three digits, like candump
        ident[std, 4:] = COMMA
        id_len = np.where(std, 4, 1 + _RAW_ID_WIDTH).astype(np.int64)
        data = np.zeros((n, 1 + _RAW_DATA_WIDTH), dtype=np.uint8)
        dlc = np.minimum(block.dlc[idx], 8).astype(np.int64)
        write_hex_bytes(data[:, 1:], block.payload_bytes()[idx], dlc)
        data[data == PAD] = COMMA
        return [_Cells.from_matrix(ident, id_len), _Cells.from_matrix(data, 1 + 2 * dlc)]

    # -- chunk ----------------------------------------------------------------------------
    def encode(self, block: FrameBlock) -> tuple[bytes | memoryview, ChunkCounts]:
        """CSV text of the block's rows and its counts."""
        n = len(block)
        classic = block.kind == CLASSIC
        if len(self._all_keys):
            ai = np.minimum(np.searchsorted(self._all_keys, block.key), len(self._all_keys) - 1)
            known = classic & (self._all_keys[ai] == block.key)
            len_ok = known & (self._all_lengths[ai] == block.dlc)
        else:
            ai = np.zeros(n, dtype=np.intp)
            known = len_ok = np.zeros(n, dtype=bool)
        bad_len = known & ~len_ok
        unknown = classic & ~known

        msg_frames = []  # frame indices of each selected message
        selected_any = np.zeros(n, dtype=bool)
        for plan in self.plans:
            idx = np.flatnonzero(len_ok & (ai == self._selected_pos[plan.key]))
            selected_any[idx] = True
            msg_frames.append(idx)
        raw_sel = (unknown | bad_len) if self.keep_raw else np.zeros(n, dtype=bool)
        out_sel = selected_any | raw_sel
        row_of = np.cumsum(out_sel) - 1
        n_rows = int(row_of[-1]) + 1 if n else 0
        counts = ChunkCounts(
            frames=n, decoded=np.array([i.size for i in msg_frames], dtype=np.int64),
            unknown=_count(block.key[unknown]),
            bad_length=_count_pairs(block.key[bad_len], block.dlc[bad_len]),
            other_message=int((len_ok & ~selected_any).sum()),
            non_classic=_count(block.kind[~classic]),
            rows=n_rows,
        )
        if n_rows == 0:
            return b"", counts
        ts = block.ts_text
        tw = ts.shape[1]
        # a row's timestamp text ends at its own length, not at the block's widest
        ts_len = block.ts_len if n_rows == n else block.ts_len[out_sel]
        raw_idx = np.flatnonzero(raw_sel)
        raw_cells = self._raw_cells(block, raw_idx) if raw_idx.size else None
        cells_of = [self._message_cells(m, block.payload[idx]) if idx.size else None
                    for m, idx in enumerate(msg_frames)]
        raw_tail = 2 if self.keep_raw else 0

        # a row must also hold the comma padding of a block written at its last cursor, so
        # that no write reaches into the next row
        spill = max([c.items.itemsize for cells in cells_of if cells for c in cells]
                    + [c.items.itemsize for c in raw_cells or ()] + [16])
        widths = [tw + sum(self._cell_widths[m]) + self._n_signal_cols + raw_tail + 1 + spill
                  for m in range(len(self.plans))]
        width = max(widths + [tw + self._n_signal_cols + 2 + _RAW_ID_WIDTH + _RAW_DATA_WIDTH
                              + 1 + spill])
        if self.fill:
            width = tw + sum(sum(w) for w in self._cell_widths) + 3 + _RAW_ID_WIDTH \
                + _RAW_DATA_WIDTH + 1 + spill
        need = n_rows * width + width
        if self._scratch.size < need:
            self._scratch = np.empty(need, dtype=np.uint8)
        flat = self._scratch[:need]
        grid = flat[:n_rows * width].reshape(n_rows, width)
        # copied as one void item per row: a 2-D copy of 17-byte rows is several times slower
        _rows_as_items(grid[:, :tw])[:] = _rows_as_items(ts if n_rows == n
                                                         else ts[np.flatnonzero(out_sel)])
        grid[:, tw:] = COMMA
        short = ts_len < tw
        if short.any():  # the zero padding after a shorter text is never output
            rows = np.flatnonzero(short)
            pad = np.arange(tw)[None, :] >= ts_len[rows, None]
            sub = grid[rows, :tw]
            sub[pad] = COMMA
            grid[rows, :tw] = sub
        lengths = np.empty(n_rows, dtype=np.int64)
        if self.fill:
            self._fill_rows(flat, width, ts_len, lengths, msg_frames, cells_of, row_of, n_rows,
                            raw_idx, raw_cells)
        else:
            self._sparse_rows(flat, width, ts_len, lengths, msg_frames, cells_of, row_of,
                              raw_idx, raw_cells)
        return self._concatenate_rows(grid, lengths), counts

    def _sparse_rows(self, flat, width, ts_len, lengths, msg_frames, cells_of, row_of, raw_idx,
                     raw_cells) -> None:
        """Rows holding their own message's cells and empty cells (commas) elsewhere.

        ``ts_len`` is each row's timestamp length: its cells start right after it.
        """
        sig_cols = self._n_signal_cols
        tail = 2 if self.keep_raw else 0
        pre = 0
        for m, idx in enumerate(msg_frames):
            k = len(self.plans[m].signals)
            if idx.size:
                base = row_of[idx] * width
                cursor = ts_len[row_of[idx]] + pre
                for c in cells_of[m]:
                    _scatter(flat, base + cursor, c.items)
                    cursor += c.length
                end = cursor + (sig_cols - pre - k + tail)
                flat[base + end] = NEWLINE
                lengths[row_of[idx]] = end + 1
            pre += k
        if raw_idx.size:
            base = row_of[raw_idx] * width
            cursor = ts_len[row_of[raw_idx]] + sig_cols
            for c in raw_cells:
                _scatter(flat, base + cursor, c.items)
                cursor += c.length
            flat[base + cursor] = NEWLINE
            lengths[row_of[raw_idx]] = cursor + 1

    def _fill_rows(self, flat, width, ts_len, lengths, msg_frames, cells_of, row_of, n_rows,
                   raw_idx, raw_cells) -> None:
        """Rows holding every signal's last value (the carry from earlier chunks first)."""
        base = np.arange(n_rows, dtype=np.int64) * width
        cursor = ts_len.astype(np.int64, copy=True)
        all_rows = np.arange(n_rows)
        for m, idx in enumerate(msg_frames):
            frame_rows = row_of[idx]
            pick_msg = np.searchsorted(frame_rows, all_rows, side="right")
            for j, carry in enumerate(self._carry[m]):
                if idx.size:
                    c = cells_of[m][j]
                    present = c.present
                    if present is not None:  # multiplexed: only frames that carried it
                        c = _Cells(c.items[present], c.length[present])
                        pick = np.searchsorted(frame_rows[present], all_rows, side="right")
                    else:
                        pick = pick_msg
                    stack = _Cells(np.concatenate([carry.items, c.items]),
                                   np.concatenate([carry.length, c.length]))
                else:
                    stack, pick = carry, np.zeros(n_rows, dtype=np.intp)
                chosen = stack.take(pick)
                _scatter(flat, base + cursor, chosen.items)
                cursor += chosen.length
                self._carry[m][j] = stack.take(np.array([stack.length.size - 1]))
        if self.keep_raw:
            for j in range(2):
                if raw_idx.size:
                    rr = row_of[raw_idx]
                    _scatter(flat, base[rr] + cursor[rr], raw_cells[j].items)
                    add = np.ones(n_rows, dtype=np.int64)
                    add[rr] = raw_cells[j].length
                    cursor += add
                else:
                    cursor += 1
        flat[base + cursor] = NEWLINE
        lengths[:] = cursor + 1


    def _concatenate_rows(self, grid: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """The first ``lengths[i]`` bytes of every row of ``grid``, one after the other."""
        n, width = grid.shape
        total = int(lengths.sum())
        out = self._outputs[self._next_output]
        if out.size < total + width:
            out = np.empty(int((total + width) * 1.25), dtype=np.uint8)
            self._outputs[self._next_output] = out
        self._next_output = (self._next_output + 1) % OUTPUT_BUFFERS
        starts = np.zeros(n, dtype=np.int64)
        np.cumsum(lengths[:-1], out=starts[1:])
        # rows are copied in order, each over the unused tail of the previous one. NumPy does
        # not promise an order for fancy assignment (it is sequential for a 1-D index): a row
        # copied after its successor would overwrite that one's first byte, so check first
        # and last bytes and fall back to masking when either is off
        longest = int(lengths.max())
        _scatter(out, starts, _rows_as_items(grid[:, :longest]))
        text = out[:total]
        intact = (np.all(out[starts + lengths - 1] == NEWLINE)
                  and np.all(text[starts] == grid[:, 0]))
        if not intact:  # pragma: no cover - safety net
            keep = np.arange(width)[None, :] < lengths[:, None]
            return compact(np.where(keep, grid, PAD))
        return text


def _count(values: np.ndarray) -> dict[int, int]:
    if values.size == 0:
        return {}
    u, c = np.unique(values, return_counts=True)
    return {int(a): int(b) for a, b in zip(u, c)}


def _count_pairs(a: np.ndarray, b: np.ndarray) -> dict[tuple[int, int], int]:
    if a.size == 0:
        return {}
    pairs = a.astype(np.int64) * 65536 + b.astype(np.int64)
    return {(k // 65536, k % 65536): v for k, v in _count(pairs).items()}
