"""``cdc-sil decode -`` and pipes: candump -L text from standard input or a FIFO, decoded as it
arrives (``candump -L can0 | cdc-sil decode -``), every row the same as from the file."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tools.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[2]
#: a producer that writes the first half of a log, waits for "go" on its stdin, writes the rest
PRODUCER = r"""
import sys
lines = open(sys.argv[1], "rb").read().splitlines(keepends=True)
half = len(lines) // 2
sys.stdout.buffer.write(b"".join(lines[:half])); sys.stdout.buffer.flush()
sys.stdin.readline()
sys.stdout.buffer.write(b"".join(lines[half:])); sys.stdout.buffer.flush()
"""


def _log(tmp_path: Path, n: int = 400) -> Path:
    """candump -L text as can-utils writes it (no direction flag), project frames."""
    from dbc import FRAME_IDS, MSG_VEHICLE_SPEED

    sid = FRAME_IDS[MSG_VEHICLE_SPEED]
    lines = [f"(1767225600.{2000 * k:06d}) can0 {sid:03X}#{k % 256:02X}00{k % 256:02X}13\n" for k in range(n)]
    p = tmp_path / "can0.log"
    p.write_text("".join(lines))
    return p


def _env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def test_decode_dash_reads_a_pipe_as_it_arrives(tmp_path) -> None:
    log = _log(tmp_path)
    want = tmp_path / "want.csv"
    assert cli_main(["decode", str(log), "-o", str(want), "-q"]) == 0
    want_lines = want.read_bytes().splitlines(keepends=True)
    producer = subprocess.Popen([sys.executable, "-c", PRODUCER, str(log)], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE)
    decoder = subprocess.Popen([sys.executable, "-m", "tools.cli", "decode", "-", "-q"], stdin=producer.stdout,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=str(ROOT), env=_env())
    producer.stdout.close()  # the decoder holds the read end
    try:
        # the first half's rows come out while the producer still holds the pipe open
        got = []
        half = 1 + 200  # header and the first 200 rows
        reader = threading.Thread(target=lambda: got.extend(decoder.stdout.readline() for _ in range(half)))
        reader.start()
        reader.join(60)
        assert not reader.is_alive(), f"only {len(got)} CSV lines before the pipe was closed"
        assert producer.poll() is None  # still waiting for "go": the rows came from a live pipe
        producer.stdin.write(b"go\n")
        producer.stdin.close()
        rest, err = decoder.communicate(timeout=60)
    finally:
        for p in (producer, decoder):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert decoder.returncode == 0, err
    assert got + rest.splitlines(keepends=True) == want_lines


def test_decode_reads_a_fifo_and_gzip_from_stdin(tmp_path) -> None:
    import gzip

    log = _log(tmp_path)
    want = tmp_path / "want.csv"
    assert cli_main(["decode", str(log), "-o", str(want), "-q"]) == 0
    fifo = tmp_path / "live.log"
    os.mkfifo(fifo)
    feeder = threading.Thread(target=lambda: fifo.write_bytes(log.read_bytes()))
    feeder.start()
    out = tmp_path / "fifo.csv"
    try:
        assert cli_main(["decode", str(fifo), "-o", str(out), "-q"]) == 0
    finally:
        feeder.join(30)
    assert out.read_bytes() == want.read_bytes()
    r = subprocess.run([sys.executable, "-m", "tools.cli", "decode", "-"], input=gzip.compress(log.read_bytes()),
                       capture_output=True, cwd=str(ROOT), env=_env(), timeout=60)
    assert r.returncode == 0 and r.stdout == want.read_bytes(), r.stderr
    assert b"-> stdout" in r.stderr


def test_decode_dash_with_a_bad_line_names_standard_input(tmp_path) -> None:
    r = subprocess.run([sys.executable, "-m", "tools.cli", "decode", "-", "--strict"],
                       input=b"(1.000000) can0 120#00\nnot a frame\n", capture_output=True, cwd=str(ROOT),
                       env=_env(), timeout=60)
    assert r.returncode == 2
    err = r.stderr.decode().strip().splitlines()
    assert len(err) == 1 and "<stdin>:2" in err[0], err


@pytest.mark.parametrize("command", ["replay"])
def test_replay_still_wants_a_file(command, capsys) -> None:
    assert cli_main([command, "-"]) == 2
    assert "does not exist" in capsys.readouterr().err
