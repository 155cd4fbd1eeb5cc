"""An slcan (Lawicel) adapter emulated on a pseudo-terminal, its CAN side the SIL hub.

``python -m tools.adapters.slcan_pty [--link PATH] [--uart-baud BAUD] [bus options]``

The adapter's serial port is the slave side of a pty (``/dev/pts/N``, and ``--link PATH``, a
symlink that follows it across replugs, as udev's ``/dev/serial/by-id`` names do); its CAN
side is a python-can bus opened with the usual bus options (default: the SIL hub at
127.0.0.1:29536). A node opens it with python-can's own slcan interface::

    cdc-sil ecu -i slcan -c /dev/pts/N --bus-kwargs sleep_after_open=0

and its frames reach everyone on the hub, and theirs reach it (``sleep_after_open=0``: a
pty needs none of the 2 s python-can waits for a USB adapter to boot). The protocol is
:mod:`tools.adapters.lawicel`; the I/O here:

- **USB or UART**: by default the port carries what it is given, as a USB CDC adapter
  (CANable, CANUSB ...) does; ``--uart-baud 115200`` limits both directions to 11 520
  characters/s (8N1), as a serial-line adapter: this bus needs ~24 000 toward the host, so
  frames then wait in the adapter's receive buffer (``--rx-buffer-frames``) and overrun;
- **unplug and replug**: :meth:`SlcanPty.unplug` closes the pty (the host's next read or
  write fails: EIO, as a pulled USB cable), :meth:`SlcanPty.replug` opens a new one (a fresh
  power-up: channel closed, no bit rate) and points the link at it; SIGUSR1 toggles the two;
- stats (``--stats-file``): the device's counters, frames each way, plugs, the commands it
  received (the bit rate command among them).

In tests, :class:`SlcanPty` runs in a thread of the test (``start()`` / ``stop()``).
"""

from __future__ import annotations

import argparse
import collections
import os
import select
import sys
import threading
import time
import tty
from pathlib import Path
from typing import Callable

from tools.adapters.lawicel import LawicelDevice, WireFrame

#: frames the adapter holds for the host before the oldest is dropped (a CANUSB holds 32)
RX_BUFFER_FRAMES = 32
#: bytes one UART FIFO burst may carry at once
UART_FIFO_BYTES = 16
#: longest wait of the I/O loop [s]: how late an unplug request or a stop may be seen
POLL_S = 0.05
#: bytes taken from the pty per read
READ_BYTES = 4096


