"""What the plant and ECU nodes share: frame conversion, sending, signals, timing statistics.

Only node code imports this (it touches python-can and the process); the apps see
:class:`dbc.frame.Frame` only.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from typing import IO, TYPE_CHECKING, Any, Iterable

from dbc.frame import Frame

if TYPE_CHECKING:
    import can


#: byte -> its hex spelling in python-can's socketcand wire format (``f"{b:x}"``)
_HEX = tuple(f"{b:x}" for b in range(256))


def frame_of(msg: "can.Message") -> Frame:
    """The app-layer frame of a received python-can message."""
    return Frame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id, msg.is_error_frame)


class FrameSender:
    """Sends app frames on a python-can bus, counting them per ID; bus faults never raise.

    One ``can.Message`` per arbitration ID is built once and refilled for every send
    (``check=False``: the app's frames are valid by construction), which saves the
    constructor's checks on the 2 ms path; interfaces that keep a reference to a sent
    message (none of python-can's synchronous ones do) would need ``reuse=False``.
    """

    def __init__(self, bus: "can.BusABC", *, reuse: bool = True, batch: bool = True) -> None:
        import can

        self._can = can
        self.bus = bus
        self.reuse = reuse
        self._msgs: dict[int, "can.Message"] = {}
        self.sent: dict[int, int] = {}
        self.errors = 0
        self.last_error: str | None = None
        # python-can's socketcand client writes each frame with its own sendall(); its
        # _tcp_send() takes any command text, so the frames of one cycle go out in one TCP
        # write in exactly the client's wire format: one syscall, one read in the hub, one
        # wake-up of each receiver instead of one per frame.
        tcp_send = getattr(bus, "_tcp_send", None)
        self._batch = tcp_send if (batch and callable(tcp_send) and
                                   type(bus).__name__ == "SocketCanDaemonBus") else None

    def _message(self, f: Frame) -> "can.Message":
        if not self.reuse:
            return self._can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=f.is_extended_id)
        m = self._msgs.get(f.can_id)
        if m is None:
            m = self._can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=f.is_extended_id)
            self._msgs[f.can_id] = m
        else:
            m.data = bytearray(f.data)
            m.dlc = len(f.data)
        return m

    def send(self, frames: Iterable[Frame]) -> bool:
        """Send frames in order; False (and counted) if the bus refused one."""
        if self._batch is not None:
            return self._send_batch(frames)
        ok = True
        for f in frames:
            try:
                self.bus.send(self._message(f))
            except (self._can.CanError, OSError, ValueError) as exc:
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                ok = False
                continue
            self.sent[f.can_id] = self.sent.get(f.can_id, 0) + 1
        return ok


    def _send_batch(self, frames: Iterable[Frame]) -> bool:
        frames = list(frames)
        if not frames:
            return True
        parts = []
        for f in frames:
            cid = f"{f.can_id & 0x1FFFFFFF:08X}" if f.is_extended_id else f"{f.can_id & 0x7FF:03X}"
            parts.append(f"< send {cid} {len(f.data):X} {' '.join(map(_HEX.__getitem__, f.data))} >")
        try:
            self._batch("".join(parts))
        except (self._can.CanError, OSError, ValueError) as exc:
            self.errors += len(frames)
            self.last_error = f"{type(exc).__name__}: {exc}"
            return False
        for f in frames:
            self.sent[f.can_id] = self.sent.get(f.can_id, 0) + 1
        return True


class StopFlag:
    """Set by SIGINT/SIGTERM (and SIGHUP); the loops poll it and shut down cleanly."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def __bool__(self) -> bool:
        return self.signum is not None

    def _handler(self, signum: int, frame: Any) -> None:
        self.signum = signum

    def install(self) -> "StopFlag":
        for sig in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if sig is None:
                continue
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread (tests): the caller stops us another way
                pass
        return self

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    @property
    def name(self) -> str | None:
        return None if self.signum is None else signal.Signals(self.signum).name


class Timings:
    """Durations of one kind (per cycle), kept as floats in microseconds."""

    def __init__(self) -> None:
        self.values: list[float] = []

    def add_s(self, seconds: float) -> None:
        self.values.append(seconds * 1e6)

    def summary(self) -> dict[str, float]:
        """count, mean, p50, p99, max [us]."""
        v = sorted(self.values)
        n = len(v)
        if not n:
            return {"count": 0}

        def pct(p: float) -> float:
            return v[min(n - 1, max(0, int(math.ceil(p / 100.0 * n)) - 1))]

        return {"count": n, "mean_us": round(math.fsum(v) / n, 1), "p50_us": round(pct(50), 1),
                "p99_us": round(pct(99), 1), "max_us": round(v[-1], 1)}


def id_names() -> dict[int, str]:
    """Arbitration ID -> message name of the matrix."""
    from dbc import FRAME_IDS

    return {fid: name for name, fid in FRAME_IDS.items()}


def named_counts(counts: dict[int, int]) -> dict[str, int]:
    """``{id: n}`` -> ``{message name (or hex id): n}``."""
    names = id_names()
    return {names.get(i, f"0x{i:03X}"): n for i, n in sorted(counts.items())}


def emit_stats(stats: dict, path: str | None, stream: IO[str] | None = None) -> None:
    """Write the final stats as JSON to ``path`` (atomically) or one line on stdout."""
    text = json.dumps(stats, sort_keys=True)
    if path:
        import os

        tmp = f"{path}.tmp{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
        os.replace(tmp, path)
    else:
        out = stream or sys.stdout
        out.write(text + "\n")
        out.flush()


def monotonic_s() -> float:
    return time.perf_counter()


def set_realtime_priority(priority: int, pid: int = 0) -> str:
    """Ask for SCHED_FIFO at ``priority`` (1..99) for process ``pid`` (0: this one); returns what happened.

    HIL rigs run their cyclic tasks this way: a sleeping FIFO task preempts ordinary work the
    moment its timer fires, which is what bounds the cycle jitter on a busy machine. Without
    the privilege (CAP_SYS_NICE / rtprio limit) the node keeps the normal scheduler.
    """
    import os

    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO not available on this platform: normal scheduling"
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, ValueError) as exc:
        return f"SCHED_FIFO {priority} refused ({exc}): normal scheduling"
    return f"SCHED_FIFO priority {priority}"


class BusLink:
    """A node's bus with loss detection and reconnection; never raises on bus faults.

    python-can's socketcand client does not report a closed connection on receive (the
    socket reads empty forever), but a send then fails. After ``dead_after`` failed sends (or
    receive errors) in a row, or when a socketcand connection found silent for
    ``silence_check_s`` turns out closed (:meth:`_check_alive`), the link counts as lost: receives wait out their timeout instead
    of spinning, sends are dropped and counted, and every ``retry_s`` the link calls
    ``reopen()`` (e.g. ``lambda: tools.busopts.open_bus(args)``) for a new bus. Events
    (``bus_lost``, ``bus_back``) are kept for the node's report.

    Parameters
    ----------
    bus : can.BusABC
    reopen : callable, optional
        Returns a new bus or raises; without it a lost bus stays lost.
    resume_grace_s : float
        After a reconnect, hold (drop and count) sends this long, so that receive-only clients
        reconnecting at the same time (the logger) are back before traffic resumes and no
        frame that counts as sent goes unlogged.
    """

    def __init__(self, bus, *, reopen=None, dead_after: int = 3, retry_s: float = 1.0,
                 silence_check_s: float = 0.5, resume_grace_s: float = 0.0, clock=time.monotonic,
                 on_event=None) -> None:
        self.bus = bus
        self.reopen = reopen
        self.dead_after = dead_after
        self.retry_s = retry_s
        self._clock = clock
        self._sender = FrameSender(bus)
        self.sent: dict[int, int] = self._sender.sent
        self.recv_errors = 0
        self.dropped = 0
        self.events: list[dict] = []
        self.lost = False
        self._fails = 0
        self._next_retry = 0.0
        self.last_error: str | None = None
        self.silence_check_s = silence_check_s
        self.on_event = on_event  # called with each event dict as it happens
        self.resume_grace_s = resume_grace_s
        self._hold_until = 0.0
        self._last_rx = self._last_check = clock()

    def _note(self, kind: str, detail: str) -> None:
        ev = {"event": kind, "detail": detail, "t_wall": round(self._clock(), 3)}
        self.events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)

    @property
    def errors(self) -> int:
        """Frames that could not be sent (refused by the bus or dropped while it was lost)."""
        return self._sender.errors + self.dropped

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
            self.last_error = f"reopen: {type(exc).__name__}: {exc}"
            return
        try:
            self.bus.shutdown()
        except Exception:
            pass
        self.bus = new
        errors = self._sender.errors
        self._sender = FrameSender(new)
        self._sender.sent = self.sent
        self._sender.errors = errors
        self.lost = False
        self._fails = 0
        self._hold_until = self._clock() + self.resume_grace_s
        self._note("bus_back", "reconnected")

    def recv(self, timeout_s: float):
        if self.lost:
            self._try_reopen()
            if self.lost:
                time.sleep(max(min(timeout_s, 0.05), 0.0))
                return None
        try:
            msg = self.bus.recv(timeout=max(timeout_s, 0.0))
        except Exception as exc:  # a bus fault must not kill the node: count it, back off
            self.recv_errors += 1
            self._fail(f"{type(exc).__name__}: {exc}")
            time.sleep(min(max(timeout_s, 0.0), 0.01))
            return None
        now = self._clock()
        if msg is not None:
            self._last_rx = now
        elif now - self._last_rx >= self.silence_check_s and now - self._last_check >= self.silence_check_s:
            self._last_check = now
            self._check_alive()
        return msg

    def _check_alive(self) -> None:
        """After a silence, ask a socketcand connection whether the server closed it.

        A receive-only client (the logger) never sends, so a failed send cannot tell it the
        hub is gone; python-can keeps the socket private (``_SocketCanDaemonBus__socket``), a
        non-consuming peek reads EOF as b"".
        """
        sock = getattr(self.bus, "_SocketCanDaemonBus__socket", None)
        if sock is None:
            return
        import socket as _socket

        try:
            data = sock.recv(1, _socket.MSG_PEEK | _socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return  # open and quiet
        except OSError as exc:
            data = b""
            self.last_error = f"{type(exc).__name__}: {exc}"
        if data == b"" and not self.lost:
            self.lost = True
            self._next_retry = self._clock()
            self._note("bus_lost", "connection closed by the server")

    def send(self, frames) -> bool:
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
        try:
            self.bus.shutdown()
        except Exception:
            pass


def announcer(node: str, stream: IO[str] | None = None):
    """A callback that prints one line per peer/bus event as it happens (``NODE: EVENT detail``),
    for supervisors and people watching stderr."""

    def announce(ev: dict) -> None:
        out = stream or sys.stderr
        where = f" at t={ev['t_s']:.3f} s" if "t_s" in ev else ""
        out.write(f"{node}: {ev['event']}{where}: {ev.get('detail', '')}\n")
        out.flush()

    return announce
