"""The machine's own floor under the hub's round trip: plain TCP through a plain relay.

``cdc-sil bench sil`` measures the nodes' round trip through the SIL hub (python-can's
``cdcsil`` bus at both ends, the hub between). This module measures the same topology with
nothing of ours in it: a client, a relay process and an echo process on loopback TCP with
``TCP_NODELAY``, each hop a blocking ``recv`` and one ``sendall`` of a socketcand-sized
element. What the hub's round trip costs above this is our Python (framing, parsing,
``can.Message``, python-can's ``recv``), not the kernel's wake-ups; the two are printed side
by side from the same run, so the ratio holds on a loaded machine too.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time

#: one socketcand raw-mode frame element, the size the nodes exchange
ELEMENT = b"< frame 110 1.000000 0011223344556677 >"

# relay: accepts the client, connects to the echo, forwards each read both ways in turn
_RELAY = r"""
import socket, sys
def nodelay(s):
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s
ls = socket.socket(); ls.bind(("127.0.0.1", 0)); ls.listen(1)
print(ls.getsockname()[1], flush=True)
echo = nodelay(socket.create_connection(("127.0.0.1", int(sys.argv[1]))))
c, _ = ls.accept(); nodelay(c); ls.close()
while True:
    d = c.recv(4096)
    if not d:
        break
    echo.sendall(d)
    c.sendall(echo.recv(4096))
echo.close(); c.close()
"""

# echo: accepts the relay, answers each read with what it read
_ECHO = r"""
import socket
ls = socket.socket(); ls.bind(("127.0.0.1", 0)); ls.listen(1)
print(ls.getsockname()[1], flush=True)
c, _ = ls.accept(); c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1); ls.close()
while True:
    d = c.recv(4096)
    if not d:
        break
    c.sendall(d)
c.close()
"""


def relay_round_trip(n: int = 2000, warmup: int = 50, timeout_s: float = 30.0) -> dict:
    """Round trip [us] client -> relay -> echo -> relay -> client over loopback TCP.

    Returns ``{"p50_us", "p99_us", "mean_us"}`` over ``n`` round trips after ``warmup``.
    Both helper processes are stopped before it returns, also on error.
    """
    procs: list[subprocess.Popen] = []
    try:
        echo = subprocess.Popen([sys.executable, "-I", "-c", _ECHO], stdout=subprocess.PIPE, text=True)
        procs.append(echo)
        echo_port = int(echo.stdout.readline())
        relay = subprocess.Popen([sys.executable, "-I", "-c", _RELAY, str(echo_port)], stdout=subprocess.PIPE,
                                 text=True)
        procs.append(relay)
        port = int(relay.stdout.readline())
        s = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        lat = []
        perf = time.perf_counter
        for k in range(n + warmup):
            t0 = perf()
            s.sendall(ELEMENT)
            got = 0
            while got < len(ELEMENT):
                d = s.recv(4096)
                if not d:
                    raise RuntimeError("the relay closed the connection")
                got += len(d)
            if k >= warmup:
                lat.append((perf() - t0) * 1e6)
        s.close()
    finally:
        for p in procs:
            p.kill()
            p.wait()
    lat.sort()
    return {"p50_us": round(lat[len(lat) // 2], 1), "p99_us": round(lat[int(len(lat) * 0.99)], 1),
            "mean_us": round(sum(lat) / len(lat), 1)}


def parse_cost_us(n: int = 20000) -> dict:
    """CPU [us] per frame of the nodes' bus on each side of a hop: formatting a send command
    (:func:`dbc.link.wire.send_command`) and parsing a received element into a ``can.Message``
    (:class:`dbc.link.wire.FrameParser`), and the ``can.Message`` constructor alone."""
    import can

    from dbc.link import wire

    msg = can.Message(arbitration_id=0x110, data=bytes(range(8)), is_extended_id=False)
    cpu = time.process_time
    t0 = cpu()
    for _ in range(n):
        wire.send_command(msg)
    t1 = cpu()
    parser = wire.FrameParser("cdc0")
    for _ in range(n):
        parser.feed(ELEMENT)
        parser.messages.popleft()
    t2 = cpu()
    for _ in range(n):
        can.Message(arbitration_id=0x110, data=b"\x00\x11\x22\x33\x44\x55\x66\x77", is_extended_id=False)
    t3 = cpu()
    return {"format_us": round((t1 - t0) / n * 1e6, 2), "parse_us": round((t2 - t1) / n * 1e6, 2),
            "message_us": round((t3 - t2) / n * 1e6, 2)}