class SlcanPty:
    """An emulated slcan adapter on a pty (see the module doc).

    Parameters
    ----------
    open_wire : callable
        Returns the python-can bus of the adapter's CAN side (called again after a loss).
    link_path : path, optional
        A symlink kept pointing at the current pty.
    uart_baud : int, optional
        Limit both directions to ``uart_baud / 10`` characters per second (8N1); None: USB.
    rx_buffer_frames : int
        Frames held for the host (UART-limited) before overrun.
    bus_bitrate_bps : int
        Bit rate of the emulated CAN wire (the DBC's).
    clock : callable
        Monotonic clock [s].
    """

    def __init__(self, open_wire: Callable[[], object], *, link_path: str | os.PathLike | None = None,
                 uart_baud: int | None = None, rx_buffer_frames: int = RX_BUFFER_FRAMES,
                 bus_bitrate_bps: int | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        from dbc import BITRATE_BPS
        from dbc.link.link import BusLink

        if uart_baud is not None and uart_baud <= 0:
            raise ValueError(f"uart_baud must be > 0, got {uart_baud}")
        if rx_buffer_frames < 1:
            raise ValueError(f"rx_buffer_frames must be >= 1, got {rx_buffer_frames}")
        self.device = LawicelDevice(bus_bitrate_bps=bus_bitrate_bps or BITRATE_BPS)
        self.link_path = None if link_path is None else Path(link_path)
        self.uart_cps = None if uart_baud is None else uart_baud / 10.0
        self.rx_buffer_frames = rx_buffer_frames
        self._clock = clock
        self._wire = BusLink(open_wire(), reopen=open_wire)
        self._master = self._slave = None
        self.path: str | None = None
        self.plugs = 0
        self.unplugs = 0
        self.wire_refused = 0  # frames the host sent that the wire could not carry (remote frames)
        self.dropped_unplugged = 0  # frames on the wire while the cable was out
        self._replies: collections.deque[bytes] = collections.deque()
        self._frames: collections.deque[bytes] = collections.deque()
        self._partial = b""
        self._tokens_in = self._tokens_out = float(UART_FIFO_BYTES)
        self._t_tokens = clock()
        self._requests: collections.deque[str] = collections.deque()
        self._wake_r, self._wake_w = os.pipe()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = clock()
        self._plug()

    # -- plugging ------------------------------------------------------------------------
    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no CR/LF translation before the host sets the port up
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.path = os.ttyname(slave)
        self.device.reset()
        self._replies.clear()
        self._frames.clear()
        self._partial = b""
        self.plugs += 1
        if self.link_path is not None:
            tmp = self.link_path.with_name(f".{self.link_path.name}.{os.getpid()}")
            tmp.unlink(missing_ok=True)
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link_path)  # atomic: a host never sees the link missing

    def _unplug(self) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None
        self.unplugs += 1

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def unplug(self) -> None:
        """Pull the cable: the host's port fails from now on (thread-safe)."""
        self._request("unplug")

    def replug(self) -> None:
        """Plug it in again: a new pty, the link moved to it, the device fresh (thread-safe)."""
        self._request("replug")

    def _request(self, what: str) -> None:
        if self._thread is None or not self._thread.is_alive():
            self._apply(what)
            return
        self._requests.append(what)
        os.write(self._wake_w, b"x")

    def _apply(self, what: str) -> None:
        if what == "unplug" and self.plugged:
            self._unplug()
        elif what == "replug" and not self.plugged:
            self._plug()

    # -- the loop ------------------------------------------------------------------------
    def start(self) -> "SlcanPty":
        """Run the I/O loop in a thread until :meth:`stop`."""
        self._thread = threading.Thread(target=self.run, name="slcan-pty", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """End the loop, close the pty and the CAN side."""
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(5.0)
        if self.plugged:
            self._unplug()
        self._wire.shutdown()
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def run(self, stop: Callable[[], bool] | None = None) -> None:
        """The I/O loop (see the module doc); ends when :meth:`stop` is called or ``stop()`` is true."""
        while not self._stop.is_set() and not (stop is not None and stop()):
            while self._requests:
                self._apply(self._requests.popleft())
            self._refill()
            rlist = [self._wake_r]
            wire_fd = self._wire_fileno()
            if wire_fd is not None:
                rlist.append(wire_fd)
            wlist = []
            if self.plugged:
                if self._tokens_in >= 1.0:
                    rlist.append(self._master)
                if self._has_output() and self._tokens_out >= 1.0:
                    wlist.append(self._master)
            timeout = POLL_S if wire_fd is not None else 0.002
            if self.uart_cps is not None and self.plugged and (self._has_output() or self._tokens_in < 1.0):
                timeout = min(timeout, max(1.0 / self.uart_cps, 0.0005))
            try:
                ready_r, ready_w, _ = select.select(rlist, wlist, [], timeout)
            except (OSError, ValueError):  # an fd closed under us by an unplug: loop again
                continue
            if self._wake_r in ready_r:
                os.read(self._wake_r, 4096)
            if self.plugged and self._master in ready_r:
                self._from_host()
            self._from_wire()
            if self.plugged and (self._master in ready_w or (self._has_output() and self._tokens_out >= 1.0)):
                self._to_host()

    def _wire_fileno(self) -> int | None:
        fileno = getattr(self._wire.bus, "fileno", None)
        if self._wire.lost or fileno is None:
            return None
        try:
            return int(fileno())
        except (NotImplementedError, OSError, ValueError, TypeError):
            return None

    def _refill(self) -> None:
        now = self._clock()
        if self.uart_cps is None:
            self._tokens_in = self._tokens_out = float(READ_BYTES)
        else:
            add = (now - self._t_tokens) * self.uart_cps
            self._tokens_in = min(self._tokens_in + add, UART_FIFO_BYTES)
            self._tokens_out = min(self._tokens_out + add, UART_FIFO_BYTES)
        self._t_tokens = now

    def _has_output(self) -> bool:
        return bool(self._partial or self._replies or self._frames)

    def _from_host(self) -> None:
        from dbc.frame import Frame

        try:
            data = os.read(self._master, max(1, min(READ_BYTES, int(self._tokens_in))))
        except BlockingIOError:
            return
        except OSError:  # EIO: no process has the port open right now
            return
        if self.uart_cps is not None:
            self._tokens_in -= len(data)
        replies, frames = self.device.feed(data)
        if replies:
            self._replies.append(replies)
        out = []
        for f in frames:
            if f.is_remote_frame:  # socketcand raw mode carries data frames only
                self.wire_refused += 1
                continue
            out.append(Frame(f.can_id, f.data, f.is_extended_id))
        if out:
            self._wire.send(out)

    def _from_wire(self) -> None:
        t_ms = int((self._clock() - self._t0) * 1000.0)
        while True:
            msg = self._wire.recv(0.0)
            if msg is None:
                return
            if msg.is_error_frame or msg.is_fd:
                continue
            if not self.plugged:
                self.dropped_unplugged += 1
                continue
            line = self.device.receive(WireFrame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id,
                                                 msg.is_remote_frame, msg.dlc), t_ms)
            if line is None:
                continue
            if len(self._frames) >= self.rx_buffer_frames and self.uart_cps is not None:
                self._frames.popleft()  # the adapter's buffer is full: the oldest frame is lost
                self.device.overrun()
            self._frames.append(line)

    def _to_host(self) -> None:
        budget = int(self._tokens_out)
        while budget > 0 and self._has_output():
            if not self._partial:
                self._partial = self._replies.popleft() if self._replies else self._frames.popleft()
            chunk = self._partial[:budget]
            try:
                n = os.write(self._master, chunk)
            except BlockingIOError:  # the host is not reading: its pty buffer is full
                return
            except OSError:
                self._partial = b""
                return
            self._partial = self._partial[n:]
            budget -= n
            if self.uart_cps is not None:
                self._tokens_out -= n

    # -- report --------------------------------------------------------------------------
    def stats(self) -> dict:
        """The device's counters and commands, frames each way, plugs (JSON-serialisable)."""
        from dbc.link.stats import named_counts

        d = self.device
        return {"node": "slcan_pty", "path": self.path, "link": None if self.link_path is None else str(self.link_path),
                "uart_baud": None if self.uart_cps is None else round(self.uart_cps * 10),
                "bitrate_bps": d.bitrate_bps, "bus_bitrate_bps": d.bus_bitrate_bps, "open": d.is_open,
                "commands": list(d.commands), "counters": dict(d.counters), "plugs": self.plugs,
                "unplugs": self.unplugs, "wire_refused": self.wire_refused, "dropped_unplugged": self.dropped_unplugged,
                "to_wire": named_counts(self._wire.sent), "wire_send_errors": self._wire.errors,
                "wire_events": self._wire.events}


