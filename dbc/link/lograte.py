"""Logging of faults that the runtime survives: one line, then at most one per interval.

A bus that stays broken fails on every cycle (500 times a second); a log line each time would
bury everything else, none at all would hide the fault. The owner counts every occurrence;
this only decides which ones get a line.
"""

from __future__ import annotations

import logging
import time
from typing import Callable

#: at most one line per key in this long [s]
INTERVAL_S = 5.0


class RateLimitedLog:
    """Warnings per key: the first at once, then at most one per ``interval_s`` with the count
    of those left out in between.

    Parameters
    ----------
    logger : logging.Logger
    interval_s : float
        Shortest time between two lines of one key [s].
    clock : callable
        Monotonic clock [s] (tests pass their own).
    """

    def __init__(self, logger: logging.Logger, interval_s: float = INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.logger = logger
        self.interval_s = interval_s
        self._clock = clock
        self._last: dict[str, float] = {}
        self._left_out: dict[str, int] = {}

    def warning(self, key: str, msg: str, *args: object) -> bool:
        """Log ``msg % args`` unless ``key`` was logged less than ``interval_s`` ago; True if logged."""
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < self.interval_s:
            self._left_out[key] = self._left_out.get(key, 0) + 1
            return False
        self._last[key] = now
        left_out = self._left_out.pop(key, 0)
        if left_out:
            msg += " (%d more since the last such line)"
            args = (*args, left_out)
        self.logger.warning(msg, *args)
        return True
