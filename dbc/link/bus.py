"""``SocketcandRawBus``: a python-can bus to a socketcand server in raw mode (interface ``cdcsil``).

The SIL hub and a real socketcand daemon speak the same raw-mode protocol
(:mod:`dbc.link.wire`); python-can's own ``socketcand`` interface reaches both too. This bus is
the one the nodes use by default because it gives them what python-can's client does not:

- **batched sends**: :meth:`SocketcandRawBus.send_many` writes the frames of a cycle in one TCP
  write: one syscall, one read in the hub, one wake-up of each receiver;
- **liveness**: a connection the server closed raises :class:`ConnectionClosedError` (a
  ``can.CanOperationError``) on ``recv`` and ``send``, instead of reading empty forever;
- **cheap frames**: commands are formatted from a per-ID cache and received reads are split
  and parsed once (:class:`~dbc.link.wire.FrameParser`), never through a generic per-frame
  path; ``TCP_NODELAY`` is always on;
- a handshake that keeps frames arriving right behind ``< ok >`` instead of failing on them,
  the server's timestamps on received messages, ``fileno()`` for ``can.Notifier`` and
  ``select``.

Open it as any python-can interface::

    bus = can.Bus(interface="cdcsil", channel="cdc0", host="127.0.0.1", port=29536)

(``python -m can.logger -i cdcsil -c cdc0 --bus-kwargs host=127.0.0.1 port=29536`` works the
same way); every argument has the SIL hub's default.
"""

from __future__ import annotations

import logging
import select
import socket
import time
from typing import Any, Iterable, Optional

import can

from dbc.link import wire
from dbc.link.lograte import RateLimitedLog

log = logging.getLogger(__name__)

#: the SIL hub's (and socketcand's customary) address and the project's channel name
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 29536
DEFAULT_CHANNEL = "cdc0"
#: how long a refused connection is retried (the server may still be starting) [s]
CONNECT_TIMEOUT_S = 5.0
#: how long the server may take for each handshake answer [s]
HANDSHAKE_TIMEOUT_S = 5.0
#: bytes taken from the socket per read: a full burst of the hub in one call
RECV_BYTES = 65536

_QUICKACK = getattr(socket, "TCP_QUICKACK", None)


class ConnectionClosedError(can.CanOperationError, ConnectionError):
    """The server closed the connection (or it broke): every later ``recv``/``send`` raises too."""


class NoServerError(can.CanInitializationError, ConnectionError):
    """Nothing accepted a TCP connection at the address within ``connect_timeout_s``.

    :attr:`reason` is the last attempt's, e.g. ``"Connection refused"``.
    """

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


