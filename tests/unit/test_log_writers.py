"""tools.logs.writers: candump -L exactly as can-utils writes it, read back by the tools of its world;
.asc/.blf/.mf4 dated by the measurement's start; the same frames give the same bytes."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import can
import pytest

from plant.scenario import DEFAULT_LOG_EPOCH_S
from tools.logs.reader import read_log_frames
from tools.logs.writers import CandumpWriter, candump_line, check_log_name, log_suffix, open_log_writer

T0 = DEFAULT_LOG_EPOCH_S


def _m(t, can_id=0x110, data=b"\x01\x02", **kw) -> can.Message:
    kw.setdefault("is_extended_id", False)
    return can.Message(timestamp=t, arbitration_id=can_id, data=data, **kw)


def test_candump_line_is_candump_minus_l() -> None:
    assert candump_line(_m(T0 + 0.002), "can0") == "(1767225600.002000) can0 110#0102\n"
    assert candump_line(_m(0.5), "can0") == "(0000000000.500000) can0 110#0102\n"  # %010lu.%06lu
    assert candump_line(_m(1.0, 0x18FF1234, b"", is_extended_id=True), "can0") == "(0000000001.000000) can0 18FF1234#\n"
    assert candump_line(_m(1.0, data=None, is_remote_frame=True, dlc=8), "c") == "(0000000001.000000) c 110#R8\n"
    assert candump_line(_m(1.0, data=None, is_remote_frame=True, dlc=0), "c") == "(0000000001.000000) c 110#R\n"
    assert candump_line(_m(1.0, data=bytes(12), is_fd=True, bitrate_switch=True), "c") \
        == "(0000000001.000000) c 110##1" + "00" * 12 + "\n"
    err = can.Message(timestamp=1.0, is_error_frame=True, data=b"\x04")
    assert candump_line(err, "c") == "(0000000001.000000) c 20000080#0400000000000000\n"
    assert candump_line(_m(1.0, is_rx=False), "c", direction=True).endswith("110#0102 T\n")
    assert candump_line(_m(1.0), "c", direction=True).endswith("110#0102 R\n")


def _lockstep(path: Path, n: int = 2000, **kw) -> Path:
    w = open_log_writer(path, start_s=T0, **kw)
    for k in range(n):
        w(_m(T0 + round(k * 0.002, 6), 0x110 + k % 3, bytes([k % 256, 7, 0, k // 256])))
    w.stop()
    return path


def test_candump_log_reads_back_in_python_can_and_our_reader(tmp_path) -> None:
    log = _lockstep(tmp_path / "bus.log")
    lines = log.read_text().splitlines()
    assert len(lines) == 2000 and lines[0] == "(1767225600.000000) cdc0 110#00070000"
    assert not any(ln.endswith((" R", " T")) for ln in lines)
    msgs = list(can.LogReader(str(log)))
    assert [round(m.timestamp - T0, 6) for m in msgs[:3]] == [0.0, 0.002, 0.004]
    assert [f.data for f in read_log_frames(log)] == [bytes(m.data) for m in msgs]


@pytest.mark.skipif(not shutil.which("log2long"), reason="can-utils is not installed")
def test_can_utils_read_every_line_and_log2asc_dates_it_2026_once(tmp_path) -> None:
    log = _lockstep(tmp_path / "bus.log")
    r = subprocess.run(["log2long"], stdin=log.open("rb"), capture_output=True, timeout=60)
    assert r.returncode == 0 and len(r.stdout.splitlines()) == 2000
    r = subprocess.run(["log2asc", "-I", str(log), "cdc0"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    dates = [ln for ln in r.stdout.splitlines() if ln.startswith("date ")]
    assert dates == ["date Thu Jan  1 00:00:00 2026"], dates[:3]


@pytest.mark.skipif(not shutil.which("tshark"), reason="tshark (Wireshark) is not installed")
@pytest.mark.parametrize("direction", [False, True])
def test_tshark_reads_every_line_and_refuses_the_direction_flag(tmp_path, direction) -> None:
    log = _lockstep(tmp_path / "bus.log", direction=direction)
    r = subprocess.run(["tshark", "-r", str(log), "-T", "fields", "-e", "frame.time_epoch", "-e", "can.id"],
                       capture_output=True, text=True, timeout=120)
    if direction:  # python-can's flag: what Wireshark 4.0 refuses (why it is off by default)
        assert r.returncode != 0
        return
    assert r.returncode == 0, r.stderr
    rows = [ln.split("\t") for ln in r.stdout.splitlines()]
    assert len(rows) == 2000
    assert float(rows[0][0]) == T0 and int(rows[-1][1]) == 0x110 + 1999 % 3


@pytest.mark.parametrize("name", ["bus.log", "bus.log.gz", "bus.asc", "bus.blf"])
def test_the_same_frames_give_the_same_bytes(tmp_path, name) -> None:
    a = _lockstep(tmp_path / "a" / name if (tmp_path / "a").mkdir() is None else None)
    b = _lockstep(tmp_path / "b" / name if (tmp_path / "b").mkdir() is None else None)
    assert a.read_bytes() == b.read_bytes()
    assert len(list(can.LogReader(str(a)))) == 2000


def test_asc_is_dated_by_the_measurement_start(tmp_path) -> None:
    import datetime

    log = _lockstep(tmp_path / "bus.asc")
    head = log.read_text().splitlines()[0]
    assert head.startswith("date ") and head.endswith(" 2026"), head
    want = datetime.datetime.fromtimestamp(T0).strftime("%a %b %d %H:%M:%S")
    assert want in head


def test_mf4_starts_at_the_epoch_with_times_from_zero(tmp_path) -> None:
    asammdf = pytest.importorskip("asammdf", reason="asammdf is not installed (pip install 'cdc-sil[mf4]')")
    log = _lockstep(tmp_path / "bus.mf4")
    mdf = asammdf.MDF(str(log))
    try:
        assert mdf.header.start_time.timestamp() == T0
        t = mdf.get("CAN_DataFrame.ID").timestamps
        assert len(t) == 2000 and t[0] == 0.0 and abs(t[-1] - 3.998) < 1e-6  # float stamps: sub-us
    finally:
        mdf.close()
    msgs = list(can.LogReader(str(log)))
    assert len(msgs) == 2000 and msgs[0].timestamp == T0


def test_names_pick_the_format() -> None:
    assert [log_suffix(n) for n in ("a.log", "a.LOG.gz", "x.asc", "x.blf", "x.mf4", "x.csv", ".log")] == \
        [".log", ".log.gz", ".asc", ".blf", ".mf4", None, None]
    with pytest.raises(ValueError, match=r"\.log, \.log\.gz, \.asc, \.blf, \.mf4"):
        check_log_name("run.trc")


def test_gzip_log_reads_back(tmp_path) -> None:
    log = _lockstep(tmp_path / "bus.log.gz")
    assert len(list(read_log_frames(log))) == 2000
    assert isinstance(open_log_writer(tmp_path / "x.log"), CandumpWriter)


def test_mf4_blocks_hold_every_frame_python_cans_writer_holds(tmp_path) -> None:
    """Data frames appended in blocks (one part-filled at the end), remote, error and FD frames
    among them: python-can reads back what its own frame-by-frame MF4 writer gives."""
    pytest.importorskip("asammdf", reason="asammdf is not installed (pip install 'cdc-sil[mf4]')")
    from tools.logs.writers import _mf4_writer

    msgs = []
    for i in range(40):
        t = T0 + i * 0.002
        msgs.append(_m(t, 0x110 + i % 3, bytes([i, 255 - i, i % 7])))
        if i % 9 == 4:
            msgs.append(_m(t, 0x18FF1234, bytes(range(8)), is_extended_id=True, is_rx=False))
        if i % 11 == 5:
            msgs.append(_m(t, 0x120, b"", is_remote_frame=True, dlc=8))
        if i % 13 == 6:
            msgs.append(can.Message(timestamp=t, is_error_frame=True))
        if i % 17 == 7:
            msgs.append(_m(t, 0x111, bytes(range(12)), is_fd=True, bitrate_switch=True))

    def read(path):
        return sorted((round((m.timestamp - T0) * 1e6), m.arbitration_id, m.is_extended_id, m.is_remote_frame,
                       m.is_error_frame, m.is_fd, m.bitrate_switch, m.dlc, bytes(m.data), m.is_rx)
                      for m in can.LogReader(str(path)))

    ours, theirs = tmp_path / "blocks.mf4", tmp_path / "python-can.mf4"
    w = _mf4_writer(ours, T0, block=7)
    ref = can.io.MF4Writer(str(theirs))
    ref._mdf.header.start_time = w._mdf.header.start_time
    ref.last_timestamp = ref._start_time = float(T0)
    for m in msgs:
        w.on_message_received(m)
        ref.on_message_received(m)
    w.stop()
    ref.stop()
    got = read(ours)
    assert len(got) == len(msgs) and got == read(theirs)


def test_candump_writer_fast_lines_are_candump_line(tmp_path) -> None:
    """The writer's own path for data frames writes what candump_line writes, frame for frame."""
    import random

    rnd = random.Random(5)
    msgs = []
    t = T0
    for k in range(3000):
        if k % 3 == 0:
            t += rnd.choice((0.002, 0.0, 1e-7, 0.0000005, 0.0000004999))
        kind = rnd.random()
        ext = kind < 0.1
        cid = rnd.randrange(1 << 29) if ext else rnd.choice((0x000, 0x110, 0x7FF, rnd.randrange(0x800)))
        data = bytes(rnd.randrange(256) for _ in range(rnd.randrange(9)))
        extra = {}
        if 0.1 <= kind < 0.15:
            extra = {"is_remote_frame": True, "data": None, "dlc": rnd.randrange(9)}
        elif 0.15 <= kind < 0.2:
            extra = {"is_error_frame": True}
        elif 0.2 <= kind < 0.3:
            data = bytearray(data)
        m = _m(max(t, 0.0), cid, data, is_extended_id=ext)
        for key, v in extra.items():
            setattr(m, key, v)
        msgs.append(m)
    w = CandumpWriter(tmp_path / "a.log", channel="cdc0")
    for m in msgs:
        w(m)
    w.stop()
    assert (tmp_path / "a.log").read_text() == "".join(candump_line(m, "cdc0") for m in msgs)
