"""``NodeBase``: what the plant and ECU nodes share around their loops.

A node owns a :class:`~dbc.link.link.BusLink` (sends, receives, reconnects), counts what it
received per ID, keeps its peer events, and runs its loop once: the heap built so far is
frozen out of the collector's way, wall and CPU time are measured, and what stopped the
loop is recorded. Subclasses write ``_loop()`` and ``stats()``.
"""

from __future__ import annotations

import gc
import time
from typing import Callable

import can

from dbc.frame import Frame
from dbc.link.frames import frame_of
from dbc.link.link import BusLink
from dbc.link.stop import StopFlag

MODES = ("lockstep", "realtime")


class NodeBase:
    """The common part of a node (see the module doc).

    Subclasses set :attr:`name` (``"plant"``, ``"ecu"``: the ``node`` of the stats).

    Parameters
    ----------
    bus : can.BusABC
    mode : str
        ``"lockstep"`` or ``"realtime"``.
    stop : StopFlag, optional
        Polled by the loop; a new (unset) one if not given.
    reopen : callable, optional
        Returns a new bus after the link lost this one.
    on_event : callable, optional
        Called with each peer and bus event as it happens.
    resume_grace_s : float
        Hold sends this long after a reconnect (see :class:`BusLink`) [s].
    """

    name = "node"

    def __init__(self, bus: can.BusABC, *, mode: str, stop: StopFlag | None,
                 reopen: Callable[[], can.BusABC] | None, on_event: Callable[[dict], None] | None,
                 resume_grace_s: float) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be lockstep or realtime, got {mode!r}")
        self.bus = bus
        self.mode = mode
        self.stop = stop if stop is not None else StopFlag()
        self.on_event = on_event
        self.link = BusLink(bus, reopen=reopen, on_event=on_event, resume_grace_s=resume_grace_s)
        self.sender = self.link  # send() and the sent/errors counts
        self.received: dict[int, int] = {}
        self.peer_events: list[dict] = []
        self.wall_time_s = 0.0
        self.cpu_time_s = 0.0  # CPU seconds of this process during run()
        self.stopped_by: str | None = None
        self._t_start = time.perf_counter()

    def run(self) -> dict:
        """Run the loop until it ends or is stopped; returns :meth:`stats`."""
        # everything built so far (road, tables, codecs) is long-lived: keep it out of the
        # collector's scans so a full collection does not stall a cycle
        gc.collect()
        gc.freeze()
        cpu_start = time.process_time()
        self._t_start = time.perf_counter()
        try:
            self._loop()
        finally:
            self.wall_time_s = time.perf_counter() - self._t_start
            self.cpu_time_s = time.process_time() - cpu_start
            if self.stop:
                self.stopped_by = self.stop.name
        return self.stats()

    def _loop(self) -> None:
        raise NotImplementedError

    def stats(self) -> dict:
        """Everything the node measured (JSON-serialisable)."""
        raise NotImplementedError

    # -- helpers for the loops ----------------------------------------------------------------
    def _recv(self, timeout_s: float) -> can.Message | None:
        return self.link.recv(timeout_s)

    def _count(self, msg: can.Message) -> Frame:
        """The app frame of a received message, counted per ID."""
        f = frame_of(msg)
        self.received[f.can_id] = self.received.get(f.can_id, 0) + 1
        return f

    def _peer_event(self, t_ns: int, kind: str, detail: str) -> None:
        """Record (and announce) a peer event at simulated time ``t_ns``."""
        ev = {"t_s": round(t_ns * 1e-9, 6), "event": kind, "detail": detail,
              "wall_s": round(time.perf_counter() - self._t_start, 3)}
        self.peer_events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)

    def node_stats(self) -> dict:
        """The common part of :meth:`stats`: the node, its mode, run time, what stopped it,
        frames per message name, bus errors and faults, bus and peer events."""
        from dbc.link.stats import max_rss_kib, named_counts

        link = self.link
        return {"node": self.name,
                "mode": self.mode,
                "stopped_by": self.stopped_by,
                "wall_time_s": round(self.wall_time_s, 4),
                "cpu_time_s": round(self.cpu_time_s, 4),
                "max_rss_kib": max_rss_kib(),  # peak resident memory so far (bounded over a run)
                "frames_sent_bus": named_counts(link.sent),
                "frames_received_bus": named_counts(self.received),
                "send_errors": link.errors,
                "bus_errors": link.recv_errors,
                "bus_faults": dict(link.faults),
                "bus_events": link.events,
                "peer_events": self.peer_events}