# -- the command --------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dbc.link.options import add_bus_arguments

    parser.add_argument("--link", metavar="PATH", help="keep a symlink at PATH pointing at the current pty")
    parser.add_argument("--uart-baud", type=int, metavar="BAUD",
                        help="limit the port to BAUD/10 characters/s each way, as a UART adapter "
                             "(default: unlimited, as a USB adapter)")
    parser.add_argument("--rx-buffer-frames", type=int, default=RX_BUFFER_FRAMES, metavar="N",
                        help=f"frames the adapter holds for the host before it overruns (default {RX_BUFFER_FRAMES})")
    parser.add_argument("--ready-file", metavar="FILE", help="write the pty's path here once it is ready")
    parser.add_argument("--stats-file", metavar="FILE", help="write the stats JSON here at the end")
    add_bus_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import signal

    from dbc.link.options import open_bus, reopener
    from dbc.link.stats import emit_stats
    from dbc.link.stop import StopFlag

    reopen = reopener(args)
    first = [open_bus(args)]

    def open_wire():
        return first.pop() if first else reopen()

    dev = SlcanPty(open_wire, link_path=args.link, uart_baud=args.uart_baud,
                   rx_buffer_frames=args.rx_buffer_frames)
    stop = StopFlag().install()
    toggles = collections.deque()
    if hasattr(signal, "SIGUSR1"):
        signal.signal(signal.SIGUSR1, lambda *_: toggles.append(1))
    where = dev.path + (f" (link {args.link})" if args.link else "")
    if args.ready_file:
        tmp = f"{args.ready_file}.tmp{os.getpid()}"
        Path(tmp).write_text((args.link or dev.path) + "\n", encoding="utf-8")
        os.replace(tmp, args.ready_file)
    print(f"slcan: ready on {where}; open it with -i slcan -c {args.link or dev.path} "
          "--bus-kwargs sleep_after_open=0", file=sys.stderr, flush=True)

    def stopped() -> bool:
        while toggles:
            toggles.popleft()
            (dev._unplug if dev.plugged else dev._plug)()
            print(f"slcan: {'plugged in on ' + dev.path if dev.plugged else 'unplugged'}", file=sys.stderr,
                  flush=True)
        return bool(stop)

    try:
        dev.run(stop=stopped)
    finally:
        stats = dev.stats()
        dev.stop()
        stop.restore()
    emit_stats(stats, args.stats_file)
    return 0


def main(argv=None) -> int:
    from tools.errors import module_main

    return module_main(argv, prog="python -m tools.adapters.slcan_pty",
                       description="an slcan (Lawicel) adapter emulated on a pseudo-terminal, bridged to a bus "
                                   "(the SIL hub by default)",
                       add_arguments=add_arguments, run=run, name="slcan")


if __name__ == "__main__":
    sys.exit(main())
