"""Progress lines on stderr that suit both a terminal and a CI log.

A long run reports its progress about twice a wall second. On a terminal that is one line
redrawn in place (``'\\r'``, ended with a newline when the run finishes or another line is
printed); in a pipe or a log file it would be ~1200 lines for a 10-minute run, so there a
line is written only when the run has moved on by :data:`STEP_FRACTION` of its length or
:data:`INTERVAL_S` have passed since the last one (whichever comes first), plus the last.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Callable

#: without a terminal: a line each time the run has advanced by this fraction ...
STEP_FRACTION = 0.1
#: ... or when this long has passed since the last line [s]
INTERVAL_S = 10.0


class ProgressLine:
    """Writes progress updates to ``stream`` (see module doc).

    Parameters
    ----------
    stream : text stream, optional
        Default ``sys.stderr`` (looked up at each write).
    mode : str
        ``"auto"`` (redraw on a terminal, sparse lines otherwise), ``"redraw"``, ``"sparse"``
        or ``"all"`` (every update as its own line: for a supervisor that reads the lines and
        presents them itself).
    clock : callable
        Wall clock [s] (tests pass their own).
    """

    MODES = ("auto", "redraw", "sparse", "all")

    def __init__(self, stream: IO[str] | None = None, *, mode: str = "auto",
                 clock: Callable[[], float] = time.monotonic) -> None:
        if mode not in self.MODES:
            raise ValueError(f"mode must be one of {', '.join(self.MODES)}, got {mode!r}")
        self._stream = stream
        if mode == "auto":
            isatty = getattr(self.stream, "isatty", None)
            mode = "redraw" if callable(isatty) and isatty() else "sparse"
        self.mode = mode
        self._clock = clock
        self._open = False  # a redrawn line without its newline yet
        self._width = 0
        self._last_t: float | None = None
        self._last_fraction = 0.0
        self.lines_written = 0

    @property
    def stream(self) -> IO[str]:
        return self._stream if self._stream is not None else sys.stderr

    def update(self, text: str, fraction: float | None = None) -> None:
        """One progress update; ``fraction`` (0..1) of the run done, None if unknown."""
        out = self.stream
        if self.mode == "redraw":
            out.write("\r" + text.ljust(self._width))
            self._width = len(text)
            self._open = True
            out.flush()
            return
        if self.mode == "sparse":
            now = self._clock()
            due = (self._last_t is None or now - self._last_t >= INTERVAL_S
                   or (fraction is not None and (fraction >= 1.0
                                                 or fraction - self._last_fraction >= STEP_FRACTION - 1e-9)))
            if not due:
                return
            self._last_t = now
            if fraction is not None:
                self._last_fraction = fraction
        out.write(text + "\n")
        out.flush()
        self.lines_written += 1

    def end_line(self) -> None:
        """End a redrawn line with a newline (before another line, or at the end of the run)."""
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False
            self._width = 0

    def line(self, text: str) -> None:
        """An ordinary line (an event): on its own line, never overwritten by the progress."""
        self.end_line()
        self.stream.write(text + "\n")
        self.stream.flush()
