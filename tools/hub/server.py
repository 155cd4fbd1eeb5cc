"""The SIL hub: a socketcand raw-mode server that fans CAN frames out between TCP clients.

One thread, one ``selectors`` loop, non-blocking sockets with ``TCP_NODELAY``. Each loop
iteration

1. accepts new clients (greets them with ``< hi >`` and reads at once what they already sent:
   a client that presents the hub's token before the greeting gets a reserved slot),
2. reads once from every readable client, at most ``read_budget_bytes`` each, in the order
   the selector reports them: a client that floods gets the same share per iteration as one
   that sends a frame, the rest of its data waits in its own socket (TCP then slows it down),
3. parses the complete ``< ... >`` commands (a half command stays buffered until the rest
   arrives), stamps the frames of one read with one hub-side timestamp and appends them as a
   single pre-encoded block to the output of every other raw-mode client on the channel,
4. writes to every client with pending output, at most :data:`FLUSH_BYTES` per ``send``,
5. ends the handshakes that took too long and resumes the throttled clients that are due.

Nothing blocks on a client and every queue is bounded (:class:`HubLimits`):

- **connections**: at most ``max_pending`` connections in their handshake (a newer one pushes
  the oldest out, which is told to try again), each for at most ``handshake_timeout_s``; at
  most ``max_clients`` in raw mode; ``reserved_clients`` more for clients that presented the
  hub's token (``< auth TOKEN >`` before the greeting: ``cdc-sil run`` gives its hub and its
  own children a per-run token file), so no number of silent or idle connections locks the
  run's own nodes out;
- **output**: a client's queued output, command replies included, above ``max_out_bytes``
  drops it ("slow_reader"); commands other than ``send`` beyond ``max_commands_per_s`` count
  as bad ("command_rate"), so ``< echo >`` sent in a loop and never read costs a few replies;
- **garbage**: every bad element (unparseable, unknown, malformed ``send``, a stray ``>``, an
  element over :data:`~tools.hub.protocol.MAX_COMMAND_BYTES`) gets ``< error ... >`` and
  counts; at ``max_bad_commands`` the client is dropped ("garbage"). A stream of garbage
  costs one ``split`` of one read and at most ``max_bad_commands`` parsed pieces;
- **floods**: each client has a token bucket of ``client_frames_per_s`` elements per second
  (``client_burst_frames`` deep); a client that empties it is *over its share*. While
  another client is sending on its channel (the bus is shared), such a client is not read
  until its bucket has refilled (throttled: TCP holds its data, nothing is lost, the others
  keep their share); after ``flood_drop_s`` of that it is dropped ("flood"). A channel where
  clients with the token are (a SIL run's nodes) counts as shared for every client without
  it, from the moment the first node joins. A client alone on a channel without token
  clients is not throttled (a benchmark or a replay into a logger gets what the receivers
  take), but a receiver that falls ``flood_backlog_bytes`` behind holds back every
  sender over its share that fills its queue, until it has caught up by half (back-pressure:
  the flood goes at the pace of its slowest reader, no receiver is dropped for it). A sender
  within its share (every node of a SIL run) is never held back, so a receiver that does not
  read cannot stall the bus: it is dropped at ``max_out_bytes``, or after
  :data:`HOLD_MAX_S` of holding senders back without catching up ("slow_reader").

Frames keep their order: per sender, and across senders every receiver sees the hub's one
total order. Frames a client sent before it closed or was dropped are fanned out.

Use in-process (a background thread)::

    with Hub("127.0.0.1", 0) as hub:
        bus = can.Bus(interface="socketcand", host=hub.host, port=hub.port, channel="cdc0")

or as a process: ``cdc-sil bus`` / ``python -m tools.hub`` (``serve_forever`` in the main
thread, ``stop()`` from a signal handler).
"""

from __future__ import annotations

import errno
import hmac
import ipaddress
import logging
import selectors
import socket
import threading
import time
from dataclasses import dataclass
from typing import Final

from tools.hub import protocol
from tools.hub.errors import HubConfigError, HubError, NonLoopbackRefusedError
from tools.hub.stats import HubStats

log = logging.getLogger("tools.hub")

DEFAULT_HOST: Final = "127.0.0.1"
#: socketcand's customary port
DEFAULT_PORT: Final = 29536
#: most bytes joined for one ``send`` to a client (a slow reader's whole queue is not copied
#: on every write; the socket takes less than this at once anyway)
FLUSH_BYTES: Final = 256 << 10
#: a sender over its share this recently still counts as over it (for back-pressure, and a
#: throttle this long after the last one starts a new flood streak) [s]
OVER_SHARE_MEMORY_S: Final = 1.0
#: a receiver that holds senders back this long without catching up is dropped [s]
HOLD_MAX_S: Final = 5.0
#: accepting pauses this long when the process runs out of descriptors [s]
ACCEPT_PAUSE_S: Final = 0.1

_GREETED, _OPEN, _RAW = 0, 1, 2
_LISTENER: Final = object()
_WAKE: Final = object()
_QUICKACK: Final = getattr(socket, "TCP_QUICKACK", None)
_MODES: Final = (b"bcmmode", b"isotpmode", b"controlmode")
_R, _W = selectors.EVENT_READ, selectors.EVENT_WRITE
_NEVER: Final = float("-inf")


