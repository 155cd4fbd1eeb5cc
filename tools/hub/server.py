"""The SIL hub: a socketcand raw-mode server that fans CAN frames out between TCP clients.

One thread, one ``selectors`` loop, non-blocking sockets with ``TCP_NODELAY``. Each loop
iteration

1. accepts new clients (greets them with ``< hi >``),
2. reads once from every readable client, at most ``read_budget_bytes`` each, in the order
   the selector reports them: a client that floods gets the same share per iteration as one
   that sends a frame, the rest of its data waits in its own socket (TCP then slows it down),
3. parses the complete ``< ... >`` commands (a half command stays buffered until the rest
   arrives), stamps the frames of one read with one hub-side timestamp and appends them as a
   single pre-encoded block to the output of every other raw-mode client on the channel,
4. writes to every client with pending output, one ``send`` each.

Nothing blocks on a client: a client that does not read piles up output until
``max_out_bytes`` and is then dropped ("slow_reader"); one that sends garbage gets
``< error ... >`` per bad command and is dropped after ``max_bad_commands`` ("garbage").
Frames keep their order: per sender, and across senders every receiver sees the hub's one
total order.

Use in-process (a background thread)::

    with Hub("127.0.0.1", 0) as hub:
        bus = can.Bus(interface="socketcand", host=hub.host, port=hub.port, channel="cdc0")

or as a process: ``cdc-sil bus`` / ``python -m tools.hub`` (``serve_forever`` in the main
thread, ``stop()`` from a signal handler).
"""

from __future__ import annotations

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

_GREETED, _OPEN, _RAW = 0, 1, 2
_LISTENER: Final = object()
_WAKE: Final = object()
_QUICKACK: Final = getattr(socket, "TCP_QUICKACK", None)
_MODES: Final = (b"bcmmode", b"isotpmode", b"controlmode")


