"""``BusLink``: a node's bus with loss detection, reconnection and a resume grace."""

from __future__ import annotations

import logging
import time
from typing import Callable, Iterable

import can

from dbc.frame import Frame
from dbc.link.lograte import RateLimitedLog
from dbc.link.sender import FrameSender

log = logging.getLogger(__name__)


class BusLink:
    """A node's bus with loss detection and reconnection; never raises on bus faults.

    After ``dead_after`` failed sends or receives in a row (a closed connection fails every
    call: :class:`~dbc.link.bus.SocketcandRawBus` raises when the hub goes away), the link
    counts as lost: receives wait out their timeout instead of spinning, sends are dropped
    and counted, and every ``retry_s`` the link calls
    ``reopen()`` (e.g. ``lambda: dbc.link.options.open_bus(args)``) for a new bus. Events
    (``bus_lost``, ``bus_back``) are kept for the node's report.

    Every fault the link survives is counted (:attr:`recv_errors`, :attr:`faults` by kind)
    and logged, one line per kind at most every few seconds.

    Parameters
    ----------
    bus : can.BusABC
    reopen : callable, optional
        Returns a new bus or raises; without it a lost bus stays lost.
    dead_after : int
        Failed sends or receives in a row that make the bus lost.
    retry_s : float
        Time between two reopen attempts [s].
    resume_grace_s : float
        After a reconnect, hold (drop and count) sends this long, so that receive-only clients
        reconnecting at the same time (the logger) are back before traffic resumes and no
        frame that counts as sent goes unlogged [s].
    clock : callable
        Monotonic clock [s] (tests pass their own).
    on_event : callable, optional
        Called with each event dict as it happens.
    """

    def __init__(self, bus: can.BusABC, *, reopen: Callable[[], can.BusABC] | None = None,
                 dead_after: int = 3, retry_s: float = 1.0, resume_grace_s: float = 0.0,
                 clock: Callable[[], float] = time.monotonic,
                 on_event: Callable[[dict], None] | None = None) -> None:
        self.bus = bus
        self.reopen = reopen
        self.dead_after = dead_after
        self.retry_s = retry_s
        self.resume_grace_s = resume_grace_s
        self.on_event = on_event
        self._clock = clock
        self._sender = FrameSender(bus)
        self.sent: dict[int, int] = self._sender.sent
        self.recv_errors = 0
        self.dropped = 0
        #: faults survived, by kind: ``recv``, ``reopen``, ``shutdown``
        self.faults: dict[str, int] = {}
        self.events: list[dict] = []
        self.lost = False
        self.last_error: str | None = None
        self._fails = 0
        self._next_retry = 0.0
        self._hold_until = 0.0
        self._log = RateLimitedLog(log)

    @property
    def errors(self) -> int:
        """Frames that could not be sent (refused by the bus or dropped while it was lost)."""
        return self._sender.errors + self.dropped

    # -- faults and events -----------------------------------------------------------------
    def _note(self, kind: str, detail: str) -> None:
        ev = {"event": kind, "detail": detail, "t_wall": round(self._clock(), 3)}
        self.events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)

    def _survived(self, kind: str, exc: BaseException) -> str:
        """Count and log a fault of ``kind``; returns its one-line description."""
        self.faults[kind] = self.faults.get(kind, 0) + 1
        what = f"{type(exc).__name__}: {exc}"
        self._log.warning(kind, "bus %s failed on %s: %s", kind, self.bus, what)
        return what

    def _fail(self, what: str) -> None:
        self._fails += 1
        self.last_error = what
        if not self.lost and self._fails >= self.dead_after:
            self.lost = True
            self._next_retry = self._clock() + self.retry_s
            self._note("bus_lost", what)

    def _try_reopen(self) -> None:
        if self.reopen is None or self._clock() < self._next_retry:
            return
        self._next_retry = self._clock() + self.retry_s
        try:
            new = self.reopen()
        except Exception as exc:  # still down: try again later
            self.last_error = "reopen: " + self._survived("reopen", exc)
            return
        self._close(self.bus)
        self.bus = new
        errors = self._sender.errors
        self._sender = FrameSender(new)
        self._sender.sent = self.sent
        self._sender.errors = errors
        self.lost = False
        self._fails = 0
        self._hold_until = self._clock() + self.resume_grace_s
        self._note("bus_back", "reconnected")

    def _close(self, bus: can.BusABC) -> None:
        try:
            bus.shutdown()
        except Exception as exc:  # a broken bus may fail to close: it is dropped either way
            self._survived("shutdown", exc)

    # -- I/O ---------------------------------------------------------------------------------
    def recv(self, timeout_s: float) -> can.Message | None:
        """The next message, or None after ``timeout_s`` (also while the bus is lost)."""
        if self.lost:
            self._try_reopen()
            if self.lost:
                time.sleep(max(min(timeout_s, 0.05), 0.0))
                return None
        try:
            return self.bus.recv(timeout=max(timeout_s, 0.0))
        except Exception as exc:  # a bus fault must not kill the node: count it, back off
            self.recv_errors += 1
            self._fail(self._survived("recv", exc))
            time.sleep(min(max(timeout_s, 0.0), 0.01))
            return None

    def send(self, frames: Iterable[Frame]) -> bool:
        """Send frames (dropped and counted while the bus is lost or in its resume grace)."""
        frames = list(frames)
        if self.lost:
            self._try_reopen()
            if self.lost:
                self.dropped += len(frames)
                return False
        if self._hold_until and self._clock() < self._hold_until:
            self.dropped += len(frames)
            return False
        if self._sender.send(frames):
            self._fails = 0
            return True
        self._fail(self._sender.last_error or "send failed")
        return False

    def shutdown(self) -> None:
        """Close the bus (a failure to close is counted and logged, never raised)."""
        self._close(self.bus)
