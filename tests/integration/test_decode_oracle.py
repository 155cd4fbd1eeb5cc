"""``cdc-sil decode`` held to the library path over whole logs, every cell.

The oracle is what a CAN engineer would write by hand: python-can's ``can.LogReader`` over
the same file and cantools' ``decode_message`` on every classic frame whose ID and length
are the DBC's. The fast decoder (vectorised candump reader for ``.log``/``.log.gz``, the same
LogReader for the other formats) must give the same rows, in the same order, with the same
timestamp text and the same value in every signal cell (exact: the matrix's factors are
powers of two, so a decimal cell and cantools' float are the same number), and empty cells
where the row's frame does not carry a signal.

Logs: a lockstep run (plant and ECU apps in closed loop, 10.2 s simulated, stamped from 0 so
the timestamp text grows from ``9.998000`` to ``10.000000`` inside a chunk, and again from a
2026 epoch), realtime-like wall-clock timestamps with jitter and python-can's direction
flags, and a log with faults (corrupted CRCs, wrong lengths, unknown and 29-bit IDs,
remote, error and CAN FD frames); each written as ``.log``, ``.log.gz``, ``.asc`` and
``.blf`` (and ``.mf4`` when asammdf is installed).
"""

from __future__ import annotations

import csv
import gzip
import io
import random
from decimal import Decimal
from pathlib import Path

import can
import pytest

import dbc
from closed_loop import lockstep_closed_loop
from tools.logs.decode import decode_log

pytestmark = pytest.mark.slow  # ~16 000-row logs in five formats, each against a per-frame oracle

CHANNEL = "cdc0"
EPOCH_S = 1_767_225_600  # 2026-01-01T00:00:00Z


@pytest.fixture(scope="module")
def db():
    return dbc.load_database()


def _lockstep_frames() -> list[tuple[int, object]]:
    """(cycle, Frame) in bus order of a closed-loop lockstep run of 10.2 s."""
    frames, _app, _driver = lockstep_closed_loop({"seed": 3, "road": [{"level": "C", "length_m": 400.0}],
                                                  "speed": {"v_kmh": 100.0}, "duration_s": 10.2})
    return frames


def _msg(t_s: float, can_id: int, data: bytes, *, ext: bool = False, **kw) -> can.Message:
    return can.Message(timestamp=t_s, arbitration_id=can_id, data=data, is_extended_id=ext,
                       channel=CHANNEL, **kw)


@pytest.fixture(scope="module")
def lockstep_frames():
    return _lockstep_frames()


def _lockstep_messages(frames, t0_s: float) -> list[can.Message]:
    return [_msg(t0_s + round(k * 0.002, 6), f.can_id, f.data, is_rx=True) for k, f in frames]


def _realtime_messages(frames) -> list[can.Message]:
    """The same frames on a wall clock: 1.7e9 s, jitter of up to 0.3 ms, R and T flags."""
    rng = random.Random(5)
    t = 1_700_000_123.456789
    out = []
    for _k, f in frames[:6000]:
        t += rng.uniform(0.0, 0.0006)
        out.append(_msg(t, f.can_id, f.data, is_rx=rng.random() < 0.7))
    return out


def _fault_messages(frames) -> list[can.Message]:
    """Lockstep frames with faults mixed in, on wall-clock-like timestamps."""
    rng = random.Random(9)
    t = 1_767_225_600.0
    out = []
    for i, (_k, f) in enumerate(frames[:5000]):
        t += 0.0005
        data = f.data
        if i % 53 == 7:  # a corrupted CRC: still decoded (the decoder does not judge E2E)
            data = bytes([data[0] ^ 0xA5]) + data[1:]
        if i % 61 == 3:
            data = data[:-1]  # wrong length: not a row
        out.append(_msg(t, f.can_id, data))
        if i % 97 == 11:
            out.append(_msg(t, 0x7AB, bytes(rng.randrange(256) for _ in range(8))))
        if i % 89 == 13:
            out.append(_msg(t, 0x18FF1234, bytes(range(3)), ext=True))
        if i % 101 == 17:
            out.append(_msg(t, 0x110, b"", is_remote_frame=True, dlc=8))
        if i % 103 == 19:
            out.append(can.Message(timestamp=t, is_error_frame=True, channel=CHANNEL))
        if i % 107 == 23:
            out.append(_msg(t, 0x111, bytes(12), is_fd=True))
    return out


def _write(path: Path, msgs: list[can.Message]) -> Path:
    if path.suffix == ".gz":
        buf = io.StringIO()
        writer = can.CanutilsLogWriter(buf)
        for m in msgs:
            writer.on_message_received(m)
        path.write_bytes(gzip.compress(buf.getvalue().encode()))
        return path
    with can.Logger(str(path)) as logger:
        for m in msgs:
            logger.on_message_received(m)
    return path


def _write_candump_exact(path: Path, msgs: list[can.Message]) -> Path:
    """candump -L as can-utils writes it: no direction flag."""
    lines = []
    for m in msgs:
        ident = f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}"
        us = round(m.timestamp * 1e6)
        lines.append(f"({us // 1_000_000:010d}.{us % 1_000_000:06d}) {CHANNEL} {ident}#{bytes(m.data).hex().upper()}\n")
    path.write_text("".join(lines))
    return path


