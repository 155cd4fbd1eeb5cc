"""``SlcanBus``: slcan (Lawicel) adapters read in blocks (python-can interface ``cdcsil_slcan``).

python-can's own ``slcan`` interface takes the serial port one byte per read call (a select
and a read per byte, ~180 us of CPU per frame here), so the ~24 000 characters per second
this bus sends toward an ECU cost it most of a core and it falls behind in realtime. This
bus speaks the same protocol on the same pyserial port but reads whatever is waiting in one
call and splits it into lines, and writes the frames of one cycle in one write
(:meth:`SlcanBus.send_many`): ~10 us per frame. Open it as any python-can interface::

    cdc-sil ecu -i cdcsil_slcan -c /dev/ttyACM0 --mode realtime
    bus = can.Bus(interface="cdcsil_slcan", channel="/dev/ttyACM0", bitrate=500000)

Its options are python-can slcan's (``channel`` with an optional ``@BAUD``, ``tty_baudrate``,
``bitrate`` or a ``timing`` at 8 MHz, ``sleep_after_open``, ``rtscts``, ``listen_only``).
Classic CAN only (FD lines are counted in :attr:`SlcanBus.skipped`); a ``\\a`` (BELL) reply,
the adapter refusing a command, is counted in :attr:`SlcanBus.refused`. A port that fails
(EIO: the adapter was unplugged) raises ``can.CanOperationError`` on ``recv`` and ``send``.
"""

from __future__ import annotations

import select
import time
from typing import Any, Iterable, Optional

import can

#: ``Sn`` codes (python-can slcan's table, so both interfaces set an adapter alike) [bit/s]
BITRATE_CODES = {10_000: "S0", 20_000: "S1", 50_000: "S2", 100_000: "S3", 125_000: "S4", 250_000: "S5",
                 500_000: "S6", 750_000: "S7", 1_000_000: "S8", 83_300: "S9"}
#: the clock the SJA1000 BTR registers of the ``s`` command are given for [Hz]
BTR_CLOCK_HZ = 8_000_000
#: bytes taken from the port per read
READ_BYTES = 65536
#: a line longer than this without its terminator is garbage (a classic frame is 27 bytes)
MAX_LINE_BYTES = 64


