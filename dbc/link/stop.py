"""The stop flag of a node's loop, set by SIGINT, SIGTERM and SIGHUP."""

from __future__ import annotations

import logging
import signal
from typing import Any

log = logging.getLogger(__name__)


class StopFlag:
    """Set by SIGINT/SIGTERM (and SIGHUP); the loops poll it and shut down cleanly.

    A test running a node in a thread stops it with :meth:`set` (signal handlers can only be
    installed from the main thread).
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        #: signals :meth:`install` could not take over (it was not called from the main thread)
        self.not_installed = 0
        self._old: dict[int, Any] = {}

    def __bool__(self) -> bool:
        return self.signum is not None

    def set(self, signum: int = signal.SIGTERM) -> None:
        """Stop as if ``signum`` had arrived."""
        self.signum = signum

    def _handler(self, signum: int, frame: Any) -> None:
        self.signum = signum

    def install(self) -> "StopFlag":
        """Take over SIGINT, SIGTERM and SIGHUP (where they exist) until :meth:`restore`."""
        for sig in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if sig is None:
                continue
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError as exc:  # not the main thread (tests): the caller stops us with set()
                self.not_installed += 1
                log.debug("no handler for %s: %s", signal.Signals(sig).name, exc)
        return self

    def restore(self) -> None:
        """Put back the handlers :meth:`install` replaced."""
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    @property
    def name(self) -> str | None:
        """``"SIGTERM"`` ... for the stats, None while not set."""
        return None if self.signum is None else signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """The shell's convention for a process ended by a signal: 128 + its number; 0 if not set."""
        return 0 if self.signum is None else 128 + self.signum