def _oracle(path: Path, db) -> tuple[list[str], list[list[str]]]:
    """Header and rows from can.LogReader + cantools (what the CSV must hold)."""
    messages = sorted(db.messages, key=lambda m: (m.frame_id | (1 << 31 if m.is_extended_frame else 0)))
    columns = [f"{m.name}.{s.name}" for m in messages for s in m.signals]
    index = {c: i for i, c in enumerate(columns)}
    by_key = {(m.frame_id, m.is_extended_frame): m for m in messages}
    rows = []
    for msg in can.LogReader(str(path)):
        if msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            continue
        m = by_key.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if m is None or len(msg.data) != m.length:
            continue
        values = db.decode_message(m.frame_id, bytes(msg.data), decode_choices=False, scaling=True)
        row = [""] * len(columns)
        for name, v in values.items():
            row[index[f"{m.name}.{name}"]] = v
        rows.append([f"{msg.timestamp:.6f}"] + row)
    return ["timestamp"] + columns, rows


def _assert_same(path: Path, db, tmp_path: Path) -> int:
    out = tmp_path / (path.name + ".csv")
    decode_log(path, out, db)
    text = out.read_bytes()
    assert b"\0" not in text, "a NUL byte in the CSV"
    got = list(csv.reader(io.StringIO(text.decode("ascii"))))
    header, want = _oracle(path, db)
    assert got[0] == header
    got = got[1:]
    assert len(got) == len(want), (path.name, len(got), len(want))
    for i, (g, w) in enumerate(zip(got, want)):
        # the log's own text (candump pads seconds to 10 digits): the same number, to the microsecond
        assert Decimal(g[0]) == Decimal(w[0]), (path.name, i, "timestamp", g[0], w[0])
        for col, (cell, value) in enumerate(zip(g[1:], w[1:]), start=1):
            if value == "":
                assert cell == "", (path.name, i, header[col], cell)
            else:
                assert cell != "" and Decimal(cell) == Decimal(value), (path.name, i, header[col], cell, value)
    return len(got)


SUFFIXES = [".log", ".log.gz", ".asc", ".blf", ".mf4"]


def _formats():
    params = []
    for s in SUFFIXES:
        marks = []
        if s == ".mf4":
            try:
                import asammdf  # noqa: F401
            except ImportError:
                marks = [pytest.mark.skip(reason="asammdf is not installed (pip install 'cdc-sil[mf4]')")]
        params.append(pytest.param(s, id=s.lstrip("."), marks=marks))
    return params


@pytest.mark.parametrize("suffix", _formats())
@pytest.mark.parametrize("kind", ["lockstep_from_0", "lockstep_epoch", "realtime", "faults"])
def test_fast_decoder_equals_logreader_and_cantools(kind, suffix, lockstep_frames, db, tmp_path):
    if kind == "lockstep_from_0":
        msgs = _lockstep_messages(lockstep_frames, 0.0)
    elif kind == "lockstep_epoch":
        msgs = _lockstep_messages(lockstep_frames, EPOCH_S)
    elif kind == "realtime":
        msgs = _realtime_messages(lockstep_frames)
    else:
        msgs = _fault_messages(lockstep_frames)
    if suffix == ".asc" and kind == "lockstep_from_0":
        pytest.skip("python-can's ASC reader takes times < 1 s of a log that starts at 0 as relative to the first frame")
    log = _write(tmp_path / f"{kind}{suffix}", msgs)
    rows = _assert_same(log, db, tmp_path)
    if kind.startswith("lockstep"):
        assert rows > 16_000  # every frame of the run is a row
    else:
        assert rows > 4_000


@pytest.mark.parametrize("kind", ["lockstep_from_0", "lockstep_epoch", "faults"])
def test_candump_without_direction_flag(kind, lockstep_frames, db, tmp_path):
    msgs = (_fault_messages(lockstep_frames) if kind == "faults"
            else _lockstep_messages(lockstep_frames, 0.0 if kind == "lockstep_from_0" else EPOCH_S))
    msgs = [m for m in msgs if not (m.is_remote_frame or m.is_error_frame or m.is_fd)]
    log = _write_candump_exact(tmp_path / f"{kind}-exact.log", msgs)
    assert "(0000000009.998000)" in log.read_text() or kind != "lockstep_from_0"
    _assert_same(log, db, tmp_path)


def test_timestamp_text_that_grows_inside_a_chunk(db, tmp_path):
    """The two lines of the report: no NUL, every timestamp cell the log's text."""
    log = tmp_path / "grow.log"
    log.write_text("(9.998000) cdc0 120#05007213 R\n(10.000000) cdc0 120#05007213 R\n"
                   "(9.5) cdc0 120#05007213\n")
    out = tmp_path / "grow.csv"
    decode_log(log, out, db)
    rows = list(csv.reader(io.StringIO(out.read_text())))[1:]
    assert [r[0] for r in rows] == ["9.998000", "10.000000", "9.5"]
    assert len({len(r) for r in rows}) == 1
