"""tools.logs.decode / ``cdc-sil decode``: our CSV equals cantools' decoding, frame by frame."""

from __future__ import annotations

import csv
import gzip
import io
import random
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from tools.cli import main as cli_main
from tools.logs.decode import LogReadError, decode_log, measure_decode_throughput

# The project's matrix shape (little-endian, power-of-two factors, E2E bytes) plus messages
# that exercise what the matrix lacks: big-endian, odd scales/offsets, a 29-bit ID,
# multiplexing, a 64-bit signal.
FIXTURE_DBC = r'''VERSION ""

NS_ :

BS_:

BU_: ECU PLANT LOGGER

BO_ 256 ECU_DamperCmd: 8 ECU
 SG_ E2E_CRC : 0|8@1+ (1,0) [0|255] "" PLANT
 SG_ E2E_Counter : 8|4@1+ (1,0) [0|14] "" PLANT
 SG_ CmdStatus : 12|4@1+ (1,0) [0|15] "" PLANT
 SG_ CycleEcho : 16|16@1+ (1,0) [0|65535] "" PLANT
 SG_ I_Front_mA : 32|12@1+ (1,0) [0|2500] "mA" PLANT
 SG_ I_Rear_mA : 44|12@1+ (1,0) [0|2500] "mA" PLANT

BO_ 272 PLANT_AccelAxle: 8 PLANT
 SG_ E2E_CRC : 0|8@1+ (1,0) [0|255] "" ECU
 SG_ E2E_Counter : 8|4@1+ (1,0) [0|14] "" ECU
 SG_ CycleCounter : 16|16@1+ (1,0) [0|65535] "" ECU
 SG_ AccAxleFront : 32|16@1- (0.00390625,0) [-128|127.99609375] "m/s^2" ECU
 SG_ AccAxleRear : 48|16@1- (0.00390625,0) [-128|127.99609375] "m/s^2" ECU

BO_ 273 PLANT_AccelBody: 8 PLANT
 SG_ E2E_CRC : 0|8@1+ (1,0) [0|255] "" ECU
 SG_ E2E_Counter : 8|4@1+ (1,0) [0|14] "" ECU
 SG_ AccBodyFront : 16|16@1- (0.0009765625,0) [-32|31.9990234375] "m/s^2" ECU
 SG_ AccBodyRear : 32|16@1- (0.0009765625,0) [-32|31.9990234375] "m/s^2" ECU
 SG_ AccBodyCoM : 48|16@1- (0.0009765625,0) [-32|31.9990234375] "m/s^2" ECU

BO_ 288 PLANT_VehicleSpeed: 4 PLANT
 SG_ E2E_CRC : 0|8@1+ (1,0) [0|255] "" ECU
 SG_ E2E_Counter : 8|4@1+ (1,0) [0|14] "" ECU
 SG_ VehicleSpeed : 16|16@1+ (0.00390625,0) [0|255.99609375] "m/s" ECU

BO_ 768 ECU_Status: 8 ECU
 SG_ RoadLevel : 0|4@1+ (1,0) [0|15] "" PLANT,LOGGER
 SG_ SensorUsed : 4|2@1+ (1,0) [0|2] "" PLANT,LOGGER
 SG_ ClassifierError : 8|16@1+ (0.015625,0) [0|1023.984375] "" PLANT,LOGGER
 SG_ LogGdEstimate : 24|16@1- (0.0009765625,0) [-32|31.9990234375] "" PLANT,LOGGER
 SG_ Beta : 40|8@1+ (0.0078125,0) [0|1.9921875] "" PLANT,LOGGER
 SG_ FaultBits : 48|8@1+ (1,0) [0|255] "" PLANT,LOGGER

BO_ 769 ECU_FaultCounters: 6 ECU
 SG_ CrcErrors : 0|8@1+ (1,0) [0|255] "" LOGGER
 SG_ CounterErrors : 8|8@1+ (1,0) [0|255] "" LOGGER
 SG_ LengthErrors : 16|8@1+ (1,0) [0|255] "" LOGGER
 SG_ Timeouts : 24|8@1+ (1,0) [0|255] "" LOGGER
 SG_ UnknownIds : 32|8@1+ (1,0) [0|255] "" LOGGER
 SG_ OutOfRange : 40|8@1+ (1,0) [0|255] "" LOGGER

BO_ 784 PLANT_Truth: 8 PLANT
 SG_ TrueLevel : 0|4@1+ (1,0) [0|15] "" LOGGER
 SG_ TrueLogGd : 8|16@1- (0.0009765625,0) [-32|31.9990234375] "" LOGGER
 SG_ Distance : 24|24@1+ (0.0625,0) [0|1048575.9375] "m" LOGGER

BO_ 1024 TEST_BigEndian: 8 LOGGER
 SG_ BeU12 : 7|12@0+ (1,0) [0|4095] "" LOGGER
 SG_ BeS10 : 11|10@0- (0.5,-3) [-259|252.5] "" LOGGER
 SG_ BeU32 : 31|32@0+ (0.1,0) [0|429496729.5] "" LOGGER
 SG_ LeS7 : 56|7@1- (1,0) [-64|63] "" LOGGER

BO_ 1280 TEST_Mux: 4 LOGGER
 SG_ Mux M : 0|8@1+ (1,0) [0|1] "" LOGGER
 SG_ MuxA m0 : 8|16@1+ (0.5,0) [0|32767.5] "" LOGGER
 SG_ MuxB m1 : 8|16@1- (1,-10) [-32778|32757] "" LOGGER

BO_ 1281 TEST_Wide: 8 LOGGER
 SG_ Wide64 : 0|64@1- (1,0) [-9223372036854775808|9223372036854775807] "" LOGGER

BO_ 2566853172 TEST_Extended: 3 LOGGER
 SG_ ExtA : 0|24@1+ (0.01,-100) [-100|167672.15] "" LOGGER

VAL_ 768 RoadLevel 0 "A" 1 "B" 2 "C" 3 "D" 4 "E" 5 "F" 6 "G" 7 "H" 15 "unknown" ;
VAL_ 784 TrueLevel 0 "A" 1 "B" 2 "C" 3 "D" 4 "E" 5 "F" 6 "G" 7 "H" 15 "unknown" ;
'''

