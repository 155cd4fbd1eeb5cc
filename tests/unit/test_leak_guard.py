"""The suite's leak guard (``tests/conftest.py``) fails a test that leaves a bus or a process behind.

The guard runs on a small suite in a temporary directory (a copy of the conftest beside
three tests): one that shuts its bus down and waits for its child, one that leaves a
python-can bus open, one that leaves a child process running.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

TESTS = '''
import subprocess, sys, uuid
import can


def _bus():
    return can.Bus(interface="virtual", channel=f"guard-{uuid.uuid4().hex}", ignore_config=True)


def test_clean():
    with _bus():
        pass
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()


def test_leaks_a_bus():
    _bus()


def test_leaks_a_process():
    subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)  # leaked-on-purpose"])
'''


def test_guard_names_the_leaked_bus_and_process(tmp_path: Path) -> None:
    guard = (Path(__file__).resolve().parents[1] / "conftest.py").read_text()
    fast = guard.replace("CHILD_EXIT_GRACE_S = 5.0", "CHILD_EXIT_GRACE_S = 0.5")  # the leak here never exits
    assert fast != guard
    (tmp_path / "conftest.py").write_text(fast)
    (tmp_path / "test_leaky.py").write_text(TESTS)
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
                        "-o", "filterwarnings=", str(tmp_path)],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    out = r.stdout + r.stderr
    assert r.returncode == 1, out[-3000:]
    assert "3 passed, 2 errors" in out, out[-3000:]
    assert "ERROR at teardown of test_leaks_a_bus" in out and "ERROR at teardown of test_leaks_a_process" in out
    assert "python-can bus left open: VirtualBus" in out and "test_leaky.py:" in out, out[-3000:]
    assert "child process left running: pid" in out and "leaked-on-purpose" in out, out[-3000:]
    assert "test_clean" not in out.split("short test summary")[-1]
