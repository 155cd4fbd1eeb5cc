"""Logs that end early, and recordings made by hand, as decode and replay read them.

Cut logs: a closed-loop lockstep recording in each format, cut in the middle (as a killed
writer or a full disk leaves it), decodes and replays to its last whole frame with exit 0 and
a warning that says the file ended early and how many frames were read; ``--strict`` makes it
an error (exit 2, one line). A BLF its writer never closed, a gzip stream without its end and
a candump line cut inside its data (which would parse as a shorter frame) count as early ends.

Hand-run recordings: the ECU's start-up frames before the plant's first frame and its
wall-clock failsafe frames after the plant's last are outside the interval the plant covered:
replay counts them and says so, compares the rest and exits 0; a difference inside the
interval still fails.
"""

from __future__ import annotations

import csv
import gzip
import io
from pathlib import Path

import can
import pytest

from plant.scenario import DEFAULT_LOG_EPOCH_S
from tools.cli import main as cli_main
from tools.logs.decode import decode_log
from tools.logs.writers import open_log_writer

import dbc
from closed_loop import lockstep_closed_loop

CYCLE_S = 0.002


def _closed_loop(duration_s: float = 3.0):
    """(cycle, frames in bus order, the ECU app) of a lockstep closed loop."""
    return lockstep_closed_loop({"seed": 2, "road": [{"level": "D", "length_m": 200.0}], "speed": {"v_kmh": 90.0},
                                 "duration_s": duration_s})


def _write(path: Path, stamped) -> Path:
    w = open_log_writer(path, start_s=DEFAULT_LOG_EPOCH_S)
    for t_s, f in stamped:
        w(can.Message(timestamp=DEFAULT_LOG_EPOCH_S + t_s, arbitration_id=f.can_id, data=f.data,
                      is_extended_id=False))
    w.stop()
    return path


@pytest.fixture(scope="module")
def loop():
    return _closed_loop()


@pytest.fixture(scope="module")
def recordings(loop, tmp_path_factory) -> dict[str, Path]:
    frames, _app, _drv = loop
    d = tmp_path_factory.mktemp("whole")
    return {s: _write(d / f"bus{s}", [(round(k * CYCLE_S, 6), f) for k, f in frames])
            for s in (".log", ".log.gz", ".asc", ".blf")}


