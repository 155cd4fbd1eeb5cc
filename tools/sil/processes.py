"""Child processes of ``cdc-sil run``: start, wait for readiness, stop in order, never leak.

Each child runs ``sys.executable -m ...`` in its own session (so a terminal's Ctrl-C reaches
only the supervisor, which then stops the children in the right order) and, on Linux, with
``PR_SET_PDEATHSIG`` = SIGTERM (so the children stop cleanly even if the supervisor is
killed outright). Its stderr is read by a thread: every line goes to ``logs/NAME.stderr``,
lines starting with a relay prefix go to the progress callback, and marker lines (``ready``,
``finished``) set events. :meth:`Supervisor.stop_all` (also the context manager's exit and
an ``atexit`` finalizer) terminates and then kills every process group still alive.
"""

from __future__ import annotations

import atexit
import collections
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Callable, Iterable

from dbc.link.outfile import open_output, output_dir
from tools.errors import CliError

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except Exception:  # not Linux: the finalizer still covers a normal or Ctrl-C exit
        pass


def _child_setup(cpus: frozenset[int] | None):
    def setup() -> None:
        _die_with_parent()
        if cpus:
            try:
                os.sched_setaffinity(0, cpus)
            except (AttributeError, OSError):
                pass
    return setup


def idlest_cpu(sample_s: float = 0.2) -> int | None:
    """The allowed CPU with the most idle time over ``sample_s`` (Linux ``/proc/stat``), or None."""
    try:
        allowed = sorted(os.sched_getaffinity(0))
    except AttributeError:
        return None
    if len(allowed) < 2:
        return None

    def idle() -> dict[int, int]:
        out = {}
        with open("/proc/stat") as fh:
            for line in fh:
                if line.startswith("cpu") and line[3].isdigit():
                    f = line.split()
                    out[int(f[0][3:])] = int(f[4]) + int(f[5])  # idle + iowait
        return out

    try:
        a = idle()
        time.sleep(sample_s)
        b = idle()
    except (OSError, ValueError, IndexError):
        return allowed[-1]
    return max(allowed, key=lambda c: (b.get(c, 0) - a.get(c, 0), c))


class ChildFailedError(CliError):
    """A child exited (or another died) before it was ready; :attr:`returncode` is the exit
    code of the one that exited (2: it refused its input)."""

    def __init__(self, message: str, returncode: int | None) -> None:
        super().__init__(message)
        self.returncode = returncode


