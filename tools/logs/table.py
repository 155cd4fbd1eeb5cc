"""A whole bus log decoded with the DBC into numpy arrays: the input of every verdict.

Whatever scores a run (level tracking, delays, faults, frames lost, commands per cycle) reads
the bus log through :func:`read_bus_log`, never a node's own counters: the ECU's frames and
the plant's truth frames as they were on the bus. Each message of the matrix becomes a
:class:`MessageRows`: the frames with that ID in log order, their timestamps, their row in
the log, whether the length and the E2E CRC are right, and every signal as raw integers
(the ECU's Q-format values) and as physical values. Frames whose ID the matrix does not
define are counted, not decoded.

The E2E CRC (profile 11, data ID mode BOTH, see ``docs/can-matrix.md#e2e``) is recomputed
here, vectorised, from the payload bytes; :func:`dbc.e2e.check_crc` is the reference a unit
test holds it to.

Time: ``t_s`` is the timestamp as logged (a lockstep run's log is stamped from the scenario's
``log_epoch_s``, 2026-01-01 by default, so that tools show a real date); ``t_rel_s`` is the
time since the log's epoch (``epoch_s``: given, else the first frame's timestamp), computed
exactly from the microseconds. In a lockstep log it is the simulated time: use it wherever
sim time is meant.

Usage::

    log = read_bus_log("out/run/bus.log")
    status = log["ECU_Status"]
    level = status.raw("RoadLevel")[status.valid]
    distance_m = log.distance_m(status.t_s)
    sim_s = status.t_rel_s          # simulated seconds in a lockstep log
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from tools.logs.blocks import CLASSIC, ERROR, EXTENDED_KEY_BIT, FD, REMOTE, FrameBlock, frame_key
from tools.logs.decode.signals import compile_database, extract_raw
from tools.logs.reader import LogReadError, iter_log_blocks

__all__ = ["BusLog", "MessageRows", "read_bus_log", "scan_bus_log", "crc8_profile11"]

#: name of the E2E CRC signal; messages without it are not E2E protected
E2E_CRC_SIGNAL = "E2E_CRC"
E2E_COUNTER_SIGNAL = "E2E_Counter"


def _crc8_table(poly: int = 0x1D) -> np.ndarray:
    table = np.zeros(256, dtype=np.uint8)
    for b in range(256):
        crc = b
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[b] = crc
    return table


_CRC8 = _crc8_table()


def crc8_profile11(data_id: int, payload: np.ndarray, length: int) -> np.ndarray:
    """Profile 11 CRC-8 (SAE J1850 polynomial, start 0, no final XOR) of many payloads.

    Parameters
    ----------
    data_id : int
        16-bit data ID (here the CAN ID).
    payload : ndarray of uint8, shape (n, 8)
        Payload bytes; bytes 1 .. ``length`` - 1 are covered (byte 0 holds the CRC).
    length : int
        The message's length in bytes (the DBC's).

    Returns
    -------
    ndarray of uint8, shape (n,)
    """
    n = payload.shape[0]
    crc = np.full(n, _CRC8[data_id & 0xFF], dtype=np.uint8)
    crc = _CRC8[crc ^ np.uint8((data_id >> 8) & 0xFF)]
    for k in range(1, length):
        crc = _CRC8[crc ^ payload[:, k]]
    return crc


@dataclass
class MessageRows:
    """The frames of one message in a log, as parallel arrays (log order).

    Attributes
    ----------
    name : str
    frame_id : int
    row : ndarray of int64
        Position of each frame among all frames of the log (0-based).
    t_s : ndarray of float64
        Timestamps [s] as logged.
    t_rel_s : ndarray of float64
        Seconds since the log's epoch (:attr:`BusLog.epoch_s`): simulated time in lockstep.
    dlc_ok : ndarray of bool
        The frame's length is the DBC's.
    crc_ok : ndarray of bool
        The E2E CRC is right and the counter is 0..14 (all True for a message without E2E).
    """

    name: str
    frame_id: int
    row: np.ndarray
    t_s: np.ndarray
    t_rel_s: np.ndarray
    dlc_ok: np.ndarray
    crc_ok: np.ndarray
    _raw: dict[str, np.ndarray] = field(repr=False)
    _scale: dict[str, tuple[float, float]] = field(repr=False)

    def __len__(self) -> int:
        return int(self.row.shape[0])

    @property
    def valid(self) -> np.ndarray:
        """Frames a receiver would accept on their own bytes: right length and CRC."""
        return self.dlc_ok & self.crc_ok

    @property
    def signal_names(self) -> tuple[str, ...]:
        return tuple(self._raw)

    def raw(self, signal: str) -> np.ndarray:
        """Raw integer values of ``signal`` (int64)."""
        try:
            return self._raw[signal]
        except KeyError:
            raise KeyError(f"{self.name} has no signal {signal!r} (it has {', '.join(self._raw)})") from None

    def __getitem__(self, signal: str) -> np.ndarray:
        """Physical values of ``signal`` (float64: raw * scale + offset)."""
        scale, offset = self._scale[signal] if signal in self._scale else (None, None)
        if scale is None:
            self.raw(signal)  # raises the KeyError naming the signals
        return self.raw(signal).astype(np.float64) * scale + offset


@dataclass
class BusLog:
    """A decoded log: one :class:`MessageRows` per message of the matrix, and what else was there.

    Attributes
    ----------
    path : Path
    n_frames : int
        Frames of every kind in the log.
    messages : dict of str to MessageRows
        Every message of the matrix (empty rows when it never appeared).
    unknown_ids : dict of int to int
        Classic data frames whose ID (key: 11-bit ID, or the ID with bit 31 set for a 29-bit
        ID) the matrix does not define, with their counts.
    kinds : dict of str to int
        Remote, CAN FD and error frames, counted and not decoded.
    epoch_s : float
        The time ``t_rel_s`` counts from [s as logged]: the one asked for, else the first
        frame's timestamp (0.0 for an empty log).
    frame_counts : dict of str to int, optional
        Frames of each message of the matrix in the log; given when ``messages`` holds only
        some of them (:func:`scan_bus_log`).
    """

    path: Path
    n_frames: int
    messages: dict[str, MessageRows]
    unknown_ids: dict[int, int]
    kinds: dict[str, int]
    epoch_s: float = 0.0
    frame_counts: dict[str, int] | None = None

    def __getitem__(self, name: str) -> MessageRows:
        try:
            return self.messages[name]
        except KeyError:
            if self.frame_counts is not None and name in self.frame_counts:
                raise KeyError(f"message {name!r} was counted, not kept, in this read of {self.path} "
                               "(scan_bus_log keep=...)") from None
            raise KeyError(f"no message {name!r} in the matrix") from None

    def count(self, name: str) -> int:
        """Frames of message ``name`` in the log (0 for a message of the matrix never seen)."""
        if self.frame_counts is not None:
            return int(self.frame_counts.get(name, 0))
        return len(self.messages[name]) if name in self.messages else 0

    @property
    def t_end_s(self) -> float:
        """Latest timestamp of the log (nan when empty)."""
        ends = [m.t_s[-1] for m in self.messages.values() if len(m)]
        return max(ends) if ends else float("nan")

    def distance_m(self, t_s: np.ndarray | float, *, truth: str = "PLANT_Truth",
                   signal: str = "Distance") -> np.ndarray:
        """Distance driven [m] at times ``t_s``, from the truth frames (linear in between).

        Before the first truth frame the distance is its first value; after the last one it
        is extrapolated with the speed of the last two (NaN without any truth frame).
        """
        m = self[truth]
        ok = m.valid
        t, x = m.t_s[ok], m[signal][ok]
        t_q = np.asarray(t_s, dtype=np.float64)
        if t.size == 0:
            return np.full(t_q.shape, np.nan)
        out = np.interp(t_q, t, x)
        if t.size >= 2 and t[-1] > t[-2]:
            v = (x[-1] - x[-2]) / (t[-1] - t[-2])
            late = t_q > t[-1]
            out = np.where(late, x[-1] + v * (t_q - t[-1]), out)
        return out


def read_bus_log(path: str | Path, db=None, *, epoch_s: float | None = None,
                 error: type[Exception] = LogReadError) -> BusLog:
    """Read and decode a whole log (any format python-can or the candump reader knows).

    Parameters
    ----------
    path : str or Path
    db : cantools Database, optional
        The matrix (default: the packaged ``suspension.dbc``).
    epoch_s : float, optional
        What ``t_rel_s`` counts from [s as logged]: a lockstep run's ``log_epoch_s``;
        default the first frame's timestamp (a run's log starts at its cycle 0).
    error : exception class
        Raised with a one-line message naming the file when it cannot be read.
    """
    return scan_bus_log(path, db, epoch_s=epoch_s, error=error)


def scan_bus_log(path: str | Path, db=None, *, epoch_s: float | None = None, keep: Iterable[str] | None = None,
                 consumers: Iterable = (), error: type[Exception] = LogReadError) -> BusLog:
    """:func:`read_bus_log` in one pass that need not hold the whole log.

    Only the messages named in ``keep`` (default: all) are in the returned log whole; every
    message's frames are counted (:meth:`BusLog.count`). Each of ``consumers`` (an object
    with ``names``, the messages it reads, and ``feed(rows)``) is fed, block after block of
    the file in log order, ``{name: MessageRows}`` of the block's frames of its messages
    (rows, times and signals as :func:`read_bus_log` gives them; a message without frames in
    the block is absent). A verdict that needs a per-cycle message as a stream, not whole,
    reads it so: memory then holds one block of it, whatever the log's length.
    """
    import dbc

    db = dbc.load_database() if db is None else db
    plans = {p.key: p for p in compile_database(db)}
    lengths = {frame_key(m.frame_id, m.is_extended_frame): int(m.length) for m in db.messages}
    kept = set(plans) if keep is None else {k for k, p in plans.items() if p.name in set(keep)}
    consumers = list(consumers)
    wanted = {p.name for p in plans.values() if any(p.name in c.names for c in consumers)}
    parts: dict[int, list[tuple]] = {k: [] for k in plans}
    counts = {k: 0 for k in plans}
    unknown: dict[int, int] = {}
    kinds = {"remote": 0, "fd": 0, "error": 0}
    n_total = 0
    known_keys = np.fromiter(plans, dtype=np.int64)
    epoch_us = None if epoch_s is None else round(epoch_s * 1e6)
    for block in iter_log_blocks(path, error=error):
        n = len(block)
        if n == 0:
            continue
        rows = np.arange(n_total, n_total + n, dtype=np.int64)
        n_total += n
        kinds["remote"] += int(np.count_nonzero(block.kind == REMOTE))
        kinds["fd"] += int(np.count_nonzero(block.kind == FD))
        kinds["error"] += int(np.count_nonzero(block.kind == ERROR))
        classic = block.kind == CLASSIC
        t_s = block.timestamps_s()
        t_us = block.timestamps_us()
        if epoch_us is None:
            epoch_us = int(t_us[0])
        t_rel = (t_us - epoch_us) / 1e6  # exact to the microsecond, unlike t_s - epoch_s
        keys = block.key
        known = np.isin(keys, known_keys) & classic
        other = classic & ~known
        if other.any():
            u, c = np.unique(keys[other], return_counts=True)
            for k, cnt in zip(u.tolist(), c.tolist()):
                unknown[k] = unknown.get(k, 0) + cnt
        fed: dict[str, MessageRows] = {}
        for key in np.unique(keys[known]).tolist():
            sel = known & (keys == key)
            part = (rows[sel], t_s[sel], block.dlc[sel], block.payload[sel], t_rel[sel])
            counts[key] += int(part[0].shape[0])
            if key in kept:
                parts[key].append(part)
            if plans[key].name in wanted:
                fed[plans[key].name] = _message_rows(plans[key], lengths[key], [part])
        for c in consumers:
            mine = {name: m for name, m in fed.items() if name in c.names}
            if mine:
                c.feed(mine)
    messages = {plan.name: _message_rows(plan, lengths[key], parts[key]) for key, plan in plans.items()
                if key in kept}
    return BusLog(path=Path(path), n_frames=n_total, messages=messages, unknown_ids=unknown, kinds=kinds,
                  epoch_s=(epoch_us or 0) / 1e6, frame_counts={plans[k].name: n for k, n in counts.items()})


def _message_rows(plan, length: int, chunks: list[tuple]) -> MessageRows:
    """One message's frames (``chunks`` of rows, t_s, dlc, payload, t_rel) decoded with the DBC."""
    key = plan.key
    row = np.concatenate([c[0] for c in chunks]) if chunks else np.zeros(0, np.int64)
    t_s = np.concatenate([c[1] for c in chunks]) if chunks else np.zeros(0)
    dlc = np.concatenate([c[2] for c in chunks]) if chunks else np.zeros(0, np.int16)
    payload = np.concatenate([c[3] for c in chunks]) if chunks else np.zeros(0, np.uint64)
    t_rel = np.concatenate([c[4] for c in chunks]) if chunks else np.zeros(0)
    dlc_ok = dlc == length
    raw = {s.name: extract_raw(payload, None, s) for s in plan.signals} if not any(
        s.big_endian for s in plan.signals) else {
        s.name: extract_raw(payload, payload.byteswap(), s) for s in plan.signals}
    if E2E_CRC_SIGNAL in raw and E2E_COUNTER_SIGNAL in raw:
        frame_id = key & ~EXTENDED_KEY_BIT
        pb = payload.astype("<u8", copy=False).view(np.uint8).reshape(-1, 8)
        crc = crc8_profile11(frame_id, pb, length)
        crc_ok = (crc == pb[:, 0]) & (raw[E2E_COUNTER_SIGNAL] <= 14) if len(pb) else np.zeros(0, bool)
    else:
        crc_ok = np.ones(row.shape, dtype=bool)
    return MessageRows(name=plan.name, frame_id=key & ~EXTENDED_KEY_BIT, row=row, t_s=t_s, t_rel_s=t_rel,
                       dlc_ok=dlc_ok, crc_ok=crc_ok & dlc_ok, _raw=raw,
                       _scale={s.name: (s.scale, s.offset) for s in plan.signals})
