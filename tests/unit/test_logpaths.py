"""One log-path check for replay and decode: missing, not a regular file, and empty logs."""

from __future__ import annotations

import os

import pytest

from tools.cli import main as cli_main
from tools.logs.paths import check_log_path, log_path_problem


def test_missing_and_not_regular_paths_are_named_apart(tmp_path) -> None:
    assert "does not exist" in log_path_problem(tmp_path / "missing.log")
    (tmp_path / "dangling.log").symlink_to(tmp_path / "gone.log")
    assert "does not exist" in log_path_problem(tmp_path / "dangling.log")
    assert "not a regular file (a directory)" in log_path_problem(tmp_path)
    assert "not a regular file (a character device)" in log_path_problem(os.devnull)
    os.mkfifo(tmp_path / "fifo.log")
    assert "not a regular file (a FIFO)" in log_path_problem(tmp_path / "fifo.log")
    empty = tmp_path / "empty.log"
    empty.write_bytes(b"")
    assert log_path_problem(empty) is None and check_log_path(empty) == empty
    with pytest.raises(KeyError, match="does not exist"):
        check_log_path(tmp_path / "missing.log", KeyError)


@pytest.mark.parametrize("command", ["replay", "decode"])
def test_cli_says_dev_null_is_not_a_regular_file(command, tmp_path, capsys) -> None:
    assert cli_main([command, os.devnull, "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a regular file" in err[0] and "no such" not in err[0]
    assert cli_main([command, str(tmp_path / "missing.log"), "--out", str(tmp_path / "o.csv")]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_an_empty_log_is_valid_input_for_decode_and_replay(suffix, tmp_path, capsys) -> None:
    log = tmp_path / f"empty{suffix}"
    log.write_bytes(b"")
    csv = tmp_path / "decoded.csv"
    assert cli_main(["decode", str(log), "--out", str(csv)]) == 0
    lines = csv.read_text().splitlines()
    assert len(lines) == 1 and lines[0].startswith("timestamp,")
    capsys.readouterr()
    dec = tmp_path / "decisions.csv"
    assert cli_main(["replay", str(log), "--out", str(dec)]) == 0
    assert "replay: 0 frames (0 ECU steps" in capsys.readouterr().err
    rows = dec.read_text().splitlines()
    assert len(rows) == 1 and rows[0].startswith("t_ns,")  # the header only


def test_decode_takes_standard_input_and_fifos_replay_does_not(tmp_path) -> None:
    os.mkfifo(tmp_path / "fifo.log")
    assert log_path_problem("-", streams=True) is None
    assert log_path_problem(tmp_path / "fifo.log", streams=True) is None
    assert "a pipe or '-'" in log_path_problem(os.devnull, streams=True)
    assert "not a regular file (a FIFO)" in log_path_problem(tmp_path / "fifo.log")
    assert "does not exist" in log_path_problem("-")