@dataclass(frozen=True, kw_only=True)
class HubLimits:
    """Bounds that keep one misbehaving client from harming the others.

    Parameters
    ----------
    max_clients
        Connections served at once; more are told ``< error hub full >`` and closed.
    max_out_bytes
        Output queued in the hub for one client beyond what its socket took; above it the
        client is dropped as a slow reader. 4 MiB is about 100 000 frames.
    max_bad_commands
        Bad commands (garbage, unknown, malformed) a client may send before it is dropped.
    read_budget_bytes
        Bytes read from one client per loop iteration (the flood-fairness share).
    rawmode_grace_s
        Frames for a client that has just entered raw mode are held this long (or until it
        sends its first command) after ``< ok >``: python-can's client reads the ``< ok >``
        with one ``recv(256)`` and fails if a frame arrives in the same read.
    quickack
        Set ``TCP_QUICKACK`` after every read (as socketcand does), so a sender that has not
        disabled Nagle is not held up by the hub's delayed ACKs.
    sndbuf_bytes
        ``SO_SNDBUF`` of each client socket, or None for the kernel's autotuning (up to a few
        MiB on loopback). The kernel buffer comes on top of ``max_out_bytes`` before a client
        that does not read is noticed; set it to bound that too.
    """

    max_clients: int = 64
    max_out_bytes: int = 4 << 20
    max_bad_commands: int = 10
    read_budget_bytes: int = 32768
    rawmode_grace_s: float = 0.05
    quickack: bool = True
    sndbuf_bytes: int | None = None

    def __post_init__(self) -> None:
        b = self.sndbuf_bytes
        if b is not None and (not isinstance(b, int) or isinstance(b, bool) or b < 1024):
            raise HubConfigError(f"sndbuf_bytes must be None or an integer >= 1024, got {b!r}")
        for name in ("max_clients", "max_out_bytes", "max_bad_commands", "read_budget_bytes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise HubConfigError(f"{name} must be an integer >= 1, got {value!r}")
        if self.read_budget_bytes < protocol.MAX_COMMAND_BYTES:
            raise HubConfigError(f"read_budget_bytes must be >= {protocol.MAX_COMMAND_BYTES}, "
                                 f"got {self.read_budget_bytes}")
        g = self.rawmode_grace_s
        if not isinstance(g, (int, float)) or not 0.0 <= g <= 5.0:
            raise HubConfigError(f"rawmode_grace_s must be in [0, 5] s, got {g!r}")


class _Client:
    __slots__ = ("sock", "peer", "state", "channel", "inbuf", "out", "out_bytes", "blocked",
                 "bad", "grace_until", "closed", "frames_in")

    def __init__(self, sock: socket.socket, peer: str) -> None:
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
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 allow_non_loopback: bool = False, limits: HubLimits | None = None) -> None:
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise HubConfigError(f"port must be in 0..65535, got {port!r}")
        check_bind_address(host, allow_non_loopback=allow_non_loopback)
        self.limits = limits if limits is not None else HubLimits()
        self._host = host
        self._port = port
        self._listener: socket.socket | None = None
        self._sel: selectors.BaseSelector | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._clients: dict[int, _Client] = {}
        self._channels: dict[bytes, list[_Client]] = {}
        self._dirty: set[_Client] = set()
        self._grace: set[_Client] = set()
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
        self._sel.register(lsock, selectors.EVENT_READ, _LISTENER)
        self._sel.register(self._wake_r, selectors.EVENT_READ, _WAKE)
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
    def _loop(self) -> None:
        sel = self._sel
        assert sel is not None
        budget = self.limits.read_budget_bytes
        while not self._stopping:
            timeout = None
            if self._grace:
                timeout = max(0.0, min(c.grace_until for c in self._grace) - time.monotonic())
            readers: list[_Client] = []
            for key, mask in sel.select(timeout):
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
                    if mask & selectors.EVENT_WRITE:
                        obj.blocked = False
                        self._dirty.add(obj)
                    if mask & selectors.EVENT_READ:
                        readers.append(obj)
            for client in readers:
                if not client.closed:
                    try:
                        self._read(client, budget)
                    except Exception:  # a bug must cost one client, not the bus
                        log.exception("SIL hub: internal error on client %s", client.peer)
                        self._drop(client, "internal_error")
            if self._grace:
                self._end_grace(time.monotonic())
            if self._dirty:
                self._flush_all()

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
                return
            peer = f"{addr[0]}:{addr[1]}"
            if len(self._clients) >= self.limits.max_clients:
                self._stats.drops["hub_full"] += 1
                try:
                    sock.send(protocol.error_line("hub full"))
                except OSError:
                    pass
                sock.close()
                log.warning("SIL hub: refused %s: %d clients already", peer, len(self._clients))
                continue
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self.limits.sndbuf_bytes is not None:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.limits.sndbuf_bytes)
            client = _Client(sock, peer)
            self._clients[sock.fileno()] = client
            self._sel.register(sock, selectors.EVENT_READ, client)
            st = self._stats
            st.clients_accepted += 1
            st.clients_connected += 1
            st.peak_clients = max(st.peak_clients, st.clients_connected)
            self._queue(client, protocol.HI)
            log.debug("SIL hub: client %s connected", peer)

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
        if self.limits.quickack and _QUICKACK is not None:
            try:
                c.sock.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
            except OSError:
                pass
        self._stats.bytes_in += len(data)
        buf = c.inbuf + data if c.inbuf else data
        pieces = buf.split(b">")
        tail = pieces.pop()
        if len(tail) > protocol.MAX_COMMAND_BYTES:
            tail = b""
            self._bad(c, f"command longer than {protocol.MAX_COMMAND_BYTES} bytes without '>'")
        c.inbuf = tail
        if not pieces:
            return
        if c.grace_until:
            c.grace_until = time.monotonic()  # it sent after rawmode: it has read the ok
        # Hot path: a raw-mode send becomes head + stamp + hex pairs + " >" appended to one
        # parts list that is joined once per read, with no per-frame intermediate bytes.
        parts: list[bytes] = []
        n_frames = 0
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
                        self._bad(c, str(exc))
                        if c.closed:
                            return
                        continue
                if len(tokens) != dlcs.get(tokens[3], -9) + 4:
                    self._bad(c, protocol.send_error(tokens))
                    if c.closed:
                        return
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
                    self._bad(c, protocol.send_error(tokens))
                    if c.closed:
                        return
                    continue
                parts.append(b" >")
                n_frames += 1
            else:
                self._command(c, piece, tokens)
                if c.closed:
                    return
                raw = c.state == _RAW
        if n_frames:
            self._fan_out(c, parts, n_frames)

    def _stamp(self) -> bytes:
        # hub-side wall-clock time, never decreasing (a clock step back would reorder logs)
        now_us = time.time_ns() // 1000
        if now_us < self._last_us:
            now_us = self._last_us
        self._last_us = now_us
        return protocol.timestamp_text(now_us)

    def _fan_out(self, sender: _Client, parts: list[bytes], n: int) -> None:
        blob = b"".join(parts)
        size = len(blob)
        st = self._stats
        st.frames_in += n
        sender.frames_in += n
        limit = self.limits.max_out_bytes
        doomed = None
        for r in self._channels[sender.channel]:
            if r is sender:
                continue
            r.out.append(blob)
            r.out_bytes += size
            st.frames_out += n
            self._dirty.add(r)
            if r.out_bytes > limit:
                doomed = doomed or []
                doomed.append(r)
        if doomed:
            for r in doomed:
                log.warning("SIL hub: dropping %s: %d bytes queued, it does not read (limit %d)",
                            r.peer, r.out_bytes, limit)
                self._drop(r, "slow_reader")

    def _command(self, c: _Client, piece: bytes, tokens: list[bytes]) -> None:
        """Everything but the raw-mode ``send`` fast path."""
        start = piece.find(b"<")
        if start < 0:
            if piece.strip():
                self._bad(c, "garbage outside < >")
            return
        if start and piece[:start].strip():
            self._bad(c, "garbage before '<'")
            if c.closed:
                return
            tokens = piece[start:].split()
        if len(tokens) < 2 or tokens[0] != b"<":
            self._bad(c, "unknown command")
            return
        word = tokens[1]
        if word == b"echo" and len(tokens) == 2:
            self._queue(c, protocol.ECHO)
        elif word == b"open" and len(tokens) == 3:
            if c.state != _GREETED:
                self._bad(c, "channel already open")
            elif not protocol.valid_channel(tokens[2]):
                self._bad(c, "could not open bus: bad channel name")
            else:
                c.channel = tokens[2]
                c.state = _OPEN
                self._queue(c, protocol.OK)
        elif word == b"rawmode" and len(tokens) == 2:
            if c.state == _GREETED:
                self._bad(c, "open a channel first")
            elif c.state == _OPEN:
                self._enter_raw(c)
            else:
                self._queue(c, protocol.OK)
        elif word == b"send":
            self._bad(c, "syntax error in send command" if c.state == _RAW else "not in raw mode")
        elif word in _MODES:
            self._bad(c, f"{word.decode()} is not supported by the SIL hub (raw mode only)")
        elif word == b"fdsend":
            self._bad(c, "CAN FD is not supported by the SIL hub")
        else:
            self._bad(c, "unknown command")

    def _enter_raw(self, c: _Client) -> None:
        c.state = _RAW
        self._queue(c, protocol.OK)
        self._flush(c)  # the ok alone, before any frame (see HubLimits.rawmode_grace_s)
        if c.closed:
            return
        if self.limits.rawmode_grace_s > 0:
            c.grace_until = time.monotonic() + self.limits.rawmode_grace_s
            self._grace.add(c)
        with self._cond:
            self._channels.setdefault(c.channel, []).append(c)
            self._cond.notify_all()

    def _end_grace(self, now: float) -> None:
        for c in [c for c in self._grace if c.grace_until <= now]:
            self._grace.discard(c)
            c.grace_until = 0.0
            if c.out and not c.closed:
                self._dirty.add(c)

    def _bad(self, c: _Client, message: str) -> None:
        c.bad += 1
        self._stats.bad_commands += 1
        self._queue(c, protocol.error_line(message))
        if c.bad >= self.limits.max_bad_commands:
            self._queue(c, protocol.error_line(f"{c.bad} bad commands: closing"))
            log.warning("SIL hub: dropping %s after %d bad commands (last: %s)", c.peer, c.bad, message)
            self._flush(c)
            self._drop(c, "garbage")

    def _queue(self, c: _Client, data: bytes) -> None:
        c.out.append(data)
        c.out_bytes += len(data)
        self._dirty.add(c)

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
        if not out or c.closed:
            return
        data = out[0] if len(out) == 1 else b"".join(out)
        try:
            sent = c.sock.send(data)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as exc:
            log.info("SIL hub: client %s: %s", c.peer, exc)
            self._drop(c, "socket_error")
            return
        self._stats.bytes_out += sent
        if sent == len(data):
            out.clear()
            c.out_bytes = 0
            if c.blocked:
                c.blocked = False
            self._set_write_interest(c, False)
            return
        rest = data[sent:]
        c.out[:] = [rest]
        c.out_bytes = len(rest)
        if c.out_bytes > self._stats.peak_out_bytes:
            self._stats.peak_out_bytes = c.out_bytes
        c.blocked = True
        self._set_write_interest(c, True)

    def _set_write_interest(self, c: _Client, on: bool) -> None:
        assert self._sel is not None
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if on else 0)
        try:
            if self._sel.get_key(c.sock).events != events:
                self._sel.modify(c.sock, events, c)
        except (KeyError, ValueError, OSError):
            pass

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

    def _remove(self, c: _Client) -> None:
        if c.closed:
            return
        c.closed = True
        st = self._stats
        st.clients_connected -= 1
        st.clients_closed += 1
        self._clients.pop(c.sock.fileno(), None)
        self._grace.discard(c)
        self._dirty.discard(c)
        if self._sel is not None:
            try:
                self._sel.unregister(c.sock)
            except (KeyError, ValueError):
                pass
        if c.state == _RAW:
            with self._cond:
                members = self._channels.get(c.channel)
                if members is not None and c in members:
                    members.remove(c)
                    if not members:
                        del self._channels[c.channel]
                self._cond.notify_all()
        try:
            c.sock.close()
        except OSError:
            pass
        c.out = []
        c.out_bytes = 0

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
