"""The logger on a full disk: one clear line, a non-zero exit, and a log that ends on a whole line.

Two real ways a write fails, each under a sender streaming at the bus limit:

- a file-size limit (``RLIMIT_FSIZE`` in the logger's process, as ``ulimit -f`` sets it): the
  kernel writes up to the limit and then refuses with EFBIG, so the last write is cut short
  in the middle of a line;
- a full file system (a 128 KiB tmpfs, mounted for the test and unmounted after it; skipped
  where mounting is not allowed): ENOSPC.

The log must parse line by line up to its end (python-can, can-utils' log2long), hold the
sender's frames without a gap, and the logger's stats say how many frames it holds.
"""

from __future__ import annotations

import json
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import can
import pytest

from fault_procs import ROOT, env, free_port, kill_mentioning, py_module, stop, wait_port, wait_text
from test_log_completeness import Sender, _seqs, read_all
from tools.faults.inject import bus_limit_frames_per_s

LIMIT_BYTES = 96 * 1024
#: the BLF's limit: python-can's BLF writer writes whole zlib-compressed containers of up to
#: 128 KiB of objects, so filling 96 KiB took several containers of bus-limit traffic (~12 s
#: of the suite); 16 KiB is cut inside the first container written, the same failed write
BLF_LIMIT_BYTES = 16 * 1024
#: the logger stops within this of its failed write on a loaded machine [s]
EXIT_DEADLINE_S = 60


@pytest.fixture
def out(tmp_path):
    yield tmp_path
    kill_mentioning(str(tmp_path))


def _logger(out: Path, log: Path, port: int, *, fsize: int | None = None) -> subprocess.Popen:
    def limit() -> None:
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return subprocess.Popen([sys.executable, "-P", "-m", "tools.sil.logger", "--out", str(log),
                             "--stats-file", str(out / "logger.json"), "--hub", f"127.0.0.1:{port}"],
                            cwd=str(ROOT), env=env(), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=open(out / "logger.stderr", "w"), start_new_session=True, preexec_fn=limit)


def _fill(out: Path, log: Path, *, fsize: int | None = None) -> tuple[int, str]:
    port = free_port()
    hub = py_module(["tools.hub", "--port", str(port)], out / "hub.stderr")
    assert wait_port(port)
    logger = _logger(out, log, port, fsize=fsize)
    s = None
    try:
        assert wait_text(out / "logger.stderr", "logger: ready", 30)
        s = Sender(port, bus_limit_frames_per_s())
        s.start()
        try:
            rc = logger.wait(EXIT_DEADLINE_S)  # it ends by itself when the write fails
        except subprocess.TimeoutExpired:
            pytest.fail(f"the logger went on for {EXIT_DEADLINE_S} s after filling {log}")
    finally:
        if s is not None:
            s.halt.set()
            s.join(10)
        stop(logger), stop(hub)
    return rc, (out / "logger.stderr").read_text()


def _check(out: Path, log: Path, rc: int, err: str, why: str) -> None:
    assert rc != 0
    lines = [ln for ln in err.splitlines() if ln.strip() and ln != "logger: ready"]
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith("logger: error: ") and why in lines[0], lines[0]
    stats = json.loads((out / "logger.json").read_text())
    if log.suffix in (".log", ".asc"):
        assert "ends on its last whole line" in lines[0]
        assert log.read_bytes().endswith(b"\n")
    msgs = read_all(log) if log.suffix == ".log" else list(can.LogReader(str(log)))
    seqs = _seqs(msgs)
    assert seqs and seqs == list(range(len(seqs))), "a gap or reordering in the log"
    assert stats["written"] == len(msgs) and stats["error"] and why in stats["error"]


@pytest.mark.parametrize("name", ["bus.log", "bus.asc"])
def test_file_size_limit_cuts_the_log_at_a_whole_line(out: Path, name: str) -> None:
    log = out / name
    rc, err = _fill(out, log, fsize=LIMIT_BYTES)
    assert log.stat().st_size <= LIMIT_BYTES
    _check(out, log, rc, err, "file-size limit reached")


def test_file_size_limit_on_a_blf_is_one_line_and_a_cut_file(out: Path) -> None:
    from tools.logs.reader import LogReadError, read_log_frames

    log = out / "bus.blf"
    rc, err = _fill(out, log, fsize=BLF_LIMIT_BYTES)
    lines = [ln for ln in err.splitlines() if ln.strip() and ln != "logger: ready"]
    assert rc != 0 and "Traceback" not in err and len(lines) == 1 and "file-size limit" in lines[0], err
    with pytest.raises(LogReadError, match="ended early"):  # the readers say so instead of reading half
        list(read_log_frames(log))


@pytest.fixture
def small_fs(tmp_path):
    """A 128 KiB tmpfs (root and a kernel that allows it), unmounted after the test."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=128k", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        kill_mentioning(str(tmp_path))
        if subprocess.run(["umount", str(mnt)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_full_disk_cuts_the_log_at_a_whole_line(out: Path, small_fs: Path) -> None:
    log = small_fs / "bus.log"
    rc, err = _fill(out, log)
    _check(out, log, rc, err, "disk full")
    assert shutil.disk_usage(small_fs).free < 8192