class Child:
    """One child process and what its stderr said."""

    def __init__(self, name: str, cmd: list[str], log_path: Path, markers: Iterable[str],
                 relay_prefix: str | None, progress: Callable[[str], None] | None,
                 cpus: frozenset[int] | None = None) -> None:
        self.name = name
        self.cmd = cmd
        self.markers = {m: threading.Event() for m in markers if m}
        self.tail: collections.deque[str] = collections.deque(maxlen=30)
        self.ready_file: Path | None = None
        self.cpu_s: float | None = None
        self.max_rss_kib: int | None = None  # peak resident memory (VmHWM) when last sampled
        self.ready_text: str | None = None
        #: the supervisor asked it to stop (an exit after that is expected, not a death)
        self.stopping = False
        #: it exited on its own while the run went on (recorded once, see Supervisor.check_children)
        self.died = False
        self._relay = relay_prefix
        self._progress = progress
        self._log = open_output(log_path, "w", errors="replace")
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True, errors="replace", bufsize=1,
                                      start_new_session=True, preexec_fn=_child_setup(cpus), env=env)
        self._reader = threading.Thread(target=self._read, name=f"stderr-{name}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for line in self.popen.stderr:
                line = line.rstrip("\n")
                self._log.write(line + "\n")
                self._log.flush()
                self.tail.append(line)
                for text, ev in self.markers.items():
                    if text in line:
                        ev.set()
                if self._relay and self._progress and line.startswith(self._relay):
                    self._progress(line)
        except (OSError, ValueError):
            pass
        finally:
            try:
                self._log.close()
            except OSError:
                pass

    @property
    def alive(self) -> bool:
        return self.popen.poll() is None

    def is_ready(self) -> bool:
        if self.ready_file is not None:
            return self.ready_file.exists() and self.ready_file.stat().st_size > 0
        return self.markers[self.ready_text].is_set() if self.ready_text else True

    def signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.popen.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def sample_cpu(self) -> None:
        """CPU seconds (user + system) the child has used so far, from ``/proc`` (Linux)."""
        try:
            with open(f"/proc/{self.popen.pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            self.cpu_s = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
            with open(f"/proc/{self.popen.pid}/status") as fh:
                hwm = [ln.split()[1] for ln in fh if ln.startswith("VmHWM:")]
            self.max_rss_kib = int(hwm[0]) if hwm else None
        except (OSError, ValueError, IndexError):
            pass

    def last_lines(self, n: int = 3) -> str:
        lines = [ln for ln in self.tail if ln.strip()]
        return " | ".join(lines[-n:]) if lines else "no output"


class Supervisor:
    """Starts and stops the run's children; a context manager that catches SIGINT/SIGTERM."""

    def __init__(self, log_dir: Path, progress: Callable[[str], None] | None = None) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir = output_dir(log_dir)  # never a link to elsewhere
        self.progress = progress
        self.children: list[Child] = []
        self.events: list[dict] = []  # children that died on their own during the run
        self._t0 = time.monotonic()
        self.signum: int | None = None
        self._old: dict[int, object] = {}
        atexit.register(self.stop_all)

    # -- context -----------------------------------------------------------------------------
    def __enter__(self) -> "Supervisor":
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            try:
                self._old[sig] = signal.signal(sig, self._on_signal)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _on_signal(self, signum: int, frame) -> None:
        if self.signum is not None and signum == signal.SIGINT:
            # a second Ctrl-C: stop waiting politely
            for c in self.children:
                c.signal_group(signal.SIGKILL)
        self.signum = signum

    @property
    def interrupted(self) -> bool:
        return self.signum is not None

    # -- children ----------------------------------------------------------------------------
    def start(self, name: str, cmd: list[str], *, ready_text: str | None = None, ready_file: Path | None = None,
              relay_prefix: str | None = None, markers: Iterable[str] = ("plant: finished",),
              cpus: Iterable[int] | None = None) -> Child:
        if self.interrupted:
            raise KeyboardInterrupt
        c = Child(name, cmd, self.log_dir / f"{name}.stderr", [ready_text or "", *markers], relay_prefix,
                  self.progress, frozenset(cpus) if cpus else None)
        c.ready_text = ready_text
        c.ready_file = ready_file
        self.children.append(c)
        return c

    def wait_ready(self, c: Child, timeout_s: float) -> None:
        """Wait until ``c`` is ready; :class:`ChildFailedError` if it exits first, another child
        dies meanwhile (a dead hub: ``c`` would wait for it in vain) or it takes too long."""
        deadline = time.monotonic() + timeout_s
        while not c.is_ready():
            if self.interrupted:
                raise KeyboardInterrupt
            for d in self.check_children():
                if d is not c:
                    raise ChildFailedError(f"{d.name} exited with code {d.popen.returncode} while {c.name} "
                                           f"was starting: {d.last_lines()}", d.popen.returncode)
            if not c.alive:
                raise ChildFailedError(f"{c.name} exited with code {c.popen.returncode} before it was ready: "
                                       f"{c.last_lines()}", c.popen.returncode)
            if time.monotonic() > deadline:
                raise ChildFailedError(f"{c.name} was not ready within {timeout_s:g} s: {c.last_lines()}", None)
            time.sleep(0.02)

    def check_children(self) -> list[Child]:
        """Children that exited on their own since the last call (each reported once).

        A child the supervisor is stopping is not a death. Every caller that waits polls
        this, so no child dies unnoticed, the hub included.
        """
        died = []
        for c in self.children:
            if not c.died and not c.stopping and not c.alive:
                c.died = True
                self._died(c)
                died.append(c)
        return died

    def wait_for(self, c: Child, *, marker: str, fatal: Iterable[Child] = ()) -> str:
        """Wait until ``c`` prints ``marker`` or exits, watching every other child meanwhile.

        Returns why it returned: ``"marker"``, ``"exited"`` (``c`` ended without it: a death,
        recorded), ``"interrupted"`` (a stop signal came; ``c`` then got SIGINT) or
        ``"died:NAME"`` when a child of ``fatal`` died (the caller ends the run; it is
        recorded like every death).
        """
        fatal_names = {f.name for f in fatal}
        ev = c.markers.get(marker)
        while True:
            if ev is not None and ev.is_set():
                return "marker"
            if self.interrupted:
                c.signal_group(signal.SIGINT)
                return "interrupted"
            for d in self.check_children():
                if d is c:
                    return "exited"
                if d.name in fatal_names:
                    return f"died:{d.name}"
            if not c.alive and not c.stopping:  # reported above; ended without the marker
                return "exited"
            time.sleep(0.02)

    def _died(self, c: Child) -> None:
        ev = {"process": c.name, "event": "exited", "returncode": c.popen.returncode,
              "wall_s": round(time.monotonic() - self._t0, 3), "last_output": c.last_lines()}
        self.events.append(ev)
        if self.progress:
            self.progress(f"run: {c.name} exited with code {c.popen.returncode} during the run: {c.last_lines()}")

    def wait_exit(self, c: Child, timeout_s: float) -> None:
        """Wait for ``c`` to end by itself (its exit is expected now: it said it is done, or it
        runs to its own end); stop it after ``timeout_s``."""
        c.stopping = True
        deadline = time.monotonic() + timeout_s
        while c.alive and time.monotonic() < deadline:
            if self.interrupted:
                c.signal_group(signal.SIGINT)
            time.sleep(0.02)
        if c.alive:
            self.stop(c, timeout_s=5.0)

    def stop(self, c: Child, timeout_s: float = 5.0) -> None:
        """SIGTERM to the child's group, then SIGKILL after ``timeout_s``."""
        if not c.died and not c.stopping and not c.alive:
            self.check_children()  # it died before we came to stop it: record that
        c.stopping = True
        if c.alive:
            c.sample_cpu()
            c.signal_group(signal.SIGTERM)
        try:
            c.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            c.signal_group(signal.SIGKILL)
            c.popen.wait(timeout=5.0)
        c.signal_group(signal.SIGKILL)  # anything the child left in its group
        c._reader.join(2.0)

    def stop_all(self) -> bool:
        """Stop every child still alive (newest first); True if a stop signal was received."""
        self.check_children()
        for c in reversed(self.children):
            if c.alive:
                self.stop(c, timeout_s=5.0)
            else:
                c.signal_group(signal.SIGKILL)
        return self.interrupted

    def report(self) -> dict[str, dict]:
        """Per child: pid, return code, CPU seconds, and whether it died on its own."""
        return {c.name: {"pid": c.popen.pid, "returncode": c.popen.returncode, "cpu_s": c.cpu_s,
                         "max_rss_kib": c.max_rss_kib, "died": c.died} for c in self.children}

    def describe(self, name: str) -> str:
        for c in self.children:
            if c.name == name:
                return f"exit code {c.popen.returncode}: {c.last_lines()}"
        return "not started"
