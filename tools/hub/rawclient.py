"""A minimal socketcand raw-mode client on a plain socket, for tests and the benchmark.

It does what python-can's client does on the wire but without its per-frame parsing, so the
benchmark can tell the hub's share of a round trip from the client's, and tests can send
exactly the bytes they mean (half commands, garbage) and read exactly what the hub wrote.
"""

from __future__ import annotations

import socket
import time


class RawClient:
    """A blocking TCP connection to a socketcand server, with a byte buffer for replies."""

    def __init__(self, host: str, port: int, *, timeout_s: float = 5.0, rcvbuf: int | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf is not None:  # before connect, so the window is small from the start
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(timeout_s)
        self.sock.connect((host, port))
        self.buf = b""

    def handshake(self, channel: str = "cdc0") -> "RawClient":
        """``< hi >``, open the channel, enter raw mode; raises AssertionError on a wrong reply."""
        for expect, cmd in ((b"< hi >", f"< open {channel} >".encode()), (b"< ok >", b"< rawmode >"),
                            (b"< ok >", None)):
            got = self.read_element()
            if got != expect:
                raise AssertionError(f"expected {expect!r}, got {got!r}")
            if cmd is not None:
                self.sock.sendall(cmd)
        return self

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def send_frame(self, can_id: int, data: bytes, *, extended: bool = False) -> None:
        ident = f"{can_id:08X}" if extended else f"{can_id:03X}"
        body = " ".join(f"{b:x}" for b in data)
        self.sock.sendall(f"< send {ident} {len(data)} {body} >".encode())

    def read_element(self, timeout_s: float | None = None) -> bytes:
        """The next ``< ... >`` element; raises TimeoutError, or ConnectionError on EOF."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            end = self.buf.find(b">")
            if end >= 0:
                start = max(self.buf.find(b"<", 0, end), 0)
                element, self.buf = self.buf[start:end + 1], self.buf[end + 1:]
                return element
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError("no complete element")
                self.sock.settimeout(left)
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("server closed the connection")
            self.buf += chunk

    def read_elements(self, n: int, timeout_s: float = 5.0) -> list[bytes]:
        deadline = time.monotonic() + timeout_s
        return [self.read_element(max(1e-3, deadline - time.monotonic())) for _ in range(n)]

    def read_all_until_closed(self, timeout_s: float = 5.0) -> bytes:
        """Everything the server writes until it closes the connection."""
        self.sock.settimeout(timeout_s)
        data = self.buf
        while True:
            try:
                chunk = self.sock.recv(65536)
            except ConnectionResetError:
                break
            if not chunk:
                break
            data += chunk
        self.buf = b""
        return data

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> "RawClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
