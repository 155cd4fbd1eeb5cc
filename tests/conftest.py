"""Options and guards for the whole suite (so they work from the repo root as well as per folder).

Every test must stop what it starts: :func:`no_leaked_buses_or_processes` (autouse) fails a
test that leaves a python-can bus open or a child process running, names what leaked, and
cleans it up so the next test starts clean.

Under pytest-xdist (``-n 2 --dist loadgroup``, opt-in, not CI's command), :func:`pytest_collection_modifyitems`
keeps the tests that share a fixture wider than a test on one worker, so that a module's
shared SIL run (or a session fixture) is made once and not once per worker.
"""

from __future__ import annotations

import os
import signal
import threading
import time
import traceback
from pathlib import Path

import can
import pytest

#: how long a child the test has already told to stop may take to exit [s] (loaded machine)
CHILD_EXIT_GRACE_S = 5.0
#: interpreter helpers that live for the whole session once some test has needed them
SESSION_HELPERS = ("multiprocessing.resource_tracker", "multiprocessing.forkserver")

_HERE = Path(__file__).resolve().parent
_ROOT = _HERE.parent
_lock = threading.Lock()
#: buses created while a test runs: (bus, where it was created); None outside a test
_buses: list[tuple[can.BusABC, str]] | None = None
_bus_init = can.BusABC.__init__


def pytest_configure(config: pytest.Config) -> None:
    _ctrl_c_as_a_terminal_gives_it()


def _ctrl_c_as_a_terminal_gives_it() -> None:
    """Undo an inherited "ignore SIGINT": a shell without job control starts a background
    command (``./.ci/run &``) with SIGINT ignored, every child inherits that through exec, and
    the tests that stop a third-party child with SIGINT as Ctrl-C would (``python -m can.logger``
    writes its file on it) then wait for a process that never sees it. Our own nodes take
    SIGINT over themselves (:class:`dbc.link.stop.StopFlag`); python-can's logger does not.
    A handled signal is reset to its default in an exec'd child, so each child starts as it
    would from a terminal."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-goldens", action="store_true", default=False,
                     help="rewrite the golden files of tests/regression from a fresh recording")


def _shared_scope_group(item: pytest.Item) -> str | None:
    """The xdist group of a test that uses a fixture of the suite's wider than a test: the
    session fixture's name, else the test's module; None for a test whose fixtures are all its
    own (pytest's own session fixtures, tmp_path_factory and the like, are per worker anyway)."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    scopes = {name: defs[-1].scope for name, defs in info.name2fixturedefs.items() if defs and defs[-1].baseid}
    session = sorted(n for n, sc in scopes.items() if sc == "session")
    if session:
        return "session fixture " + session[0]
    if any(sc in ("package", "module", "class") for sc in scopes.values()):
        return item.nodeid.split("::", 1)[0]
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("xdist_group") is None and (group := _shared_scope_group(item)):
            item.add_marker(pytest.mark.xdist_group(group))


def _created_at() -> str:
    """Where a bus is being created: the innermost frame in the project outside python-can,
    and the innermost frame of a test file when that is another one."""
    frames = [f for f in traceback.extract_stack()[:-2]
              if Path(f.filename).resolve().is_relative_to(_ROOT) and Path(f.filename).name != "conftest.py"]

    def rel(f: traceback.FrameSummary) -> str:
        return f"{Path(f.filename).resolve().relative_to(_ROOT)}:{f.lineno}"

    if not frames:
        return "outside the project"
    inner = frames[-1]
    in_tests = [f for f in frames if Path(f.filename).resolve().is_relative_to(_HERE)]
    if in_tests and in_tests[-1] is not inner:
        return f"{rel(inner)} (from {rel(in_tests[-1])})"
    return rel(inner)


def _tracking_init(self: can.BusABC, *args: object, **kwargs: object) -> None:
    _bus_init(self, *args, **kwargs)
    with _lock:
        if _buses is not None:
            _buses.append((self, _created_at()))


can.BusABC.__init__ = _tracking_init  # every python-can interface calls it from its constructor


def _children(root: int) -> dict[int, str]:
    """Live (non-zombie) descendants of ``root``: pid -> command line (Linux /proc; {} elsewhere)."""
    if not os.path.isdir("/proc"):
        return {}
    kids: dict[int, list[int]] = {}
    state: dict[int, str] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                rest = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        state[int(d)] = rest[0]
        kids.setdefault(int(rest[1]), []).append(int(d))
    out: dict[int, str] = {}
    todo = [root]
    while todo:
        for c in kids.get(todo.pop(), ()):
            todo.append(c)
            if state[c] != "Z":
                try:
                    with open(f"/proc/{c}/cmdline", "rb") as fh:
                        out[c] = fh.read().replace(b"\0", b" ").decode(errors="replace").strip()
                except OSError:
                    pass
    return out


def _leaked_children(before: set[int]) -> dict[int, str]:
    return {pid: cmd for pid, cmd in _children(os.getpid()).items()
            if pid not in before and not any(h in cmd for h in SESSION_HELPERS)}


@pytest.fixture(autouse=True)
def no_leaked_buses_or_processes():
    """Fail the test if it leaves a python-can bus open or a child process running."""
    global _buses
    before = set(_children(os.getpid()))
    with _lock:
        _buses = []
    yield
    with _lock:
        made, _buses = _buses, None
    problems = []
    open_buses = [(b, where) for b, where in made if not b._is_shutdown]
    for b, where in open_buses:
        problems.append(f"python-can bus left open: {type(b).__name__} ({b.channel_info}) created at {where}")
        try:
            b.shutdown()
        except Exception:  # noqa: BLE001 - cleanup only; the leak is what we report
            pass
    left = _leaked_children(before)
    deadline = time.monotonic() + CHILD_EXIT_GRACE_S
    while left and time.monotonic() < deadline:  # a child told to stop may still be exiting
        time.sleep(0.05)
        left = _leaked_children(before)
    for pid, cmd in sorted(left.items()):
        problems.append(f"child process left running: pid {pid}: {cmd[:200]}")
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    if problems:
        pytest.fail("the test leaked what it started:\n  " + "\n  ".join(problems), pytrace=False)
