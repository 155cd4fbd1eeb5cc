"""CSV chunks from frame blocks: one row per frame, ``timestamp`` plus one column per signal.

Columns: ``timestamp`` (the log's text, seconds), then ``Message.Signal`` for every signal of
every selected message (messages by frame ID, signals in DBC order), then, with
``keep_raw``, ``raw_id`` (hex, 3 digits for 11-bit IDs, 8 for 29-bit IDs) and ``raw_data``
(hex bytes). A decoded frame fills its own message's cells; the other cells are empty, or
with ``fill`` hold the last value seen of that signal (empty before its first frame). A
multiplexed signal is empty in frames whose multiplexer selects another group. Frames with
an unknown ID or a length other than the DBC's are rows only with ``keep_raw`` (their signal
cells empty, or filled with ``fill``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tools.logdecode.frames import CLASSIC, FrameBlock
from tools.logdecode.signals import MessagePlan, extract_raw, physical_float
from tools.logdecode.textfmt import (COMMA, NEWLINE, PAD, compact, write_fixed, write_hex,
                                     write_hex_bytes, write_repr)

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
        Forward-fill cells from the last frame of each message.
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
        # cells: one slot per signal, each slot = comma + value
        self._field_widths = [np.array([1 + s.width for s in p.signals], dtype=np.int64)
                              for p in plans]
        self._block_widths = [int(w.sum()) for w in self._field_widths]
        self._n_signal_cols = sum(len(p.signals) for p in plans)
        self._carry: list[np.ndarray | None] = [None] * len(plans)
        # the text of every raw value of a short signal, so formatting is one row gather
        self._tables = [[_text_table(sig) for sig in p.signals] for p in plans]

    @property
    def columns(self) -> list[str]:
        cols = ["timestamp"] + [s.column for p in self.plans for s in p.signals]
        if self.keep_raw:
            cols += ["raw_id", "raw_data"]
        return cols

    def header(self) -> bytes:
        return (",".join(self.columns) + "\n").encode()

    # -- per message --------------------------------------------------------------------
    def _fields(self, m: int, payload: np.ndarray, absent_out: dict | None = None) -> np.ndarray:
        """(n, block width) matrix of ``,value`` cells of message ``m``.

        Multiplexed signals absent from a frame get an empty cell; with ``absent_out`` their
        masks are stored there by (column start, column end) of the value within the block.
        """
        plan = self.plans[m]
        n = payload.shape[0]
        out = np.zeros((n, self._block_widths[m]), dtype=np.uint8)
        be = payload.byteswap() if any(s.big_endian for s in plan.signals) else None
        mux_names = {s.mux_signal for s in plan.signals if s.mux_signal is not None}
        raws = {s.name: extract_raw(payload, be, s) for s in plan.signals if s.name in mux_names}
        col = 0
        for s, w, table in zip(plan.signals, self._field_widths[m], self._tables[m]):
            out[:, col] = COMMA
            slot = out[:, col + 1:col + w]
            if table is not None:
                src = be if s.big_endian else payload
                bits = (src >> np.uint64(s.shift)) & np.uint64((1 << s.length) - 1)
                slot[:] = table[bits.astype(np.intp)]
            elif s.exact:  # exact: the scaled values fit in int64 (or raw is the uint64 value)
                raw = extract_raw(payload, be, s)
                vals = raw * np.int64(s.mult) + np.int64(s.add) if (s.mult != 1 or s.add) else raw
                write_fixed(slot, vals, s.int_digits, s.frac_digits)
            else:
                write_repr(slot, physical_float(extract_raw(payload, be, s), s))
            if s.mux_signal is not None and s.mux_signal in raws:
                absent = ~np.isin(raws[s.mux_signal], np.asarray(s.mux_ids, dtype=np.int64))
                slot[absent] = PAD
                if absent_out is not None:
                    absent_out[(col + 1, col + w)] = absent
            col += w
        return out

    def encode(self, block: FrameBlock) -> tuple[bytes | memoryview, ChunkCounts]:
        """CSV text of the block's rows and its counts."""
        n = len(block)
        classic = block.kind == CLASSIC
        ai = np.searchsorted(self._all_keys, block.key)
        aic = np.minimum(ai, max(len(self._all_keys) - 1, 0))
        known = classic & (self._all_keys[aic] == block.key) if len(self._all_keys) else classic & False
        len_ok = known & (self._all_lengths[aic] == block.dlc) if len(self._all_keys) else known
        bad_len = known & ~len_ok
        unknown = classic & ~known

        msg_rows = []  # (plan index, frame indices)
        selected_any = np.zeros(n, dtype=bool)
        for m, plan in enumerate(self.plans):
            pos = self._selected_pos[plan.key]
            idx = np.flatnonzero(len_ok & (aic == pos))
            selected_any[idx] = True
            msg_rows.append((m, idx))
        raw_sel = (unknown | bad_len) if self.keep_raw else np.zeros(n, dtype=bool)
        out_sel = selected_any | raw_sel
        row_of = np.cumsum(out_sel) - 1
        n_rows = int(out_sel.sum())

        counts = ChunkCounts(
            frames=n, decoded=np.array([len(i) for _, i in msg_rows], dtype=np.int64),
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
        sig_cols = self._n_signal_cols
        raw_w = (2 + _RAW_ID_WIDTH + _RAW_DATA_WIDTH) if self.keep_raw else 0
        if self.fill:
            mat = self._fill_matrix(block, msg_rows, out_sel, row_of, n_rows)
        else:
            # a row holds its own message's cells and commas for the others, so the matrix is
            # as wide as the widest such row, not as all messages together
            tail = 2 if self.keep_raw else 0
            width = max([tw + sig_cols - len(p.signals) + self._block_widths[m] + tail + 1
                         for m, p in enumerate(self.plans)] + [tw + sig_cols + raw_w + 1])
            mat = np.zeros((n_rows, width), dtype=np.uint8)
            pre = 0
            for m, idx in msg_rows:
                if idx.size == 0:
                    pre += len(self.plans[m].signals)
                    continue
                k = len(self.plans[m].signals)
                bw = self._block_widths[m]
                post = sig_cols - pre - k + (2 if self.keep_raw else 0)
                w = tw + pre + bw + post + 1
                rows = np.zeros((idx.size, w), dtype=np.uint8)
                rows[:, :tw] = ts[idx]
                rows[:, tw:tw + pre] = COMMA
                rows[:, tw + pre:tw + pre + bw] = self._fields(m, block.payload[idx])
                rows[:, tw + pre + bw:w - 1] = COMMA
                rows[:, w - 1] = NEWLINE
                mat[row_of[idx], :w] = rows
                pre += k
            ridx = np.flatnonzero(raw_sel)
            if ridx.size:
                w = tw + sig_cols + raw_w + 1
                rows = np.zeros((ridx.size, w), dtype=np.uint8)
                rows[:, :tw] = ts[ridx]
                rows[:, tw:tw + sig_cols] = COMMA
                self._raw_cells(rows[:, tw + sig_cols:w - 1], block, ridx)
                rows[:, w - 1] = NEWLINE
                mat[row_of[ridx], :w] = rows
        return compact(mat), counts

    def _raw_cells(self, out: np.ndarray, block: FrameBlock, idx: np.ndarray) -> None:
        out[:, 0] = COMMA
        key = block.key[idx]
        write_hex(out[:, 1:1 + _RAW_ID_WIDTH], key & 0x1FFFFFFF, _RAW_ID_WIDTH)
        std = key < (1 << 31)
        out[std, 1:1 + _RAW_ID_WIDTH - 3] = PAD
        out[:, 1 + _RAW_ID_WIDTH] = COMMA
        data = block.payload_bytes()[idx]
        write_hex_bytes(out[:, 2 + _RAW_ID_WIDTH:], data, np.minimum(block.dlc[idx], 8))

    def _fill_matrix(self, block, msg_rows, out_sel, row_of, n_rows) -> np.ndarray:
        ts = block.ts_text
        tw = ts.shape[1]
        raw_w = (2 + _RAW_ID_WIDTH + _RAW_DATA_WIDTH) if self.keep_raw else 0
        width = tw + sum(self._block_widths) + raw_w + 1
        mat = np.zeros((n_rows, width), dtype=np.uint8)
        out_idx = np.flatnonzero(out_sel)
        mat[:, :tw] = ts[out_idx]
        col = tw
        for m, idx in msg_rows:
            bw = self._block_widths[m]
            carry = self._carry[m]
            if carry is None:
                carry = np.zeros(bw, dtype=np.uint8)
                starts = np.concatenate(([0], np.cumsum(self._field_widths[m])[:-1]))
                carry[starts] = COMMA
            cells = np.empty((idx.size + 1, bw), dtype=np.uint8)
            cells[0] = carry
            absent: dict[tuple[int, int], np.ndarray] = {}
            if idx.size:
                cells[1:] = self._fields(m, block.payload[idx], absent)
            # row r takes the cells of the last frame of this message at or before it
            frame_rows = row_of[idx]
            pick = np.searchsorted(frame_rows, np.arange(n_rows), side="right")
            mat[:, col:col + bw] = cells[pick]
            new_carry = cells[-1].copy()
            # a multiplexed signal keeps its value from the last frame that carried it
            for (a, b), miss in absent.items():
                have = np.concatenate(([True], ~miss))
                sub = cells[have, a:b]
                pick_s = np.searchsorted(frame_rows[~miss], np.arange(n_rows), side="right")
                mat[:, col + a:col + b] = sub[pick_s]
                new_carry[a:b] = sub[-1]
            self._carry[m] = new_carry
            col += bw
        if self.keep_raw:
            raw_rows = ~np.isin(out_idx, np.concatenate([i for _, i in msg_rows]))
            mat[:, col] = COMMA
            mat[:, col + 1 + _RAW_ID_WIDTH] = COMMA
            ridx = out_idx[raw_rows]
            if ridx.size:
                sub = np.zeros((ridx.size, raw_w), dtype=np.uint8)
                self._raw_cells(sub, block, ridx)
                mat[np.flatnonzero(raw_rows), col:col + raw_w] = sub
            col += raw_w
        mat[:, col] = NEWLINE
        return mat


#: signals up to this many bits are formatted through a table of all their raw values
TABLE_MAX_BITS = 16


def _text_table(sig) -> np.ndarray | None:
    """(2**length, width) text of every raw bit pattern of a short exact signal, else None."""
    if not sig.exact or sig.length > TABLE_MAX_BITS:
        return None
    bits = np.arange(1 << sig.length, dtype=np.uint64)
    raw = bits.view(np.int64).copy()
    if sig.signed:
        sign = np.int64(1 << (sig.length - 1))
        raw = (raw ^ sign) - sign
    table = np.zeros((bits.size, sig.width), dtype=np.uint8)
    write_fixed(table, raw * np.int64(sig.mult) + np.int64(sig.add), sig.int_digits,
                sig.frac_digits)
    return table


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