class SlcanBus(can.BusABC):
    """An slcan adapter on a serial port, read in blocks (see the module doc).

    Raises
    ------
    can.CanInterfaceNotImplementedError
        pyserial is not installed.
    can.CanInitializationError
        The port cannot be opened, or the bit rate is not one slcan can set.
    """

    def __init__(self, channel: str, tty_baudrate: int = 115200, bitrate: Optional[int] = None,
                 timing: Optional[can.BitTiming] = None, sleep_after_open: float = 2.0, rtscts: bool = False,
                 listen_only: bool = False, can_filters: Optional[can.typechecking.CanFilters] = None,
                 **kwargs: Any) -> None:
        try:
            import serial
        except ImportError:
            raise can.CanInterfaceNotImplementedError("the serial module (pyserial) is not installed") from None
        if not channel:
            raise can.CanInitializationError("slcan needs a serial port as its channel (e.g. /dev/ttyACM0)")
        if "@" in str(channel):
            channel, baud = str(channel).rsplit("@", 1)
            tty_baudrate = int(baud)
        setup = self._setup_commands(bitrate, timing, listen_only)
        try:
            self._port = serial.serial_for_url(channel, baudrate=tty_baudrate, rtscts=rtscts, timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise can.CanInitializationError(f"cannot open serial port {channel}: {exc}") from exc
        self._serial_error = serial.SerialException
        try:
            self._fd: int | None = self._port.fileno()
        except Exception:  # not a POSIX port (Windows COM): pyserial's own reads
            self._fd = None
        self.channel = str(channel)
        self.channel_info = f"slcan (block reads) on {channel}"
        self._buffer = bytearray()
        self._lines: list[bytes] = []
        #: replies ``\\a``: the adapter refused a command
        self.refused = 0
        #: lines that are no classic frame and no reply (FD frames, garbage)
        self.skipped = 0
        try:
            time.sleep(sleep_after_open)
            self._write(b"".join(c + b"\r" for c in setup))
        except BaseException:
            self._port.close()
            raise
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    @staticmethod
    def _setup_commands(bitrate: Optional[int], timing: Optional[can.BitTiming],
                        listen_only: bool) -> list[bytes]:
        cmds = [b"C"]
        if timing is not None:
            if not isinstance(timing, can.BitTiming) or timing.f_clock != BTR_CLOCK_HZ:
                raise can.CanInitializationError(f"slcan takes a classic BitTiming with f_clock={BTR_CLOCK_HZ}")
            cmds.append(b"s%02X%02X" % (timing.btr0, timing.btr1))
        elif bitrate is not None:
            code = BITRATE_CODES.get(int(bitrate))
            if code is None:
                raise can.CanInitializationError(
                    f"slcan cannot set {bitrate} bit/s (one of {', '.join(map(str, sorted(BITRATE_CODES)))})")
            cmds.append(code.encode())
        cmds.append(b"L" if listen_only else b"O")
        return cmds

    # -- reading -------------------------------------------------------------------------
    def _fill(self, timeout: Optional[float]) -> bool:
        """Read what the port has (waiting up to ``timeout`` for the first byte); False if nothing."""
        try:
            if self._fd is not None:
                if not select.select([self._fd], [], [], timeout)[0]:
                    return False
                import os

                data = os.read(self._fd, READ_BYTES)
                if not data:  # readable and empty: the device is gone (hang-up)
                    raise can.CanOperationError(f"{self.channel_info}: the port was closed (adapter unplugged?)")
            else:
                self._port.timeout = timeout
                data = self._port.read(max(1, self._port.in_waiting))
                if not data:
                    return False
        except OSError as exc:
            raise can.CanOperationError(f"{self.channel_info}: read failed: {exc}") from exc
        except self._serial_error as exc:
            raise can.CanOperationError(f"{self.channel_info}: read failed: {exc}") from exc
        buf = self._buffer
        buf += data
        if b"\a" in data:
            self.refused += buf.count(b"\a")
            buf[:] = buf.replace(b"\a", b"\r")
        parts = bytes(buf).split(b"\r")
        rest = parts.pop()
        if len(rest) > MAX_LINE_BYTES:
            self.skipped += 1
            rest = b""
        buf[:] = rest
        self._lines.extend(p for p in parts if p)
        return True

    def _recv_internal(self, timeout: Optional[float]) -> tuple[Optional[can.Message], bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            while self._lines:
                msg = self._parse(self._lines.pop(0))
                if msg is not None:
                    return msg, False
            left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            if not self._fill(left) and left is not None and left <= 0.0:
                return None, False

    def _parse(self, line: bytes) -> can.Message | None:
        kind = line[:1]
        try:
            if kind in (b"t", b"r"):
                can_id, dlc, ext = int(line[1:4], 16), int(line[4:5]), False
                head = 5
            elif kind in (b"T", b"R"):
                can_id, dlc, ext = int(line[1:9], 16), int(line[9:10]), True
                head = 10
            else:  # z/Z acks of our transmits, version replies, FD frames: not frames here
                if kind not in (b"z", b"Z"):
                    self.skipped += 1
                return None
            remote = kind in (b"r", b"R")
            data = b"" if remote else bytes.fromhex(line[head:head + 2 * dlc].decode("ascii"))
            if dlc > 8 or (not remote and len(data) != dlc):
                raise ValueError("bad length")
        except ValueError:
            self.skipped += 1
            return None
        return can.Message(timestamp=time.time(), arbitration_id=can_id, is_extended_id=ext,
                           is_remote_frame=remote, dlc=dlc, data=data, channel=self.channel, is_rx=True)

    # -- writing -------------------------------------------------------------------------
    @staticmethod
    def _line(msg: can.Message) -> bytes:
        if msg.is_fd:
            raise can.CanOperationError("slcan here carries classic CAN frames only")
        if msg.is_extended_id:
            head = (b"R" if msg.is_remote_frame else b"T") + b"%08X" % msg.arbitration_id
        else:
            head = (b"r" if msg.is_remote_frame else b"t") + b"%03X" % msg.arbitration_id
        if msg.is_remote_frame:
            return head + b"%d\r" % msg.dlc
        data = bytes(msg.data[:msg.dlc])
        return head + b"%d" % len(data) + data.hex().upper().encode("ascii") + b"\r"

    def _write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except (OSError, self._serial_error) as exc:
            raise can.CanOperationError(f"{self.channel_info}: write failed: {exc}") from exc

    def send(self, msg: can.Message, timeout: Optional[float] = None) -> None:
        """Send one frame (``timeout`` is ignored: the write blocks until the port takes it)."""
        self._write(self._line(msg))

    def send_many(self, msgs: Iterable[can.Message]) -> None:
        """Send frames in order in one write (the frames of one cycle)."""
        self._write(b"".join(self._line(m) for m in msgs))

    def fileno(self) -> int:
        if self._fd is None:
            raise NotImplementedError("this serial port has no file descriptor")
        return self._fd

    def shutdown(self) -> None:
        """Close the channel and the port; a port already gone is not an error here."""
        super().shutdown()
        try:
            self._port.write(b"C\r")
        except Exception:  # the adapter may be unplugged: closing it is all that is left
            pass
        try:
            self._port.close()
        except Exception:
            pass