def _cut(src: Path, dst: Path) -> Path:
    if src.name.endswith(".gz"):
        raw = gzip.decompress(src.read_bytes())
        dst.write_bytes(gzip.compress(raw)[: len(gzip.compress(raw)) // 2])
    else:
        data = src.read_bytes()
        dst.write_bytes(data[: len(data) // 2 + 7])  # mid-line for the text formats
    return dst


def _rows(csv_path: Path) -> list[list[str]]:
    return list(csv.reader(io.StringIO(csv_path.read_text())))


@pytest.mark.parametrize("suffix", [".log", ".log.gz", ".asc", ".blf"])
def test_a_cut_log_decodes_to_its_last_whole_frame_and_says_so(recordings, suffix, tmp_path, capsys) -> None:
    db = dbc.load_database()
    whole = tmp_path / "whole.csv"
    full = decode_log(recordings[suffix], whole, db)
    assert not full.ended_early
    cut = _cut(recordings[suffix], tmp_path / f"cut{suffix}")
    out = tmp_path / "cut.csv"
    assert cli_main(["decode", str(cut), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    warning = [ln for ln in err.splitlines() if "warning: the file ended early" in ln]
    assert len(warning) == 1, err
    got = _rows(out)
    n_read = int(warning[0].rsplit(": ", 1)[1].split()[0])
    assert 0 < n_read < full.frames and len(got) - 1 == n_read  # every frame read is a row here
    assert got == _rows(whole)[: len(got)]  # the whole frames before the cut, none made up
    assert cli_main(["decode", str(cut), "-o", str(out), "--strict", "--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ended early" in err[0] and f"{n_read} frames read" in err[0], err


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_a_cut_log_replays_to_its_end_with_exit_0_and_strict_fails(recordings, suffix, tmp_path, capsys) -> None:
    cut = _cut(recordings[suffix], tmp_path / f"cut{suffix}")
    dec = tmp_path / "dec.csv"
    assert cli_main(["replay", str(cut), "--out", str(dec), "--summary-json", str(tmp_path / "s.json")]) == 0
    err = capsys.readouterr().err
    assert "replay: warning: the file ended early" in err and "compare identical" in err, err
    import json

    s = json.loads((tmp_path / "s.json").read_text())
    assert s["identical"] and s["ended_early"] and s["mismatches"] == 0
    assert cli_main(["replay", str(cut), "--out", str(dec), "--strict", "--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ended early" in err[0], err


def test_cut_inside_the_data_is_not_taken_for_a_short_frame(tmp_path, capsys) -> None:
    log = tmp_path / "cut.log"
    log.write_text("(1767225600.000000) cdc0 120#05007213\n(1767225600.002000) cdc0 110#C4000000")
    stats = decode_log(log, tmp_path / "o.csv", dbc.load_database())
    assert stats.frames == 1 and not stats.bad_length
    assert stats.ended_early and "last line is cut" in stats.ended_early[0]
    # a whole last line without its newline is whole: python-can's flag ends its data
    whole = tmp_path / "whole.log"
    whole.write_text("(1767225600.000000) cdc0 120#05007213 R")
    assert not decode_log(whole, tmp_path / "w.csv", dbc.load_database()).ended_early


def test_a_blf_never_closed_is_an_early_end(loop, tmp_path) -> None:
    frames, _app, _drv = loop
    path = tmp_path / "open.blf"
    w = can.BLFWriter(str(path))
    for k, f in frames:
        w.on_message_received(can.Message(timestamp=DEFAULT_LOG_EPOCH_S + k * CYCLE_S, arbitration_id=f.can_id,
                                          data=f.data, is_extended_id=False))
    w.file.flush()  # a writer killed now: the header still announces an empty file
    copy = tmp_path / "copy.blf"
    copy.write_bytes(path.read_bytes())
    w.stop()
    stats = decode_log(copy, tmp_path / "o.csv", dbc.load_database())
    assert stats.ended_early and "never closed" in stats.ended_early[0]
    assert 0 < stats.frames < len(frames)


# ------------------------------------------------------------------------ hand-run recordings
def _hand_run(loop, tmp_path: Path, *, tamper: bool = False) -> Path:
    """The closed loop as a hand run logs it: ECU start-up frames before the plant, its
    wall-clock failsafe frames after the plant stopped."""
    from ecu.app import EcuApp
    from ecu.classifier.tables import load_transfer_tables
    from ecu.config import EcuConfig

    frames, app, driver = loop
    early = EcuApp(EcuConfig(), load_transfer_tables())
    before = [(0.0, f) for k in range(25) for f in early.step(k * 2_000_000, [])]  # no plant yet
    t_end = driver.last_t_ns
    after = [((t_end + k * 2_000_000) * 1e-9, f) for k in range(1, 400) for f in app.step(t_end + k * 2_000_000, [])]
    stamped = [(round(k * CYCLE_S, 6), f) for k, f in frames]
    if tamper:
        i = next(j for j, (_, f) in enumerate(stamped) if f.can_id == 0x100 and j > len(stamped) // 2)
        t, f = stamped[i]
        stamped[i] = (t, type(f)(f.can_id, bytes([f.data[0] ^ 1]) + f.data[1:]))
    return _write(tmp_path / "hand.log", before + stamped + after)


def test_replay_of_a_hand_run_compares_the_plants_interval(loop, tmp_path, capsys) -> None:
    import json

    assert len(loop[0]) > 1000
    log = _hand_run(loop, tmp_path)
    summary = tmp_path / "s.json"
    assert cli_main(["replay", str(log), "--out", str(tmp_path / "d.csv"), "--summary-json", str(summary)]) == 0
    err = capsys.readouterr().err
    assert "compare identical" in err and "compared the interval the plant covered" in err, err
    s = json.loads(summary.read_text())
    outside = s["ecu_frames_outside"]
    assert outside["before"] > 0 and outside["after"] > 300  # failsafe commands and status frames
    assert f"{outside['before'] + outside['after']} logged ECU frames outside it not compared" in err
    assert s["matches"] == s["ecu_frames_logged"] - outside["before"] - outside["after"] > 1000
    # a difference inside the interval is still a difference
    bad = _hand_run(loop, tmp_path / "bad" if (tmp_path / "bad").mkdir() is None else None, tamper=True)
    assert cli_main(["replay", str(bad), "--out", str(tmp_path / "d.csv"), "--force"]) == 1
    assert "MISMATCH" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_replay_shows_progress_on_long_logs(recordings, suffix, tmp_path, capsys, monkeypatch) -> None:
    import re

    from tools.logs import replay

    monkeypatch.setattr(replay, "PROGRESS_EVERY", 200)  # a long log, scaled down
    log = recordings[suffix]
    dec = tmp_path / "d.csv"
    assert cli_main(["replay", str(log), "--out", str(dec), "--progress", "always"]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if re.match(r"replay: +[0-9.]+% ", ln)]
    pct = [float(ln.split("%")[0].split()[-1]) for ln in lines]
    # a line per 10 % off a terminal (python-can's BLF reader takes a small file in one read)
    assert len(pct) >= (5 if suffix == ".log" else 1) and pct == sorted(pct) and pct[-1] == 100.0, lines
    assert lines[-1].endswith(" frames, 3.0 s simulated"), lines[-1]
    for argv in (["--progress", "never"], []):  # auto: a small log off a terminal shows none
        assert cli_main(["replay", str(log), "--out", str(dec), "--force", *argv]) == 0
        assert "% " not in capsys.readouterr().err