@dataclass(frozen=True, kw_only=True)
class HubLimits:
    """Bounds that keep one misbehaving client from harming the others.

    Parameters
    ----------
    max_clients
        Raw-mode clients served at once (besides the reserved ones); a client that opens a
        channel beyond it is told ``< error hub full >`` and closed.
    max_pending
        Connections in their handshake (connected, not yet in raw mode, without the token);
        one more pushes the oldest out (``< error ... try again >``).
    reserved_clients
        Raw-mode slots beyond ``max_clients`` for clients that presented the hub's token.
    handshake_timeout_s
        A connection not in raw mode this long after it connected is closed.
    max_out_bytes
        Output queued in the hub for one client (frames and replies) beyond what its socket
        took; above it the client is dropped as a slow reader. 4 MiB is about 100 000 frames.
    max_bad_commands
        Bad elements (garbage, unknown, malformed, stray ``>``, oversized, over the command
        rate) a client may send before it is dropped.
    max_commands_per_s
        Commands other than ``send`` (``echo``, ``open`` ...) per client and second (as deep
        a bucket, at least 8); beyond it each counts as a bad command.
    client_frames_per_s
        A client's share of a shared bus in elements (frames and commands) per second, or 0
        for no limit. 20 000 is four times what a 500 kbit/s CAN bus carries: a lockstep run
        (faster than real time) stays far below it, a flood does not.
    client_burst_frames
        Depth of that bucket: elements a client may send at once before the rate applies.
    share_window_s
        The bus counts as shared for a client while another client of its channel sent a
        frame within this time.
    flood_drop_s
        A client throttled on a shared bus for this long without a break of
        ``OVER_SHARE_MEMORY_S`` is dropped as a flooder; 0: never.
    flood_backlog_bytes
        A receiver this far behind holds back the senders over their share that fill its
        queue (see the module doc); at most ``max_out_bytes``.
    read_budget_bytes
        Bytes read from one client per loop iteration (the flood-fairness share).
    rawmode_grace_s
        Frames for a client that has just entered raw mode are held this long (or until it
        sends its first command) after ``< ok >``: python-can's client reads the ``< ok >``
        with one ``recv(256)`` and fails if a frame arrives in the same read.
    quickack
        Set ``TCP_QUICKACK`` after every read (as socketcand does), so a sender that has not
        disabled Nagle is not held up by the hub's delayed ACKs. Not for a client that
        presented the token: that is ``dbc.link.bus``'s client, which always disables Nagle
        (one system call less per read: 7 of the hub's 82 us of CPU per lockstep cycle).
    sndbuf_bytes
        ``SO_SNDBUF`` of each client socket, or None for the kernel's autotuning (up to a few
        MiB on loopback). The kernel buffer comes on top of ``max_out_bytes`` before a client
        that does not read is noticed; set it to bound that too.
    """

    max_clients: int = 64
    max_pending: int = 16
    reserved_clients: int = 8
    handshake_timeout_s: float = 5.0
    max_out_bytes: int = 4 << 20
    max_bad_commands: int = 10
    max_commands_per_s: float = 100.0
    client_frames_per_s: float = 20_000.0
    client_burst_frames: int = 4000
    share_window_s: float = 0.05
    flood_drop_s: float = 5.0
    flood_backlog_bytes: int = 256 << 10
    read_budget_bytes: int = 32768
    rawmode_grace_s: float = 0.05
    quickack: bool = True
    sndbuf_bytes: int | None = None

    def __post_init__(self) -> None:
        b = self.sndbuf_bytes
        if b is not None and (not isinstance(b, int) or isinstance(b, bool) or b < 1024):
            raise HubConfigError(f"sndbuf_bytes must be None or an integer >= 1024, got {b!r}")
        for name in ("max_clients", "max_pending", "max_out_bytes", "max_bad_commands",
                     "read_budget_bytes", "client_burst_frames", "flood_backlog_bytes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise HubConfigError(f"{name} must be an integer >= 1, got {value!r}")
        r = self.reserved_clients
        if not isinstance(r, int) or isinstance(r, bool) or r < 0:
            raise HubConfigError(f"reserved_clients must be an integer >= 0, got {r!r}")
        if self.read_budget_bytes < protocol.MAX_COMMAND_BYTES:
            raise HubConfigError(f"read_budget_bytes must be >= {protocol.MAX_COMMAND_BYTES}, "
                                 f"got {self.read_budget_bytes}")
        if self.flood_backlog_bytes > self.max_out_bytes:
            raise HubConfigError(f"flood_backlog_bytes must be <= max_out_bytes ({self.max_out_bytes}), "
                                 f"got {self.flood_backlog_bytes}")
        for name, low, high in (("rawmode_grace_s", 0.0, 5.0), ("handshake_timeout_s", 0.01, 3600.0),
                                ("max_commands_per_s", 0.01, 1e9), ("client_frames_per_s", 0.0, 1e9),
                                ("share_window_s", 0.0, 60.0), ("flood_drop_s", 0.0, 3600.0)):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not low <= value <= high:
                raise HubConfigError(f"{name} must be in [{low:g}, {high:g}], got {value!r}")


class _Client:
    __slots__ = ("sock", "peer", "state", "channel", "inbuf", "out", "out_bytes", "blocked",
                 "bad", "grace_until", "closed", "frames_in", "accepted_t", "reserved", "slot",
                 "tokens", "tokens_t", "cmd_tokens", "cmd_t", "paused_until", "over_share_t",
                 "over_rate_t", "flood_since", "last_frame_t", "skipping", "backlog_by", "held_by",
                 "holding", "hold_since", "events", "quickack")

    def __init__(self, sock: socket.socket, peer: str, now: float, burst: float, cmd_burst: float,
                 quickack: bool) -> None:
        self.sock = sock
        self.peer = peer
        self.state = _GREETED
        self.channel = b""
        self.inbuf = b""
        self.out: list[bytes] = []
        self.out_bytes = 0
        self.blocked = False   # last send was partial: wait for EVENT_WRITE
        self.bad = 0
        self.grace_until = 0.0  # > 0 while frames to it are held after rawmode
        self.closed = False
        self.frames_in = 0
        self.accepted_t = now
        self.reserved = False  # presented the hub's token
        self.slot = ""         # "general" or "reserved" once in raw mode
        self.tokens = burst    # element bucket (client_frames_per_s)
        self.tokens_t = now
        self.cmd_tokens = cmd_burst  # command bucket (max_commands_per_s)
        self.cmd_t = now
        self.paused_until = 0.0  # > 0 while throttled: not read
        self.over_share_t = _NEVER  # last time it was throttled on a shared bus
        self.over_rate_t = _NEVER   # last time it was over its share (shared bus or not)
        self.flood_since = 0.0      # start of its current streak of throttles
        self.last_frame_t = _NEVER
        self.skipping = False  # inside an oversized element: discard up to its '>'
        self.backlog_by: dict[_Client, int] = {}  # bytes queued to it per sender, while backlogged
        self.held_by: set[_Client] = set()   # receivers that hold it back: not read while any
        self.holding: set[_Client] = set()   # senders it holds back
        self.hold_since = 0.0                # when it started holding senders back
        self.events = 0        # selector interest registered
        self.quickack = quickack  # TCP_QUICKACK after each read (HubLimits.quickack)


def check_bind_address(host: str, *, allow_non_loopback: bool) -> None:
    """Refuse a non-loopback bind unless explicitly allowed.

    The hub has no authentication: on a reachable address anyone on the network could put
    frames on the SIL bus (or read it).

    Raises
    ------
    NonLoopbackRefusedError
        ``host`` resolves to any address that is not loopback and ``allow_non_loopback`` is
        false.
    """
    if allow_non_loopback:
        return
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise HubConfigError(f"cannot resolve hub host {host!r}: {exc}") from None
    for info in infos:
        addr = ipaddress.ip_address(info[4][0].split("%")[0])
        if not addr.is_loopback:
            raise NonLoopbackRefusedError(
                f"refusing to bind the SIL hub to non-loopback address {host} ({addr}): it has "
                "no authentication, so anyone who can reach it could read and inject CAN frames; "
                "pass --allow-non-loopback (Hub(allow_non_loopback=True)) if you mean it")


def valid_token(token: str) -> bool:
    """A hub token: 16 to 128 letters and digits (``secrets.token_hex(16)`` gives 32)."""
    return 16 <= len(token) <= 128 and token.isascii() and token.isalnum()


class Hub:
    """A socketcand raw-mode hub; see the module docstring.

    Parameters
    ----------
    host, port
        Where to listen; ``port=0`` picks an ephemeral port (read it from ``port`` after
        ``start()``/``bind()``).
    allow_non_loopback
        Permit a bind to a non-loopback address (refused otherwise, see
        :func:`check_bind_address`).
    limits
        :class:`HubLimits`.
    token
        The secret that gives a client one of ``limits.reserved_clients`` slots (sent as
        ``< auth TOKEN >`` before anything else); None: no reserved slots are handed out.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 allow_non_loopback: bool = False, limits: HubLimits | None = None,
                 token: str | None = None) -> None:
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise HubConfigError(f"port must be in 0..65535, got {port!r}")
        if token is not None and not valid_token(token):
            raise HubConfigError("token must be 16 to 128 letters and digits")
        check_bind_address(host, allow_non_loopback=allow_non_loopback)
        self.limits = limits if limits is not None else HubLimits()
        lim = self.limits
        self._token = token.encode("ascii") if token is not None else None
        self._rate = float(lim.client_frames_per_s)
        self._burst = float(lim.client_burst_frames)
        self._cmd_rate = float(lim.max_commands_per_s)
        self._cmd_burst = max(self._cmd_rate, 8.0)
        self._quickack = lim.quickack and _QUICKACK is not None
        self._host = host
        self._port = port
        self._listener: socket.socket | None = None
        self._sel: selectors.BaseSelector | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._clients: dict[int, _Client] = {}
        self._channels: dict[bytes, list[_Client]] = {}
        self._pending: dict[_Client, None] = {}  # not in raw mode yet, oldest first
        self._n_pending_general = 0              # ... of them without the token
        self._n_general = 0                      # raw-mode clients in the general slots
        self._n_reserved = 0                     # ... in the reserved slots
        self._reserved_on: dict[bytes, int] = {}  # raw-mode token clients per channel
        self._dirty: set[_Client] = set()
        self._grace: set[_Client] = set()
        self._paused: set[_Client] = set()
        self._holders: set[_Client] = set()
        self._accept_paused_until = 0.0
        self._last_us = 0
        self._stats = HubStats()
        self._stopping = False
        self._thread: threading.Thread | None = None
        self._cond = threading.Condition()
        self._done = threading.Event()
        self._error: BaseException | None = None

    # ----------------------------------------------------------------- lifecycle
    @property
    def host(self) -> str:
        return self._host

    @property
    def port(self) -> int:
        """The bound port (the ephemeral one when constructed with 0, once bound)."""
        return self._port

    @property
    def address(self) -> str:
        return f"{self._host}:{self._port}"

    def bind(self) -> tuple[str, int]:
        """Create the listening socket (idempotent); returns the bound ``(host, port)``."""
        if self._listener is not None:
            return self._host, self._port
        infos = socket.getaddrinfo(self._host, self._port, type=socket.SOCK_STREAM)
        # IPv4 first: python-can's socketcand client only speaks AF_INET, so "localhost"
        # bound as ::1 would be unreachable for it
        infos.sort(key=lambda info: info[0] != socket.AF_INET)
        family, _, _, _, sockaddr = infos[0]
        lsock = socket.socket(family, socket.SOCK_STREAM)
        try:
            lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            lsock.bind(sockaddr)
            lsock.listen(128)
            lsock.setblocking(False)
        except OSError as exc:
            lsock.close()
            raise HubError(f"cannot listen on {self._host}:{self._port}: {exc.strerror or exc}") from exc
        self._listener = lsock
        self._host, self._port = lsock.getsockname()[:2]
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel.register(lsock, _R, _LISTENER)
        self._sel.register(self._wake_r, _R, _WAKE)
        log.info("SIL hub listening on %s:%d", self._host, self._port)
        return self._host, self._port

    def start(self) -> "Hub":
        """Bind and serve in a background (daemon) thread; returns self."""
        if self._thread is not None:
            raise HubError("hub already started")
        self.bind()
        self._thread = threading.Thread(target=self.serve_forever, name=f"cdc-sil-hub:{self._port}",
                                        daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Run the loop in the calling thread until :meth:`stop`; then close everything."""
        self.bind()
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - kept for stop() to re-raise
            self._error = exc
            log.exception("SIL hub loop failed")
            raise
        finally:
            self._close_all()
            self._done.set()
            with self._cond:
                self._cond.notify_all()

    def stop(self, timeout_s: float = 5.0) -> HubStats:
        """Stop the loop (thread- and signal-handler-safe); returns the final stats.

        From a signal handler or the loop thread itself this only requests the stop.
        """
        self._stopping = True
        if self._wake_w is not None:
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)
            if thread.is_alive():
                raise HubError(f"hub thread did not stop within {timeout_s} s")
            if self._error is not None:
                raise HubError(f"hub loop failed: {self._error!r}") from self._error
        return self.stats()

    def __enter__(self) -> "Hub":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stats(self) -> HubStats:
        """A copy of the counters (safe from any thread)."""
        return self._stats.snapshot()

    def raw_clients(self, channel: str | None = None) -> int:
        """Clients in raw mode (on ``channel`` if given)."""
        with self._cond:
            if channel is not None:
                return len(self._channels.get(channel.encode(), ()))
            return sum(len(v) for v in self._channels.values())

    def pending_out_bytes(self) -> int:
        """Bytes queued in the hub for its clients and not yet handed to their sockets (``frames_out``
        counts a frame when it is queued); read from another thread it is a snapshot."""
        return sum(c.out_bytes for c in list(self._clients.values()))

    def wait_for_clients(self, n: int, *, channel: str | None = None, timeout_s: float = 10.0) -> bool:
        """Block until at least ``n`` clients are in raw mode; False on timeout or stop."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.raw_clients(channel) < n:
                left = deadline - time.monotonic()
                if left <= 0 or self._done.is_set():
                    return False
                self._cond.wait(min(left, 0.1))
        return True

    # ----------------------------------------------------------------- loop
    def _next_timeout(self, now: float) -> float | None:
        """Seconds until the next timer (grace end, handshake deadline, resume), or None."""
        due = []
        if self._grace:
            due.append(min(c.grace_until for c in self._grace))
        if self._pending:
            due.append(next(iter(self._pending)).accepted_t + self.limits.handshake_timeout_s)
        if self._paused:
            due.append(min(c.paused_until for c in self._paused))
        if self._holders:
            due.append(min(c.hold_since for c in self._holders) + HOLD_MAX_S)
        if self._accept_paused_until:
            due.append(self._accept_paused_until)
        return max(0.0, min(due) - now) if due else None

    def _loop(self) -> None:
        sel = self._sel
        assert sel is not None
        budget = self.limits.read_budget_bytes
        while not self._stopping:
            readers: list[_Client] = []
            for key, mask in sel.select(self._next_timeout(time.monotonic())):
                obj = key.data
                if obj is _LISTENER:
                    try:
                        self._accept()
                    except Exception:  # keep serving the clients already there
                        log.exception("SIL hub: internal error accepting a client")
                elif obj is _WAKE:
                    try:
                        self._wake_r.recv(4096)  # type: ignore[union-attr]
                    except OSError:
                        pass
                else:
                    if mask & _W:
                        obj.blocked = False
                        self._dirty.add(obj)
                    if mask & _R:
                        readers.append(obj)
            for client in readers:
                if not client.closed and not client.paused_until and not client.held_by:
                    try:
                        self._read(client, budget)
                    except Exception:  # a bug must cost one client, not the bus
                        log.exception("SIL hub: internal error on client %s", client.peer)
                        self._drop(client, "internal_error")
            if self._grace or self._pending or self._paused or self._holders or self._accept_paused_until:
                self._timers(time.monotonic())
            if self._dirty:
                self._flush_all()

    def _timers(self, now: float) -> None:
        if self._grace:
            self._end_grace(now)
        if self._pending:
            limit = self.limits.handshake_timeout_s
            for c in list(self._pending):  # oldest first
                if c.accepted_t + limit > now:
                    break
                self._refuse(c, f"no raw mode within {limit:g} s: closing", "handshake_timeout")
        if self._paused:
            for c in [c for c in self._paused if c.paused_until <= now]:
                self._paused.discard(c)
                c.paused_until = 0.0
                if not c.closed:
                    self._set_interest(c)
        if self._holders:
            for r in [r for r in self._holders if r.hold_since + HOLD_MAX_S <= now]:
                log.warning("SIL hub: dropping %s: it held back %d sender(s) for %g s without catching up",
                            r.peer, len(r.holding), HOLD_MAX_S)
                self._drop(r, "slow_reader")
        if self._accept_paused_until and self._accept_paused_until <= now and self._sel is not None:
            self._accept_paused_until = 0.0
            try:
                self._sel.register(self._listener, _R, _LISTENER)  # type: ignore[arg-type]
            except (KeyError, ValueError):
                pass

    def _accept(self) -> None:
        lsock = self._listener
        assert lsock is not None and self._sel is not None
        for _ in range(64):
            try:
                sock, addr = lsock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # EMFILE and friends: keep serving who is there
                log.warning("SIL hub: accept failed: %s", exc)
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
                    # the connection stays in the kernel's queue: stop spinning on it a moment
                    self._sel.unregister(lsock)
                    self._accept_paused_until = time.monotonic() + ACCEPT_PAUSE_S
                return
            peer = f"{addr[0]}:{addr[1]}"
            try:
                sock.setblocking(False)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                if self.limits.sndbuf_bytes is not None:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.limits.sndbuf_bytes)
            except OSError as exc:  # reset before we got to it
                log.info("SIL hub: client %s: %s", peer, exc)
                sock.close()
                continue
            now = time.monotonic()
            c = _Client(sock, peer, now, self._burst, self._cmd_burst, self._quickack)
            self._clients[sock.fileno()] = c
            self._set_interest(c)
            st = self._stats
            st.clients_accepted += 1
            st.clients_connected += 1
            st.peak_clients = max(st.peak_clients, st.clients_connected)
            self._pending[c] = None
            self._n_pending_general += 1
            self._queue(c, protocol.HI)
            log.debug("SIL hub: client %s connected", peer)
            # a client that presents the token sends it before our greeting: read it now, so a
            # storm of newer connections cannot push it out before it has said who it is
            self._read(c, self.limits.read_budget_bytes)
            if self._n_pending_general > self.limits.max_pending:
                oldest = next(p for p in self._pending if not p.reserved)
                self._refuse(oldest, f"more than {self.limits.max_pending} connections in their "
                                     f"handshake: closing the oldest, {protocol.TRY_AGAIN}", "pending_evicted")
            st.peak_pending = max(st.peak_pending, len(self._pending))

    def _read(self, c: _Client, budget: int) -> None:
        try:
            data = c.sock.recv(budget)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            log.info("SIL hub: client %s: %s", c.peer, exc)
            self._drop(c, "socket_error")
            return
        if not data:
            self._close(c)
            return
        if c.quickack:
            try:
                c.sock.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
            except OSError:
                pass
        self._stats.bytes_in += len(data)
        buf = c.inbuf + data if c.inbuf else data
        if c.skipping:  # the rest of an oversized element (already counted) up to its end
            end, lt = buf.find(b">"), buf.find(b"<")
            if 0 <= lt and (end < 0 or lt < end):
                buf = buf[lt:]
            elif end < 0:
                c.inbuf = b""
                return
            else:
                buf = buf[end + 1:]
            c.skipping = False
        pieces = buf.split(b">")
        tail = pieces.pop()
        if len(tail) > protocol.MAX_COMMAND_BYTES:
            tail = b""
            c.skipping = True
            c.inbuf = b""
            self._bad(c, f"command longer than {protocol.MAX_COMMAND_BYTES} bytes without '>'", "oversized")
            if c.closed:
                return
        c.inbuf = tail
        if not pieces:
            return
        if c.grace_until:
            c.grace_until = time.monotonic()  # it sent after rawmode: it has read the ok
        # Hot path: a raw-mode send becomes head + stamp + hex pairs + " >" appended to one
        # parts list that is joined once per read, with no per-frame intermediate bytes.
        parts: list[bytes] = []
        n_frames = 0
        n_other = 0
        stamp_sp = b""
        heads = protocol.FRAME_HEADS
        dlcs = protocol.DLC
        hexpair = protocol.BYTE_HEX.__getitem__
        raw = c.state == _RAW
        for piece in pieces:
            tokens = piece.split()
            if raw and len(tokens) >= 4 and tokens[1] == b"send" and tokens[0] == b"<":
                head = heads.get(tokens[2])
                if head is None:
                    try:
                        head = protocol.frame_head(tokens[2])
                    except protocol.ProtocolError as exc:
                        n_other += 1
                        self._bad(c, str(exc), "malformed_send")
                        if c.closed:
                            break
                        continue
                if len(tokens) != dlcs.get(tokens[3], -9) + 4:
                    n_other += 1
                    self._bad(c, protocol.send_error(tokens), "malformed_send")
                    if c.closed:
                        break
                    continue
                mark = len(parts)
                if not stamp_sp:
                    stamp_sp = self._stamp() + b" "
                parts.append(head)
                parts.append(stamp_sp)
                try:
                    parts.extend(map(hexpair, tokens[4:]))
                except KeyError:
                    del parts[mark:]
                    n_other += 1
                    self._bad(c, protocol.send_error(tokens), "malformed_send")
                    if c.closed:
                        break
                    continue
                parts.append(b" >")
                n_frames += 1
            else:
                n_other += 1
                self._command(c, piece, tokens)
                if c.closed:
                    break
                raw = c.state == _RAW
        now = time.monotonic()
        if n_frames:
            c.last_frame_t = now
            # also when the sender was dropped in this read: what it sent before is on the bus
            self._fan_out(c, parts, n_frames, now)
        if self._rate and not c.closed:
            self._charge(c, n_frames + n_other, now)

    def _charge(self, c: _Client, n: int, now: float) -> None:
        """Take ``n`` elements from the client's bucket; throttle it if the bus is shared."""
        tokens = c.tokens + (now - c.tokens_t) * self._rate
        if tokens > self._burst:
            tokens = self._burst
        tokens -= n
        c.tokens_t = now
        if tokens >= 0:
            c.tokens = tokens
            return
        c.over_rate_t = now
        if not self._shared(c, now):
            c.tokens = 0.0  # alone on its channel: nobody to share with, no debt
            return
        c.tokens = tokens
        if now - c.over_share_t > OVER_SHARE_MEMORY_S:
            c.flood_since = now
        c.over_share_t = now
        drop_s = self.limits.flood_drop_s
        if drop_s and now - c.flood_since >= drop_s:
            log.warning("SIL hub: dropping %s: over its share of a shared channel for %.1f s",
                        c.peer, now - c.flood_since)
            self._drop(c, "flood")
            return
        pause_s = -tokens / self._rate
        c.paused_until = now + pause_s
        self._paused.add(c)
        self._set_interest(c)
        st = self._stats
        st.throttles += 1
        st.throttled_s += pause_s

    def _shared(self, c: _Client, now: float) -> bool:
        """True while another client of ``c``'s channel sent a frame within ``share_window_s``,
        and always for a client without the token on a channel where token clients are (the
        nodes of a SIL run are protected from the moment they join, before they send)."""
        if not c.reserved and self._reserved_on.get(c.channel):
            return True
        horizon = now - self.limits.share_window_s
        for m in self._channels.get(c.channel, ()):
            if m is not c and m.last_frame_t > horizon:
                return True
        return False

    def _stamp(self) -> bytes:
        # hub-side wall-clock time, never decreasing (a clock step back would reorder logs)
        now_us = time.time_ns() // 1000
        if now_us < self._last_us:
            now_us = self._last_us
        self._last_us = now_us
        return protocol.timestamp_text(now_us)

    def _fan_out(self, sender: _Client, parts: list[bytes], n: int, now: float) -> None:
        blob = b"".join(parts)
        size = len(blob)
        st = self._stats
        st.frames_in += n
        sender.frames_in += n
        track = self.limits.flood_backlog_bytes >> 2
        doomed = None
        for r in self._channels.get(sender.channel, ()):
            if r is sender:
                continue
            r.out.append(blob)
            r.out_bytes += size
            st.frames_out += n
            self._dirty.add(r)
            if r.out_bytes > track:  # it is falling behind: note who fills its queue
                by = r.backlog_by
                by[sender] = by.get(sender, 0) + size
                if r.out_bytes > self.limits.flood_backlog_bytes:
                    doomed = doomed or []
                    doomed.append(r)
        if doomed:
            for r in doomed:
                if not r.closed:
                    self._behind(r, now)

    def _behind(self, r: _Client, now: float) -> None:
        """``r`` is ``flood_backlog_bytes`` behind: hold back every sender over its share that
        fills its queue (back-pressure, see the module doc); drop ``r`` once it is
        ``max_out_bytes`` behind all the same."""
        by = r.backlog_by
        for s in [s for s in by if s.closed]:
            del by[s]
        for s in by:
            if (s.held_by or now - s.over_rate_t < OVER_SHARE_MEMORY_S) and r not in s.held_by:
                s.held_by.add(r)
                r.holding.add(s)
                if not r.hold_since:
                    r.hold_since = now
                    self._holders.add(r)
                self._stats.backpressure_holds += 1
                self._set_interest(s)
        if r.out_bytes > self.limits.max_out_bytes:
            log.warning("SIL hub: dropping %s: %d bytes queued, it does not read (limit %d)",
                        r.peer, r.out_bytes, self.limits.max_out_bytes)
            self._drop(r, "slow_reader")

    def _release(self, r: _Client) -> None:
        """``r`` caught up (or is gone): the senders it held back are read again."""
        now = time.monotonic()
        for s in r.holding:
            s.held_by.discard(r)
            if not s.held_by and not s.closed:
                s.over_rate_t = now  # still a flooder until its bucket says otherwise
                self._set_interest(s)
        r.holding.clear()
        r.hold_since = 0.0
        self._holders.discard(r)

    def _command(self, c: _Client, piece: bytes, tokens: list[bytes]) -> None:
        """Everything but the raw-mode ``send`` fast path."""
        if len(piece) > protocol.MAX_COMMAND_BYTES:
            self._bad(c, f"command longer than {protocol.MAX_COMMAND_BYTES} bytes", "oversized")
            return
        start = piece.find(b"<")
        if start < 0:
            if piece.strip():
                self._bad(c, "garbage outside < >", "outside_brackets")
            else:
                self._bad(c, "stray '>'", "stray_close")
            return
        if start and piece[:start].strip():
            self._bad(c, "garbage before '<'", "outside_brackets")
            if c.closed:
                return
            tokens = piece[start:].split()
        if len(tokens) < 2 or tokens[0] != b"<":
            self._bad(c, "unknown command", "unknown_command")
            return
        word = tokens[1]
        if word == b"send":
            if c.state == _RAW:
                self._bad(c, protocol.send_error(tokens) or "syntax error in send command", "malformed_send")
            else:
                self._bad(c, "not in raw mode", "wrong_state")
            return
        if word in _MODES:
            self._bad(c, f"{word.decode()} is not supported by the SIL hub (raw mode only)", "unsupported")
            return
        if word == b"fdsend":
            self._bad(c, "CAN FD is not supported by the SIL hub", "unsupported")
            return
        if word not in (b"echo", b"open", b"rawmode", b"auth"):
            self._bad(c, "unknown command", "unknown_command")
            return
        if not self._command_budget(c):
            self._bad(c, f"more than {self._cmd_rate:g} commands per second", "command_rate")
            return
        if word == b"echo" and len(tokens) == 2:
            self._queue(c, protocol.ECHO)
        elif word == b"open" and len(tokens) == 3:
            if c.state != _GREETED:
                self._bad(c, "channel already open", "wrong_state")
            elif not protocol.valid_channel(tokens[2]):
                self._bad(c, "could not open bus: bad channel name", "malformed_command")
            elif not c.reserved and self._n_general >= self.limits.max_clients:
                self._refuse(c, "hub full", "hub_full")
            else:
                c.channel = tokens[2]
                c.state = _OPEN
                self._queue(c, protocol.OK)
        elif word == b"rawmode" and len(tokens) == 2:
            if c.state == _GREETED:
                self._bad(c, "open a channel first", "wrong_state")
            elif c.state == _OPEN:
                self._enter_raw(c)
            else:
                self._queue(c, protocol.OK)
        elif word == b"auth" and len(tokens) == 3:
            self._auth(c, tokens[2])
        else:
            self._bad(c, f"syntax error in {word[:16].decode('ascii', 'replace')} command", "malformed_command")

    def _command_budget(self, c: _Client) -> bool:
        now = time.monotonic()
        tokens = c.cmd_tokens + (now - c.cmd_t) * self._cmd_rate
        c.cmd_t = now
        if tokens > self._cmd_burst:
            tokens = self._cmd_burst
        if tokens < 1.0:
            c.cmd_tokens = tokens
            return False
        c.cmd_tokens = tokens - 1.0
        return True

    def _auth(self, c: _Client, token: bytes) -> None:
        if c.state != _GREETED or c.reserved:
            self._bad(c, "auth comes first, once", "wrong_state")
        elif self._token is None:
            self._bad(c, "this hub has no token: no reserved slots", "wrong_state")
        elif hmac.compare_digest(token, self._token):
            c.reserved = True
            # the token is given to the project's own bus interface (dbc.link.bus), which
            # always sets TCP_NODELAY: the hub's delayed ACKs cannot hold it up
            c.quickack = False
            if c in self._pending:
                self._n_pending_general -= 1
            self._stats.clients_reserved += 1
        else:
            self._stats.auth_failed += 1
            self._refuse(c, "wrong token", "bad_token")

    def _enter_raw(self, c: _Client) -> None:
        if c.reserved and self._n_reserved < self.limits.reserved_clients:
            c.slot = "reserved"
            self._n_reserved += 1
        elif self._n_general < self.limits.max_clients:
            c.slot = "general"
            self._n_general += 1
        else:
            self._refuse(c, "hub full", "hub_full")
            return
        self._leave_pending(c)
        c.state = _RAW
        self._queue(c, protocol.OK)
        self._flush(c)  # the ok alone, before any frame (see HubLimits.rawmode_grace_s)
        if c.closed:
            return
        if self.limits.rawmode_grace_s > 0:
            c.grace_until = time.monotonic() + self.limits.rawmode_grace_s
            self._grace.add(c)
        if c.reserved:
            self._reserved_on[c.channel] = self._reserved_on.get(c.channel, 0) + 1
        with self._cond:
            self._channels.setdefault(c.channel, []).append(c)
            self._cond.notify_all()

    def _leave_pending(self, c: _Client) -> None:
        if c in self._pending:
            del self._pending[c]
            if not c.reserved:
                self._n_pending_general -= 1

    def _end_grace(self, now: float) -> None:
        for c in [c for c in self._grace if c.grace_until <= now]:
            self._grace.discard(c)
            c.grace_until = 0.0
            if c.out and not c.closed:
                self._dirty.add(c)

    def _bad(self, c: _Client, message: str, kind: str) -> None:
        c.bad += 1
        st = self._stats
        st.bad_commands += 1
        st.bad_kinds[kind] = st.bad_kinds.get(kind, 0) + 1
        self._queue(c, protocol.error_line(message))
        if c.closed:
            return
        if c.bad >= self.limits.max_bad_commands:
            log.warning("SIL hub: dropping %s after %d bad commands (last: %s)", c.peer, c.bad, message)
            self._refuse(c, f"{c.bad} bad commands: closing", "garbage")

    def _refuse(self, c: _Client, message: str, reason: str) -> None:
        """Tell ``c`` why in one ``< error >`` (if its socket takes it now) and drop it.

        Everything is counted before the line goes out, so whoever reads the error (a test,
        an operator) finds the counters already telling the same story.
        """
        if c.closed:
            return
        line = protocol.error_line(message)
        c.out.append(line)
        c.out_bytes += len(line)
        self._stats.drops[reason] = self._stats.drops.get(reason, 0) + 1
        self._remove(c, last_words=not c.blocked and not c.grace_until)

    def _queue(self, c: _Client, data: bytes) -> None:
        """A reply to ``c`` (greeting, ok, echo, error): bounded like its frames."""
        c.out.append(data)
        c.out_bytes += len(data)
        self._dirty.add(c)
        if c.out_bytes > self.limits.max_out_bytes:
            log.warning("SIL hub: dropping %s: %d bytes queued, it does not read its replies",
                        c.peer, c.out_bytes)
            self._drop(c, "slow_reader")

    # ----------------------------------------------------------------- output
    def _flush_all(self) -> None:
        dirty, self._dirty = self._dirty, set()
        for c in dirty:
            if not c.closed and not c.blocked and not c.grace_until:
                try:
                    self._flush(c)
                except Exception:  # a bug must cost one client, not the bus
                    log.exception("SIL hub: internal error writing to %s", c.peer)
                    self._drop(c, "internal_error")

    def _flush(self, c: _Client) -> None:
        out = c.out
        st = self._stats
        while out and not c.closed:
            if len(out) == 1:
                data, k = out[0], 1
            elif c.out_bytes <= FLUSH_BYTES:
                data, k = b"".join(out), len(out)
            else:  # a long queue: join what the socket can take at most, not all of it
                n = k = 0
                for b in out:
                    n += len(b)
                    k += 1
                    if n >= FLUSH_BYTES:
                        break
                data = b"".join(out[:k])
            try:
                sent = c.sock.send(data)
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError as exc:
                log.info("SIL hub: client %s: %s", c.peer, exc)
                self._drop(c, "socket_error")
                return
            st.bytes_out += sent
            c.out_bytes -= sent
            if sent == len(data):
                del out[:k]
                continue
            out[:k] = [data[sent:]]
            if c.out_bytes > st.peak_out_bytes:
                st.peak_out_bytes = c.out_bytes
            if c.holding and c.out_bytes <= self.limits.flood_backlog_bytes >> 1:
                self._release(c)
            c.blocked = True
            self._set_interest(c)
            return
        if c.closed:
            return
        c.out_bytes = 0
        if c.backlog_by:
            c.backlog_by.clear()
        if c.holding:
            self._release(c)
        c.blocked = False
        self._set_interest(c)

    def _set_interest(self, c: _Client) -> None:
        """Register what the loop waits for on ``c``: reading unless throttled, writing while blocked."""
        sel = self._sel
        assert sel is not None
        events = (0 if c.paused_until or c.held_by else _R) | (_W if c.blocked else 0)
        if events == c.events:
            return
        try:
            if not c.events:
                sel.register(c.sock, events, c)
            elif not events:
                sel.unregister(c.sock)
            else:
                sel.modify(c.sock, events, c)
        except (KeyError, ValueError, OSError):
            pass
        c.events = events

    # ----------------------------------------------------------------- closing
    def _close(self, c: _Client) -> None:
        """The client closed its end."""
        if c.inbuf.strip():
            self._stats.incomplete_at_close += 1
        self._remove(c)
        log.debug("SIL hub: client %s disconnected", c.peer)

    def _drop(self, c: _Client, reason: str) -> None:
        if c.closed:
            return
        self._stats.drops[reason] = self._stats.drops.get(reason, 0) + 1
        self._remove(c)

    def _remove(self, c: _Client, last_words: bool = False) -> None:
        """Forget ``c`` and close it; with ``last_words``, first hand its socket what it takes
        of its queued output (best effort: it is being dropped)."""
        if c.closed:
            return
        c.closed = True
        st = self._stats
        st.clients_connected -= 1
        st.clients_closed += 1
        self._clients.pop(c.sock.fileno(), None)
        self._leave_pending(c)
        if c.slot == "general":
            self._n_general -= 1
        elif c.slot == "reserved":
            self._n_reserved -= 1
        self._grace.discard(c)
        self._dirty.discard(c)
        self._paused.discard(c)
        if c.holding:
            self._release(c)
        for r in c.held_by:
            r.holding.discard(c)
            if not r.holding:
                r.hold_since = 0.0
                self._holders.discard(r)
        c.held_by = set()
        if self._sel is not None and c.events:
            try:
                self._sel.unregister(c.sock)
            except (KeyError, ValueError):
                pass
            c.events = 0
        if c.state == _RAW:
            if c.reserved:
                self._reserved_on[c.channel] -= 1
            with self._cond:
                members = self._channels.get(c.channel)
                if members is not None and c in members:
                    members.remove(c)
                    if not members:
                        del self._channels[c.channel]
                self._cond.notify_all()
        if last_words and c.out:
            try:
                self._stats.bytes_out += c.sock.send(b"".join(c.out)[:FLUSH_BYTES])
            except OSError:
                pass
        try:
            c.sock.close()
        except OSError:
            pass
        c.out = []
        c.out_bytes = 0
        c.backlog_by = {}

    def _close_all(self) -> None:
        for c in list(self._clients.values()):
            if c.out and not c.blocked and not c.grace_until:
                self._flush(c)  # best effort: what fits in the socket now
            self._remove(c)
        for s in (self._listener, self._wake_r, self._wake_w):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        if self._sel is not None:
            self._sel.close()
        log.info("SIL hub stopped: %s", self._stats.summary())
