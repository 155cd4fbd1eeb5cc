"""Process helpers of the fault tests: find what a test started, stop it, never leak it.

Children of ``cdc-sil run`` run in their own sessions, so a process-group scan of the test
would miss them; every process the run starts carries a path under the test's output
directory on its command line, so a /proc scan for that path finds them all (Linux).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

# one copy of these helpers: the process-fault tool's (re-exported for the tests)
from tools.faults.process_faults import free_port, wait_text  # noqa: F401
from tools.sil.launcher import runs_module

ROOT = Path(__file__).resolve().parents[2]


def procs_mentioning(text: str) -> list[tuple[int, str]]:
    """(pid, command line) of every live process whose command line contains ``text``."""
    out = []
    me = os.getpid()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            raw = (d / "cmdline").read_bytes()
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state == "Z":  # a zombie has exited; its parent (this test) reaps it
            continue
        cmd = raw.replace(b"\0", b" ").decode(errors="replace")
        if text in cmd:
            out.append((int(d.name), cmd))
    return out


def wait_none_left(text: str, timeout_s: float = 10.0) -> list[tuple[int, str]]:
    deadline = time.monotonic() + timeout_s
    left = procs_mentioning(text)
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = procs_mentioning(text)
    return left


def kill_mentioning(text: str) -> None:
    """Teardown: SIGKILL whatever still carries ``text`` (only this test's own processes)."""
    for pid, _cmd in procs_mentioning(text):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    e.setdefault("PYTHONUNBUFFERED", "1")
    return e


def cdc_sil(argv: list[str], **kw) -> subprocess.Popen:
    """``python -m tools.cli ARGV`` in its own session (a signal to it reaches it alone)."""
    return subprocess.Popen([sys.executable, "-P", "-m", "tools.cli", *argv], cwd=str(ROOT), env=env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, **kw)


def pid_of(out: Path, stats_name: str, module: str) -> int:
    """The pid of the run's child ``python -m MODULE`` that writes ``OUT/stats_name``."""
    hits = [pid for pid, cmd in procs_mentioning(str(Path(out) / stats_name)) if runs_module(cmd, module)]
    assert len(hits) == 1, (stats_name, hits)
    return hits[0]


def py_module(argv: list[str], log: Path) -> subprocess.Popen:
    """``python -P -m ARGV`` in its own session with stderr to ``log`` (the test stops it)."""
    return subprocess.Popen([sys.executable, "-P", "-m", *argv], cwd=str(ROOT), env=env(),
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=open(log, "w"), start_new_session=True)


def stop(p: subprocess.Popen, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
    """Signal a process started by the test, wait, SIGKILL if it does not end."""
    if p.poll() is None:
        try:
            os.killpg(p.pid, sig)
        except OSError:
            pass
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)
    return p.returncode


def wait_port(port: int, timeout_s: float = 20.0) -> bool:
    """True once something accepts TCP connections on 127.0.0.1:``port``."""
    import socket

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.05)
    return False
