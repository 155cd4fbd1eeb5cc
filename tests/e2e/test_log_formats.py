"""``cdc-sil run --log FILE``: each format read back by the tools of its world.

One short lockstep run per format (the same seed and scenario): the candump log's by
``cdc-sil run`` with its processes (the logger process writes it), the other formats' by the
in-process run in this test's process (the same LogRecorder and writers, and a bus.log
byte-identical to the processes' run: tests/e2e/test_inprocess.py), so each format's frames
are compared with a log the processes wrote. python-can's LogReader and
cantools decode every frame of each, and every format holds the same frames in the same order
as the candump log with the same timestamps; can-utils (log2long, log2asc) and Wireshark's
tshark read every line of the candump log; asammdf opens the MF4 with the run's epoch as its
start and times from 0. A tool that is not installed skips its check, not the test.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest

import dbc
from plant.scenario import DEFAULT_LOG_EPOCH_S

pytestmark = pytest.mark.slow
DURATION_S = 2.0


def _run(out: Path, log: Path) -> None:
    """The processes' run (hub, logger, ECU, plant) writing ``log``."""
    r = subprocess.run([sys.executable, "-P", "-m", "tools", "run", "--out", str(out), "--log", str(log),
                        "--duration-s", repr(DURATION_S), "--no-passive", "--no-plots", "--quiet"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:] + r.stdout[-2000:]
    assert str(log) in r.stdout  # the report names the file written


def _run_in_process(out: Path, log: Path) -> None:
    """The same run in this process (no interpreter start-up, no hub) writing ``log``."""
    from tools.sil.inprocess import run_in_process

    r = run_in_process(None, out=out, duration_s=DURATION_S, log=str(log), passive=False, plots=False)
    assert r.exit_code == 0, r.report[-2000:]
    assert str(log) in r.report  # the report names the file written


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    have_mf4 = True
    try:
        import asammdf  # noqa: F401
    except ImportError:
        have_mf4 = False
    logs = {}
    for suffix in (".log", ".log.gz", ".asc", ".blf") + ((".mf4",) if have_mf4 else ()):
        out = tmp_path_factory.mktemp("run" + suffix.replace(".", "_"))
        log = out / f"bus{suffix}"
        (_run if suffix == ".log" else _run_in_process)(out, log)
        logs[suffix] = log
    return logs


def _frames(log: Path, **kw) -> list[tuple[int, int, bytes, int]]:
    """(microseconds since the epoch, ID, data, DLC) of every frame, by python-can."""
    return [(round((m.timestamp - DEFAULT_LOG_EPOCH_S) * 1e6), m.arbitration_id, bytes(m.data), m.dlc)
            for m in can.LogReader(str(log), **kw)]


@pytest.mark.parametrize("suffix", [".log.gz", ".asc", ".blf", ".mf4"])
def test_every_format_holds_the_candump_logs_frames(runs, suffix) -> None:
    if suffix not in runs:
        pytest.skip("asammdf is not installed (pip install 'cdc-sil[mf4]')")
    want = _frames(runs[".log"])
    # ASC: absolute times from its "Begin Triggerblock" date (python-can's default is relative)
    got = _frames(runs[suffix], **({"relative_timestamp": False} if suffix == ".asc" else {}))
    assert len(want) > 2 * DURATION_S / 0.002
    assert [g[1:] for g in got] == [w[1:] for w in want]
    # the same stamps (float stamps near 1.7e9 s round to within a microsecond)
    assert max(abs(g[0] - w[0]) for g, w in zip(got, want)) <= 1
    logger = json.loads((runs[suffix].parent / "logger.json").read_text())
    assert logger["written"] == logger["frames_total"] == len(got)


@pytest.mark.parametrize("suffix", [".log", ".log.gz", ".asc", ".blf", ".mf4"])
def test_cantools_decodes_every_frame(runs, suffix) -> None:
    if suffix not in runs:
        pytest.skip("asammdf is not installed (pip install 'cdc-sil[mf4]')")
    db = dbc.load_database()
    n = 0
    for m in can.LogReader(str(runs[suffix])):
        db.decode_message(m.arbitration_id, bytes(m.data))
        n += 1
    assert n > 2 * DURATION_S / 0.002


def test_cantools_cli_log2long_log2asc_and_tshark_read_the_candump_log(runs) -> None:
    log = runs[".log"]
    n = sum(1 for _ in log.open())
    cantools = shutil.which("cantools") or str(Path(sys.executable).with_name("cantools"))
    r = subprocess.run([cantools, "decode", dbc.default_dbc_path()], stdin=log.open(), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.count(" ::") == n and "Unknown frame" not in r.stdout
    missing = []
    if shutil.which("log2long"):
        r = subprocess.run(["log2long"], stdin=log.open(), capture_output=True, timeout=60)
        assert r.returncode == 0 and len(r.stdout.splitlines()) == n
        r = subprocess.run(["log2asc", "-I", str(log), "cdc0"], capture_output=True, text=True, timeout=60)
        lines = r.stdout.splitlines()
        assert [ln for ln in lines if ln.startswith("date ")] == ["date Thu Jan  1 00:00:00 2026"]
        assert sum(1 for ln in lines if " Rx " in ln) == n
    else:
        missing.append("can-utils")
    if shutil.which("tshark"):
        r = subprocess.run(["tshark", "-r", str(log), "-T", "fields", "-e", "frame.time_epoch"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        times = [float(x) for x in r.stdout.split()]
        assert len(times) == n and times[0] == DEFAULT_LOG_EPOCH_S
        assert times[-1] - times[0] == pytest.approx(DURATION_S, abs=0.01)
    else:
        missing.append("tshark")
    if missing:
        pytest.skip(f"not installed: {', '.join(missing)} (the rest was checked)")


def test_asammdf_opens_the_mf4_at_the_epoch(runs) -> None:
    if ".mf4" not in runs:
        pytest.skip("asammdf is not installed (pip install 'cdc-sil[mf4]')")
    import asammdf

    mdf = asammdf.MDF(str(runs[".mf4"]))
    try:
        assert mdf.header.start_time.timestamp() == DEFAULT_LOG_EPOCH_S
        t = mdf.get("CAN_DataFrame.ID").timestamps
        assert t[0] >= 0.0 and t[-1] == pytest.approx(DURATION_S, abs=0.01)
    finally:
        mdf.close()


def test_an_unknown_log_suffix_is_refused_before_anything_starts(tmp_path) -> None:
    r = subprocess.run([sys.executable, "-P", "-m", "tools", "run", "--out", str(tmp_path / "o"),
                        "--log", str(tmp_path / "x.trc")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "--log" in err[0] and ".blf" in err[0], err
    assert not (tmp_path / "o").exists()
