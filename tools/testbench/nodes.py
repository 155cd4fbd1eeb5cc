"""Node faults of a test run: the ECU process paused (SIGSTOP) and resumed (SIGCONT), or killed (SIGKILL).

Only in realtime runs (:mod:`tools.testbench.faults` refuses them in lockstep, where the plant
would wait for the stopped ECU): the plant's clock is the wall clock there, so a pause or a
kill at ``start_s`` is sent that long after the plant says it is ready. A killed ECU stays
dead: the run reports the process death (exit code 3) and the plant drives on to the end. The ECU is found by its
command line, which names the run folder's ``ecu.json`` (unique to the run).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path


class NodePauser:
    """A thread that pauses or kills the run's ECU for each node fault; a context manager.

    ``events`` records what was done (``{"fault", "stop_wall_s", "cont_wall_s"}``, seconds
    after the plant's ready line), ``errors`` what went wrong.
    """

    def __init__(self, out: Path, faults) -> None:
        self.out = Path(out)
        self.faults = sorted((f for f in faults if f.carrier == "node"), key=lambda f: f.start_s)
        self.events: list[dict] = []
        self.errors: list[str] = []
        self._over = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "NodePauser":
        if self.faults:
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._over.set()
        if self._thread.is_alive():
            self._thread.join(10)

    def _ecu_pid(self) -> int:
        from tools.faults.process_faults import procs_mentioning
        from tools.sil.launcher import runs_module

        pids = [pid for pid, cmd in procs_mentioning(str(self.out / "ecu.json")) if runs_module(cmd, "ecu")]
        if not pids:
            raise RuntimeError("the run's ECU process was not found")
        return pids[0]

    def _run(self) -> None:
        from tools.faults.process_faults import wait_text

        try:
            t0 = wait_text(self.out / "logs" / "plant.stderr", "plant: ready", timeout_s=120.0)
            if t0 is None:
                raise RuntimeError("the plant never said it was ready")
            pid = self._ecu_pid()
            for f in self.faults:
                if self._over.wait(max(0.0, t0 + f.start_s - time.monotonic())):
                    return
                if f.kind == "kill":
                    os.kill(pid, signal.SIGKILL)
                    self.events.append({"fault": f.label, "kill_wall_s": round(time.monotonic() - t0, 4)})
                    return
                os.kill(pid, signal.SIGSTOP)
                stopped = time.monotonic()
                try:
                    self._over.wait(max(0.0, t0 + f.end_s - time.monotonic()))
                finally:
                    os.kill(pid, signal.SIGCONT)
                self.events.append({"fault": f.label, "stop_wall_s": round(stopped - t0, 4),
                                    "cont_wall_s": round(time.monotonic() - t0, 4)})
        except (OSError, RuntimeError) as exc:
            self.errors.append(f"{type(exc).__name__}: {exc}")
        finally:
            self._over.wait()  # a thread that started nothing still lives to the run's end (see process_faults)
