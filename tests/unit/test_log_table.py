"""tools.logs.table: a log decoded into per-message arrays, CRCs recomputed, any format."""

from __future__ import annotations

import random

import can
import numpy as np
import pytest

import dbc
from dbc.codec import RawCodec
from dbc.e2e import DATA_IDS, check_crc, protected
from tools.logs.reader import LogReadError
from tools.logs.table import crc8_profile11, read_bus_log


def _frames(n: int = 300, seed: int = 3):
    """A mixed stream: every matrix message (some corrupted or short), unknown and 29-bit IDs."""
    rnd = random.Random(seed)
    codec = RawCodec()
    names = list(dbc.FRAME_IDS)
    out = []
    for k in range(n):
        name = names[k % len(names)]
        c = codec[name]
        data = bytes(rnd.randrange(256) for _ in range(c.length))
        data = protected(c.frame_id, data, k % 15)
        kind = rnd.random()
        if kind < 0.1:
            data = bytes([data[0] ^ 0x5A]) + data[1:]       # bad CRC
        elif kind < 0.15:
            data = data[:-1]                              # short
        out.append((k * 0.002, c.frame_id, data, False))
        if k % 50 == 7:
            out.append((k * 0.002, 0x7AB, b"\x01\x02", False))  # not in the matrix
            out.append((k * 0.002, c.frame_id, data, True))     # an input's ID as 29 bits
    return out


def _write(path, frames):
    with can.Logger(str(path)) as writer:
        for t, fid, data, ext in frames:
            writer(can.Message(timestamp=1_700_000_000 + t, arbitration_id=fid, data=data,
                               is_extended_id=ext, channel="cdc0"))


def test_vectorised_crc_equals_the_e2e_reference():
    rnd = np.random.default_rng(5)
    payload = rnd.integers(0, 256, size=(500, 8), dtype=np.uint8)
    payload[:, 1] = (payload[:, 1] & 0xF0) | (payload[:, 1] % 15)  # a valid counter 0..14
    for name, fid in dbc.FRAME_IDS.items():
        length = RawCodec()[name].length
        payload[:, 0] = crc8_profile11(fid, payload, length)
        for row in payload:
            data = bytes(row[:length])
            assert check_crc(fid, data)
            assert not check_crc(fid, bytes([data[0] ^ 1]) + data[1:])


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_every_frame_is_placed_and_checked(tmp_path, suffix):
    frames = _frames()
    path = tmp_path / f"bus{suffix}"
    _write(path, frames)
    log = read_bus_log(path)
    assert log.n_frames == len(frames)
    codec = RawCodec()
    expected_unknown = sum(1 for _, fid, _, ext in frames if ext or fid not in dbc.FRAME_IDS.values())
    assert sum(log.unknown_ids.values()) == expected_unknown
    for name, fid in dbc.FRAME_IDS.items():
        mine = [(i, t, d) for i, (t, f, d, ext) in enumerate(frames) if f == fid and not ext]
        rows = log[name]
        assert rows.row.tolist() == [i for i, _, _ in mine]
        # (ASC stores times relative to the first frame: compare from each message's first frame)
        want_t = np.array([t for _, t, _ in mine])
        assert np.allclose(rows.t_s - rows.t_s[0], want_t - want_t[0], atol=2e-6)
        length = codec[name].length
        # a message without an E2E header (the SecOC command) is valid on its length alone
        protected_e2e = fid in DATA_IDS.values()
        want_valid = [len(d) == length and (not protected_e2e or check_crc(fid, d)) for _, _, d in mine]
        assert rows.valid.tolist() == want_valid
        for (i, _, d), ok, got in zip(mine, want_valid, range(len(mine))):
            if ok:
                values = codec[name].decode_raw(d)
                assert tuple(int(rows.raw(s)[got]) for s in codec[name].signal_names) == tuple(values)


def test_physical_values_and_distance(tmp_path):
    c = RawCodec()["PLANT_Truth"]
    frames = [(k * 0.1, c.frame_id, protected(c.frame_id, c.encode(
        TrueLevel=2, TrueLogGd=-3600, Distance=int(k * 16 * 1.5)), k % 15), False) for k in range(10)]
    path = tmp_path / "truth.log"
    _write(path, frames)
    log = read_bus_log(path)
    truth = log["PLANT_Truth"]
    assert np.allclose(truth["Distance"], [k * 1.5 for k in range(10)])
    assert np.allclose(truth["TrueLogGd"], -3600 / 1024)
    t0 = 1_700_000_000
    assert np.allclose(log.distance_m(np.array([t0 + 0.05, t0 + 1.0])), [0.75, 15.0])
    with pytest.raises(KeyError, match="Distance"):
        truth.raw("Nope")


def test_an_unreadable_line_is_one_error(tmp_path):
    path = tmp_path / "bad.log"
    path.write_text("(1.000000) cdc0 110#0011\nnot a frame\n")
    with pytest.raises(LogReadError, match=r"bad.log:2"):
        read_bus_log(path)
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert read_bus_log(empty).n_frames == 0


def test_times_relative_to_the_epoch_are_exact(tmp_path):
    """A lockstep log stamped from 2026: t_rel_s is the simulated time to the microsecond."""
    from plant.scenario import DEFAULT_LOG_EPOCH_S
    from tools.logs.writers import CandumpWriter

    c = RawCodec()["PLANT_VehicleSpeed"]
    path = tmp_path / "lockstep.log"
    w = CandumpWriter(path)
    for k in range(7000):  # 14 s: the text of the simulated seconds would grow at 10 s
        w(can.Message(timestamp=DEFAULT_LOG_EPOCH_S + round(k * 0.002, 6), arbitration_id=c.frame_id,
                      data=protected(c.frame_id, c.encode(VehicleSpeed=100), k % 15), is_extended_id=False))
    w.stop()
    log = read_bus_log(path)
    rows = log["PLANT_VehicleSpeed"]
    assert log.epoch_s == DEFAULT_LOG_EPOCH_S
    assert (np.rint(rows.t_rel_s * 1e6).astype(np.int64) == np.arange(7000) * 2000).all()
    assert rows.t_rel_s[-1] == 13.998  # exactly the float of the text, not t_s - epoch's rounding
    late = read_bus_log(path, epoch_s=DEFAULT_LOG_EPOCH_S - 1.0)
    assert late["PLANT_VehicleSpeed"].t_rel_s[0] == 1.0