UNKNOWN_ID = 0x7AB
N_FRAMES = 1500


@pytest.fixture(scope="module")
def dbc_path(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("dbc") / "fixture.dbc"
    p.write_text(FIXTURE_DBC)
    return p


@pytest.fixture(scope="module")
def db(dbc_path):
    return cantools.database.load_file(str(dbc_path), strict=True)


def _random_message(rng: random.Random, db, t_s: float) -> can.Message:
    """A frame of a random DBC message, encoded by cantools from random raw values."""
    msg = rng.choice(db.messages)
    raw = {}
    for s in msg.signals:
        lo = -(1 << (s.length - 1)) if s.is_signed else 0
        hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        raw[s.name] = rng.randint(lo, hi)
    if msg.is_multiplexed():
        raw["Mux"] = rng.randint(0, 1)
        drop = "MuxB" if raw["Mux"] == 0 else "MuxA"
        raw.pop(drop)
    data = msg.encode(raw, scaling=False, strict=False)
    return can.Message(timestamp=t_s, arbitration_id=msg.frame_id,
                       is_extended_id=msg.is_extended_frame, data=data, channel="vcan0",
                       is_rx=rng.random() < 0.5)


def _frames(db, n: int, seed: int = 1) -> list[can.Message]:
    """Random DBC frames plus unknown IDs and wrong lengths, in time order."""
    rng = random.Random(seed)
    t = 1_700_000_000.0
    out = []
    for i in range(n):
        t += rng.randint(1, 3000) * 1e-6
        if i % 97 == 5:
            out.append(can.Message(timestamp=t, arbitration_id=UNKNOWN_ID, is_extended_id=False,
                                   data=bytes([i % 256, 1, 2]), channel="vcan0"))
        elif i % 89 == 7:
            out.append(can.Message(timestamp=t, arbitration_id=0x110, is_extended_id=False,
                                   data=bytes(range(5)), channel="vcan0"))
        else:
            out.append(_random_message(rng, db, t))
    return out


def _write_log(path: Path, frames) -> None:
    with can.Logger(str(path)) as logger:
        for m in frames:
            logger.on_message_received(m)


@pytest.fixture(scope="module")
def frames(db):
    return _frames(db, N_FRAMES)


@pytest.fixture(scope="module")
def log_rt(tmp_path_factory, frames) -> Path:
    p = tmp_path_factory.mktemp("logs") / "run.log"
    _write_log(p, frames)
    assert p.read_text().splitlines()[0].endswith((" R", " T"))
    return p


@pytest.fixture(scope="module")
def log_plain(tmp_path_factory, log_rt) -> Path:
    """candump -L without the trailing direction (CRLF line ends, too)."""
    p = tmp_path_factory.mktemp("logs") / "plain.log"
    lines = [ln[:-2] for ln in log_rt.read_text().splitlines()]
    p.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    return p


def _read_csv(path_or_text) -> list[dict[str, str]]:
    text = path_or_text if isinstance(path_or_text, str) else Path(path_or_text).read_text()
    return list(csv.DictReader(io.StringIO(text)))


def _expected(db, m: can.Message):
    """cantools' decoding of a frame (raw choices) or None if it is not decodable."""
    try:
        msg = db.get_message_by_frame_id(m.arbitration_id | (0x80000000 if m.is_extended_id else 0))
    except KeyError:
        try:
            msg = db.get_message_by_frame_id(m.arbitration_id)
        except KeyError:
            return None, None
    if msg.is_extended_frame != m.is_extended_id or len(m.data) != msg.length:
        return msg, None
    return msg, msg.decode(bytes(m.data), decode_choices=False, scaling=True)


def _assert_matches_cantools(db, frames, rows, fill: bool = False, t0_s: float = 0.0) -> None:
    decodable = [(m, *_expected(db, m)) for m in frames]
    decodable = [(m, msg, vals) for m, msg, vals in decodable if vals is not None]
    assert len(rows) == len(decodable)
    columns = [f"{msg.name}.{s.name}" for msg in sorted(db.messages, key=lambda x: x.frame_id)
               for s in msg.signals]
    assert list(rows[0].keys()) == ["timestamp"] + columns
    last: dict[str, str] = {}
    for row, (m, msg, vals) in zip(rows, decodable):
        assert float(row["timestamp"]) == pytest.approx(m.timestamp - t0_s, abs=1e-6)
        for col in columns:
            name, sig = col.split(".")
            if name == msg.name:
                if sig in vals:
                    cell = row[col]
                    assert cell != "", col
                    exp = vals[sig]
                    assert float(cell) == pytest.approx(exp, rel=1e-12, abs=1e-9), (col, cell, exp)
                    if isinstance(exp, int):  # cantools keeps integers exact (64-bit too)
                        assert cell == str(exp), (col, cell, exp)
                    last[col] = cell
                else:  # a multiplexed signal of another group
                    assert row[col] == last.get(col, "") if fill else row[col] == ""
            else:
                assert row[col] == (last.get(col, "") if fill else ""), col


@pytest.mark.parametrize("which", ["log_rt", "log_plain"])
def test_log_decodes_like_cantools(request, db, frames, tmp_path, which):
    log = request.getfixturevalue(which)
    out = tmp_path / "out.csv"
    stats = decode_log(log, out, db)
    _assert_matches_cantools(db, frames, _read_csv(out))
    assert stats.frames == N_FRAMES
    assert stats.malformed_lines == 0


def test_exact_decimals_of_power_of_two_factors(db, tmp_path):
    log = tmp_path / "one.log"
    log.write_text("(1700000000.000001) vcan0 110#000000000180FF7F R\n")
    out = tmp_path / "one.csv"
    decode_log(log, out, db, message="PLANT_AccelAxle")
    row = _read_csv(out)[0]
    assert row["timestamp"] == "1700000000.000001"
    assert row["PLANT_AccelAxle.AccAxleFront"] == "-127.99609375"
    assert row["PLANT_AccelAxle.AccAxleRear"] == "127.99609375"
    assert row["PLANT_AccelAxle.CycleCounter"] == "0"


def test_fill_forward_fills_and_survives_chunking(db, frames, log_rt, tmp_path):
    out = tmp_path / "fill.csv"
    decode_log(log_rt, out, db, fill=True, chunk_bytes=4096)
    _assert_matches_cantools(db, frames, _read_csv(out), fill=True)


def test_chunk_size_does_not_change_the_output(db, log_rt, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    decode_log(log_rt, a, db, keep_raw=True)
    decode_log(log_rt, b, db, keep_raw=True, chunk_bytes=1000)
    assert a.read_bytes() == b.read_bytes()


def test_asc_via_logreader_gives_the_same_rows(db, frames, tmp_path):
    asc = tmp_path / "run.asc"
    _write_log(asc, frames)
    out = tmp_path / "asc.csv"
    stats = decode_log(asc, out, db)
    rows = _read_csv(out)
    # .asc holds seconds since the start of the measurement, which python-can puts at the
    # first frame
    _assert_matches_cantools(db, frames, rows, t0_s=frames[0].timestamp)
    assert stats.frames == N_FRAMES


def test_gzip_log(db, frames, log_rt, tmp_path):
    gz = tmp_path / "run.log.gz"
    gz.write_bytes(gzip.compress(log_rt.read_bytes()))
    out = tmp_path / "gz.csv"
    decode_log(gz, out, db)
    _assert_matches_cantools(db, frames, _read_csv(out))


def test_unknown_ids_and_wrong_lengths_are_counted_and_kept_raw(db, frames, log_rt, tmp_path):
    n_unknown = sum(1 for m in frames if m.arbitration_id == UNKNOWN_ID)
    n_short = sum(1 for m in frames if m.arbitration_id == 0x110 and len(m.data) == 5)
    assert n_unknown and n_short
    out = tmp_path / "raw.csv"
    stats = decode_log(log_rt, out, db, keep_raw=True)
    assert stats.unknown_ids == {UNKNOWN_ID: n_unknown}
    assert stats.bad_length == {("PLANT_AccelAxle", 5): n_short}
    rows = _read_csv(out)
    assert len(rows) == N_FRAMES
    raw = [r for r in rows if r["raw_id"]]
    assert len(raw) == n_unknown + n_short
    assert {r["raw_id"] for r in raw} == {"7AB", "110"}
    assert "0001020304" in {r["raw_data"] for r in raw}
    assert all(all(v == "" for k, v in r.items() if "." in k) for r in raw)
    report = "\n".join(stats.report_lines())
    assert "0x7AB" in report and "PLANT_AccelAxle with 5 bytes" in report


def test_remote_fd_error_and_extended_frames(db, tmp_path):
    log = tmp_path / "kinds.log"
    log.write_text(
        "(1.000000) vcan0 110#R\n"
        "(1.000001) vcan0 110#R8 T\n"
        "(1.000002) vcan0 123##1001122\n"
        "(1.000003) vcan0 20000080#0000000000000000 R\n"
        "(1.000004) vcan0 18FF1234#102700\n"
        "(1.000005) can_long_name0 500#01FEFF00 T\n"
    )
    out = tmp_path / "kinds.csv"
    stats = decode_log(log, out, db)
    assert stats.non_classic == {"remote frames": 2, "CAN FD frames": 1, "error frames": 1}
    rows = _read_csv(out)
    assert len(rows) == 2
    ext = db.get_message_by_name("TEST_Extended").decode(bytes.fromhex("102700"))
    assert float(rows[0]["TEST_Extended.ExtA"]) == pytest.approx(ext["ExtA"])
    assert rows[1]["TEST_Mux.Mux"] == "1" and rows[1]["TEST_Mux.MuxA"] == ""
    assert rows[1]["TEST_Mux.MuxB"] == str(-2 - 10)


def test_malformed_line_reported_with_its_number(db, tmp_path):
    log = tmp_path / "bad.log"
    good = "(1700000000.000001) vcan0 120#00000001 R\n"
    log.write_text(good * 2 + "(1700000000.x) vcan0 120#00 R\n" + good + "garbage here\n")
    out = tmp_path / "bad.csv"
    stats = decode_log(log, out, db)
    assert stats.malformed_lines == 2
    assert [n for n, _ in stats.malformed_examples] == [3, 5]
    assert len(_read_csv(out)) == 3
    with pytest.raises(LogReadError, match=r"bad\.log:3: malformed"):
        decode_log(log, out, db, strict=True)


def test_empty_and_unreadable_logs(db, tmp_path, capsys):
    empty = tmp_path / "empty.log"
    empty.write_text("")
    out = tmp_path / "empty.csv"
    stats = decode_log(empty, out, db)
    assert stats.frames == 0
    assert out.read_text().splitlines()[0].startswith("timestamp,ECU_DamperCmd.E2E_CRC")
    assert len(out.read_text().splitlines()) == 1
    binary = tmp_path / "noise.log"
    binary.write_bytes(bytes(random.Random(3).randrange(256) for _ in range(5000)))
    with pytest.raises(LogReadError, match="not a candump -L log"):
        decode_log(binary, tmp_path / "noise.csv", db)
    with pytest.raises(LogReadError, match="no such log"):
        decode_log(tmp_path / "missing.log", out, db)
    bad_asc = tmp_path / "bad.blf"
    bad_asc.write_bytes(b"this is not a blf file at all" * 10)
    with pytest.raises(LogReadError):
        decode_log(bad_asc, out, db)


def test_cli_exit_codes_and_outputs(dbc_path, frames, log_rt, tmp_path, capsys):
    out = tmp_path / "cli.csv"
    assert cli_main(["decode", str(log_rt), "--dbc", str(dbc_path), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "frames with IDs not in the DBC" in err and "length is not the DBC's" in err
    assert len(_read_csv(out)) == sum(1 for m in frames if m.arbitration_id != UNKNOWN_ID
                                      and not (m.arbitration_id == 0x110 and len(m.data) == 5))

    assert cli_main(["decode", str(log_rt), "--dbc", str(dbc_path), "--out", "-",
                     "--message", "PLANT_VehicleSpeed", "-q"]) == 0
    captured = capsys.readouterr()
    rows = _read_csv(captured.out)
    n_speed = sum(1 for m in frames if m.arbitration_id == 0x120)
    assert len(rows) == n_speed and list(rows[0]) == [
        "timestamp", "PLANT_VehicleSpeed.E2E_CRC", "PLANT_VehicleSpeed.E2E_Counter",
        "PLANT_VehicleSpeed.VehicleSpeed"]

    default_out = log_rt.with_suffix(".csv")
    assert cli_main(["decode", str(log_rt), "--dbc", str(dbc_path), "-q"]) == 0
    assert default_out.exists()
    default_out.unlink()

    cases = [
        ["decode", str(tmp_path / "missing.log"), "--dbc", str(dbc_path)],
        ["decode", str(log_rt), "--dbc", str(tmp_path / "missing.dbc")],
        ["decode", str(log_rt), "--dbc", str(dbc_path), "--message", "NoSuchMessage"],
        ["decode", str(log_rt), "--dbc", str(dbc_path), "--out", str(log_rt)],
    ]
    noise = tmp_path / "noise.log"
    noise.write_text("hello\nworld\n")
    cases.append(["decode", str(noise), "--dbc", str(dbc_path), "--out", str(out)])
    bad_dbc = tmp_path / "bad.dbc"
    bad_dbc.write_text("BO_ nonsense\n")
    cases.append(["decode", str(log_rt), "--dbc", str(bad_dbc)])
    capsys.readouterr()
    for argv in cases:
        assert cli_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("cdc-sil decode: error:"), (argv, err)


def test_measure_decode_throughput(db, dbc_path, tmp_path):
    log = tmp_path / "bench.log"
    _write_log(log, _frames(db, 300, seed=5))
    r = measure_decode_throughput(log, dbc_path)
    assert r["frames"] == 300
    for key in ("ours_frames_per_s", "ours_cli_frames_per_s", "cantools_frames_per_s"):
        assert r[key] > 0
    assert r["ratio"] == pytest.approx(r["ours_frames_per_s"] / r["cantools_frames_per_s"])


def test_project_dbc(tmp_path):
    import dbc

    db = dbc.load_database()
    frames = _frames(db, 400, seed=9)
    log = tmp_path / "project.log"
    _write_log(log, frames)
    out = tmp_path / "project.csv"
    decode_log(log, out, db)
    _assert_matches_cantools(db, frames, _read_csv(out))


def test_regular_lines_take_the_vectorised_path(db, log_rt, log_plain, tmp_path, monkeypatch):
    """The per-line fallback is for odd lines only: a regular log must never reach it."""
    from tools.logs import candump

    def refuse(line):
        raise AssertionError(f"slow path taken for {line!r}")

    monkeypatch.setattr(candump, "_parse_line_slow", refuse)
    frames_in = sum(1 for _ in open(log_rt))
    for log in (log_rt, log_plain):
        block, n = candump.parse_chunk(np.frombuffer(log.read_bytes(), dtype=np.uint8), 1)
        assert n == len(block) == frames_in


def test_parallel_workers_write_the_same_csv(db, dbc_path, log_rt, tmp_path, capsys):
    one, two = tmp_path / "one.csv", tmp_path / "two.csv"
    s1 = decode_log(log_rt, one, db, keep_raw=True, chunk_bytes=8192)
    s2 = decode_log(log_rt, two, db, keep_raw=True, chunk_bytes=8192, jobs=2)
    assert one.read_bytes() == two.read_bytes()
    assert (s1.frames, s1.rows, s1.unknown_ids, s1.bad_length) == \
        (s2.frames, s2.rows, s2.unknown_ids, s2.bad_length)
    assert cli_main(["decode", str(log_rt), "--dbc", str(dbc_path), "--jobs", "0"]) == 2
