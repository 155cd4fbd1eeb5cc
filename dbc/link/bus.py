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
  ``select``;
- a **hostile server costs nothing but its bytes**: a malformed or oversized element is
  counted (:attr:`SocketcandRawBus.bad_elements`) and skipped, never a reason to drop the
  connection, and every buffer is bounded (:class:`~dbc.link.wire.FrameParser`);
- a **lossless close**: :meth:`~SocketcandRawBus.shutdown` half-closes, reads until the server
  closes too, then closes. Closing a TCP socket with unread data in it makes the kernel reset
  the connection and throw away what it had not sent yet (the last frames of a sender that
  is also sent frames it never reads, such as ``python -m can.player``);
- the SIL hub's **reserved slots**: with ``token_file`` (or ``token``) it presents the hub's
  token first (``< auth TOKEN >``, :func:`~dbc.link.wire.auth_command`), so silent or
  flooding connections can never lock it out of the hub ``cdc-sil run`` started for it.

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
#: how long :meth:`SocketcandRawBus.shutdown` waits for the server to close after our
#: half-close (it has then read everything we sent) [s]
CLOSE_TIMEOUT_S = 2.0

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
    token_file : str or path, optional
        A file holding the SIL hub's token (``cdc-sil bus --token-file``; ``cdc-sil run``
        writes one for its own hub and children). The bus presents it before the handshake
        and gets one of the hub's reserved slots. Only for a hub started with that file.
    token : str, optional
        The token itself (in-process use; on a command line it would be visible to every
        local user, a file is not).

    Raises
    ------
    NoServerError
        Nothing listens at ``host:port``.
    can.CanInitializationError
        The server answered the handshake with something else than ``< hi >``/``< ok >``
        (its ``< error ... >`` text is in the message), sent more than
        :data:`~dbc.link.wire.MAX_ELEMENT_BYTES` without an element, or the token file is
        unreadable.
    """

    def __init__(self, channel: Any = DEFAULT_CHANNEL, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 can_filters: Optional[can.typechecking.CanFilters] = None, *,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S, tcp_tune: bool = False,
                 token: Optional[str] = None, token_file: Any = None, **kwargs: Any) -> None:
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
        self._closed_by_server = False
        self._shut = False
        deadline = time.monotonic() + float(connect_timeout_s)
        delay_s = 0.01
        while True:
            # read each time: a restarted hub may have written a new token
            self._auth = _auth_command(token, token_file)
            self._parser = wire.FrameParser(channel)
            self._sock = _connect(host, port, max(deadline - time.monotonic(), 0.0))
            self._rlist = [self._sock]
            try:
                self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._handshake(channel)
                break
            except _TryAgain as exc:  # the server gave our handshake slot to a newer connection
                self._sock.close()
                if time.monotonic() + delay_s > deadline:
                    raise can.CanInitializationError(
                        f"socketcand server at {host}:{port}: {exc} (for {connect_timeout_s:g} s)") from None
                log.debug("handshake with %s:%d: %s; retrying", host, port, exc)
                time.sleep(delay_s)
                delay_s = min(delay_s * 2, 0.2)
            except BaseException:
                self._sock.close()
                raise
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    # -- handshake ---------------------------------------------------------------------------
    def _handshake(self, channel: str) -> None:
        if self._auth is not None:  # first, before < hi >: the hub reads it as it accepts us
            self._sock.sendall(self._auth)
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
        where = f"socketcand server at {self.host}:{self.port}"
        while True:
            got = self._parser.next_element()
            if got is not None:
                if got != want:
                    if got.startswith(wire.ERROR) and wire.TRY_AGAIN in got:
                        raise _TryAgain(got.decode("ascii", "replace"))
                    raise can.CanInitializationError(
                        f"{where}: expected {want.decode()}, got {got[:80].decode('ascii', 'replace')}")
                return
            if self._parser.buffered() > wire.MAX_ELEMENT_BYTES:
                raise can.CanInitializationError(
                    f"{where}: sent {self._parser.buffered()} bytes without an element end while "
                    f"{want.decode()} was expected")
            left = deadline - time.monotonic()
            ready = select.select(self._rlist, (), (), left)[0] if left > 0 else []
            if not ready:
                raise can.CanInitializationError(f"{where}: no {want.decode()} within {HANDSHAKE_TIMEOUT_S:g} s")
            try:
                chunk = self._sock.recv(RECV_BYTES)
            except ConnectionResetError:
                chunk = b""
            if not chunk:
                if want == wire.HI:  # closed before a word: a full handshake queue, or dropped
                    raise _TryAgain(f"closed the connection before {want.decode()}")
                raise can.CanInitializationError(f"{where} closed the connection before {want.decode()}")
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
        """Stop periodic tasks and close the connection without losing what was sent.

        Half-closes (the server reads everything, then our end), discards what the server
        still sends until it closes too (at most :data:`CLOSE_TIMEOUT_S`), then closes: a
        socket closed with unread data in it would reset the connection and lose the frames
        the kernel had not sent yet. Safe to call more than once.
        """
        super().shutdown()
        if self._shut:
            return
        self._shut = True
        sock = self._sock
        if not self._closed_by_server:
            try:
                sock.shutdown(socket.SHUT_WR)
                deadline = time.monotonic() + CLOSE_TIMEOUT_S
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0 or not select.select(self._rlist, (), (), left)[0]:
                        break
                    if not sock.recv(RECV_BYTES):
                        break
            except OSError:
                pass
        sock.close()

    # -- faults --------------------------------------------------------------------------------
    def _report_notices(self) -> None:
        parser = self._parser
        self.bad_elements = parser.bad_elements
        for text in parser.notices:
            self.notices += 1
            self._log.warning("notice", "%s: server sent %s", self.channel_info,
                              text.decode("ascii", "replace"))
        parser.notices.clear()


class _TryAgain(Exception):
    """The server closed our handshake before a word, or told us to try again."""


def _auth_command(token: Optional[str], token_file: Any) -> Optional[bytes]:
    """``< auth TOKEN >`` from the token or the token file, or None without either."""
    if token_file is not None:
        try:
            with open(token_file, encoding="ascii") as fh:
                token = fh.read(256).strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise can.CanInitializationError(f"cannot read the hub token file {token_file}: {exc}") from None
    if token is None:
        return None
    try:
        return wire.auth_command(str(token))
    except ValueError as exc:
        raise can.CanInitializationError(f"hub token{f' in {token_file}' if token_file else ''}: {exc}") from None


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