class SocketcandRawBus(can.BusABC):
    """A python-can bus on one channel of a socketcand server, in raw mode (see the module doc).

    Parameters
    ----------
    channel : str
        The server's CAN interface (the hub's channel), default ``cdc0``.
    host, port : str, int
        The server's address, default the SIL hub's ``127.0.0.1:29536``.
    can_filters : list, optional
        python-can filters, applied in software by :meth:`can.BusABC.recv`.
    connect_timeout_s : float
        Retry a refused connection this long (with back-off) before :class:`NoServerError`.
    tcp_tune : bool
        As python-can's ``socketcand`` option of that name: also set ``TCP_QUICKACK`` after
        each read (``TCP_NODELAY`` is always set). Accepted so one set of bus options serves
        both interfaces; on loopback it changes nothing measurable.

    Raises
    ------
    NoServerError
        Nothing listens at ``host:port``.
    can.CanInitializationError
        The server answered the handshake with something else than ``< hi >``/``< ok >``.
    """

    def __init__(self, channel: Any = DEFAULT_CHANNEL, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 can_filters: Optional[can.typechecking.CanFilters] = None, *,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S, tcp_tune: bool = False,
                 **kwargs: Any) -> None:
        channel = DEFAULT_CHANNEL if channel is None else str(channel)
        port = int(port)
        self.channel = channel
        self.channel_info = f"cdcsil: socketcand raw mode on {channel}@{host}:{port}"
        self.host, self.port = host, port
        self.tcp_tune = bool(tcp_tune) and _QUICKACK is not None
        #: server notices (error texts, unexpected elements) and unparseable elements seen
        self.notices = 0
        self.bad_elements = 0
        self._log = RateLimitedLog(log)
        self._parser = wire.FrameParser(channel)
        self._closed_by_server = False
        self._sock = _connect(host, port, float(connect_timeout_s))
        self._rlist = [self._sock]
        try:
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._handshake(channel)
        except BaseException:
            self._sock.close()
            raise
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    # -- handshake ---------------------------------------------------------------------------
    def _handshake(self, channel: str) -> None:
        self._expect(wire.HI)
        self._sock.sendall(wire.open_command(channel))
        self._expect(wire.OK)
        self._sock.sendall(wire.RAWMODE)
        self._expect(wire.OK)
        # frames that came in the same read as the last < ok > are the first received ones
        self._parser.take_buffered()
        if self._parser.notices:
            self._report_notices()

    def _expect(self, want: bytes) -> None:
        deadline = time.monotonic() + HANDSHAKE_TIMEOUT_S
        while True:
            got = self._parser.next_element()
            if got is not None:
                if got != want:
                    raise can.CanInitializationError(
                        f"socketcand server at {self.host}:{self.port}: expected {want.decode()}, "
                        f"got {got[:80].decode('ascii', 'replace')}")
                return
            left = deadline - time.monotonic()
            ready = select.select(self._rlist, (), (), left)[0] if left > 0 else []
            if not ready:
                raise can.CanInitializationError(
                    f"socketcand server at {self.host}:{self.port}: no {want.decode()} within "
                    f"{HANDSHAKE_TIMEOUT_S:g} s")
            chunk = self._sock.recv(RECV_BYTES)
            if not chunk:
                raise can.CanInitializationError(
                    f"socketcand server at {self.host}:{self.port} closed the connection before "
                    f"{want.decode()}")
            self._parser.buffer(chunk)

    # -- python-can's bus contract -------------------------------------------------------------
    def _recv_internal(self, timeout: Optional[float]) -> tuple[Optional[can.Message], bool]:
        messages = self._parser.messages
        if messages:
            return messages.popleft(), False
        if self._closed_by_server:
            raise ConnectionClosedError(f"socketcand server {self.host}:{self.port} closed the connection")
        try:
            ready = select.select(self._rlist, (), (), timeout)[0]
            if not ready:
                return None, False
            chunk = self._sock.recv(RECV_BYTES)
        except OSError as exc:
            self._closed_by_server = True
            raise ConnectionClosedError(f"socketcand connection {self.host}:{self.port}: {exc}") from exc
        if not chunk:
            self._closed_by_server = True
            raise ConnectionClosedError(f"socketcand server {self.host}:{self.port} closed the connection")
        if self.tcp_tune:
            self._sock.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
        parser = self._parser
        parser.feed(chunk)
        if parser.notices:
            self._report_notices()
        if messages:
            return messages.popleft(), False
        return None, False  # half an element: can.BusABC.recv waits on with the time left

    def send(self, msg: can.Message, timeout: Optional[float] = None) -> None:
        """Send one frame. ``timeout`` is ignored: the write blocks until the kernel takes it.

        Raises
        ------
        ConnectionClosedError
            The connection is closed or broke.
        dbc.link.wire.WireError
            A frame raw mode cannot carry (remote, CAN FD, bad ID); a ``can.CanOperationError``.
        """
        self._write(wire.send_command(msg))

    def send_many(self, msgs: Iterable[can.Message]) -> None:
        """Send frames in order in one TCP write (the frames of one cycle).

        All or nothing as far as this bus can tell: a frame raw mode cannot carry raises before
        anything is written.
        """
        self._write(b"".join([wire.send_command(m) for m in msgs]))

    def _write(self, data: bytes) -> None:
        if self._closed_by_server:
            raise ConnectionClosedError(f"socketcand server {self.host}:{self.port} closed the connection")
        try:
            self._sock.sendall(data)
        except OSError as exc:
            self._closed_by_server = True
            raise ConnectionClosedError(f"socketcand connection {self.host}:{self.port}: {exc}") from exc

    def fileno(self) -> int:
        """The TCP socket's descriptor (readable when frames have arrived)."""
        return self._sock.fileno()

    def shutdown(self) -> None:
        """Stop periodic tasks and close the connection; safe to call more than once."""
        super().shutdown()
        self._sock.close()

    # -- faults --------------------------------------------------------------------------------
    def _report_notices(self) -> None:
        parser = self._parser
        self.bad_elements = parser.bad_elements
        for text in parser.notices:
            self.notices += 1
            self._log.warning("notice", "%s: server sent %s", self.channel_info,
                              text.decode("ascii", "replace"))
        parser.notices.clear()


def _connect(host: str, port: int, timeout_s: float) -> socket.socket:
    """A TCP connection to ``host:port``, retrying a refused one (a server still starting)."""
    deadline = time.monotonic() + timeout_s
    delay_s = 0.01
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=max(timeout_s, 0.1))
        except OSError as exc:
            if time.monotonic() + delay_s > deadline:
                reason = exc.strerror or str(exc)
                raise NoServerError(f"no socketcand server at {host}:{port} ({reason})", reason) from None
            log.debug("connect to %s:%d: %s; retrying", host, port, exc)
            time.sleep(delay_s)
            delay_s = min(delay_s * 2, 0.2)
            continue
        sock.settimeout(None)
        return sock
