"""The slcan (Lawicel CAN232/CANUSB) protocol of one emulated adapter, without I/O.

The host sends ASCII commands ended by ``\\r``; the adapter answers ``\\r`` (OK) or ``\\a``
(BELL: error) and sends received frames as lines. What python-can's ``slcan`` interface uses
and what this adapter does with it:

=================  ===========================================================================
``Sn``             bit rate n = 0..8 (10k, 20k, 50k, 100k, 125k, 250k, 500k, 800k, 1M; ``S6`` is
                   500 kbit/s), only while the channel is closed
``sXXYY``          bit rate from SJA1000 BTR0/BTR1 at the 8 MHz clock python-can assumes
``O`` / ``L``      open the channel (``L``: listen only, no transmit, no acknowledge)
``C``              close it
``tiiildd..``      transmit an 11-bit frame (``T`` + 8 hex digits: 29-bit; ``r``/``R``: remote)
``V``, ``v``,      hardware/software version, serial number, status flags (bus error, overrun)
``N``, ``F``
``Zn``             time stamps on received frames off/on (4 hex digits, ms mod 60000)
``Mxxxxxxxx``,     acceptance code and mask: accepted, no filtering
``mxxxxxxxx``
=================  ===========================================================================

A transmit is answered ``z\\r`` (``Z\\r`` for 29-bit), as CANUSB adapters do; python-can
reads both as OK. The emulated CAN wire runs at ``bus_bitrate_bps``: with another bit rate
set (or none, then ``O`` is refused) nothing gets through either way, as on a real bus,
and every frame that would have is counted in ``bit_errors`` (status flag: bus error).
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: ``Sn`` codes of the Lawicel protocol [bit/s]
S_BITRATES = {0: 10_000, 1: 20_000, 2: 50_000, 3: 100_000, 4: 125_000, 5: 250_000, 6: 500_000,
              7: 800_000, 8: 1_000_000}
OK = b"\r"
ERROR = b"\a"
#: commands kept in :attr:`LawicelDevice.commands` (the rest are only counted)
MAX_COMMANDS_KEPT = 200
#: bytes of one command without its ``\r`` beyond which the line is garbage
MAX_LINE_BYTES = 64
#: status flag bits of the ``F`` reply
FLAG_DATA_OVERRUN = 1 << 3
FLAG_BUS_ERROR = 1 << 7


@dataclass(frozen=True)
class WireFrame:
    """A frame on the emulated CAN wire."""

    can_id: int
    data: bytes
    is_extended_id: bool = False
    is_remote_frame: bool = False
    dlc: int | None = None

    @property
    def length(self) -> int:
        return len(self.data) if self.dlc is None else self.dlc


@dataclass
class LawicelDevice:
    """One slcan adapter's state machine (see the module doc).

    Parameters
    ----------
    bus_bitrate_bps : int
        The bit rate of the CAN wire the adapter is plugged into.
    hw_version, sw_version : str
        Two digits each, the answer to ``V``.
    serial_number : str
        Four characters, the answer to ``N``.
    """

    bus_bitrate_bps: int = 500_000
    hw_version: str = "10"
    sw_version: str = "13"
    serial_number: str = "EMU1"
    bitrate_bps: int | None = None
    is_open: bool = False
    listen_only: bool = False
    timestamps: bool = False
    flags: int = 0
    #: every command but the frames, in order (the first :data:`MAX_COMMANDS_KEPT`)
    commands: list[str] = field(default_factory=list)
    counters: dict[str, int] = field(default_factory=lambda: {
        "commands": 0, "errors": 0, "frames_from_host": 0, "frames_to_host": 0, "bit_errors": 0,
        "dropped_closed": 0, "garbage_bytes": 0})
    _line: bytearray = field(default_factory=bytearray, repr=False)

    # -- host side ---------------------------------------------------------------------
    def feed(self, data: bytes) -> tuple[bytes, list[WireFrame]]:
        """Bytes from the host -> (replies for the host, frames to put on the wire)."""
        replies = bytearray()
        frames: list[WireFrame] = []
        for b in data:
            if b == 0x0D:  # \r ends a command
                line, self._line = bytes(self._line), bytearray()
                if line:
                    reply, frame = self._command(line.decode("ascii", "replace"))
                    replies += reply
                    if frame is not None:
                        frames.append(frame)
            elif b == 0x0A:  # a \n some terminals add: not part of the protocol, ignored
                continue
            elif len(self._line) >= MAX_LINE_BYTES:
                self.counters["garbage_bytes"] += 1
            else:
                self._line.append(b)
        return bytes(replies), frames

    def _command(self, cmd: str) -> tuple[bytes, WireFrame | None]:
        c = self.counters
        c["commands"] += 1
        if cmd[0] not in "tTrR" and len(self.commands) < MAX_COMMANDS_KEPT:  # frames are counted, not kept
            self.commands.append(cmd)
        try:
            reply, frame = self._dispatch(cmd)
        except (ValueError, IndexError):
            reply, frame = ERROR, None
        if reply == ERROR:
            c["errors"] += 1
        return reply, frame

    def _dispatch(self, cmd: str) -> tuple[bytes, WireFrame | None]:
        op, arg = cmd[0], cmd[1:]
        if op == "S" and len(arg) == 1 and not self.is_open:
            n = int(arg)
            if n not in S_BITRATES:
                return ERROR, None
            self.bitrate_bps = S_BITRATES[n]
            return OK, None
        if op == "s" and len(arg) == 4 and not self.is_open:
            import can

            self.bitrate_bps = int(can.BitTiming.from_registers(
                f_clock=8_000_000, btr0=int(arg[:2], 16), btr1=int(arg[2:], 16)).bitrate)
            return OK, None
        if op in "OL" and not arg:
            if self.is_open or self.bitrate_bps is None:
                return ERROR, None
            self.is_open, self.listen_only = True, op == "L"
            return OK, None
        if op == "C" and not arg:
            self.is_open = self.listen_only = False
            return OK, None
        if op in "tTrR":
            return self._transmit(op, arg)
        if op == "V" and not arg:
            return f"V{self.hw_version}{self.sw_version}\r".encode(), None
        if op == "v" and not arg:
            return f"v{self.sw_version}{self.hw_version}\r".encode(), None
        if op == "N" and not arg:
            return f"N{self.serial_number}\r".encode(), None
        if op == "F" and not arg:
            flags, self.flags = self.flags, 0  # reading the flags clears them, as on the SJA1000
            return f"F{flags:02X}\r".encode(), None
        if op == "Z" and arg in ("0", "1") and not self.is_open:
            self.timestamps = arg == "1"
            return OK, None
        if op in "Mm" and len(arg) == 8:
            int(arg, 16)
            return OK, None
        return ERROR, None

    def _transmit(self, op: str, arg: str) -> tuple[bytes, WireFrame | None]:
        extended = op in "TR"
        n_id = 8 if extended else 3
        can_id = int(arg[:n_id], 16)
        dlc = int(arg[n_id])
        if dlc > 8 or can_id > (0x1FFFFFFF if extended else 0x7FF):
            return ERROR, None
        remote = op in "rR"
        hexdata = arg[n_id + 1:]
        if remote:
            if hexdata:
                return ERROR, None
            data = b""
        else:
            if len(hexdata) != 2 * dlc:
                return ERROR, None
            data = bytes.fromhex(hexdata)
        if not self.is_open or self.listen_only:
            return ERROR, None
        ack = b"Z\r" if extended else b"z\r"
        if self.bitrate_bps != self.bus_bitrate_bps:  # nobody on the wire can read it
            self.counters["bit_errors"] += 1
            self.flags |= FLAG_BUS_ERROR
            return ack, None
        self.counters["frames_from_host"] += 1
        return ack, WireFrame(can_id, data, extended, remote, dlc if remote else None)

    # -- wire side ---------------------------------------------------------------------
    def receive(self, frame: WireFrame, t_ms: int = 0) -> bytes | None:
        """A frame on the wire -> the line for the host, or None (closed channel, bit rate off)."""
        if not self.is_open:
            self.counters["dropped_closed"] += 1
            return None
        if self.bitrate_bps != self.bus_bitrate_bps:
            self.counters["bit_errors"] += 1
            self.flags |= FLAG_BUS_ERROR
            return None
        if frame.is_extended_id:
            head = ("R" if frame.is_remote_frame else "T") + f"{frame.can_id:08X}"
        else:
            head = ("r" if frame.is_remote_frame else "t") + f"{frame.can_id:03X}"
        line = f"{head}{frame.length}" + ("" if frame.is_remote_frame else frame.data.hex().upper())
        if self.timestamps:
            line += f"{t_ms % 60000:04X}"
        self.counters["frames_to_host"] += 1
        return line.encode("ascii") + b"\r"

    def overrun(self) -> None:
        """The adapter's receive buffer overflowed: a frame for the host was lost."""
        self.counters["overruns"] = self.counters.get("overruns", 0) + 1
        self.flags |= FLAG_DATA_OVERRUN

    def reset(self) -> None:
        """Power cycle (unplug and plug in again): closed, no bit rate, no pending input."""
        self.bitrate_bps = None
        self.is_open = self.listen_only = self.timestamps = False
        self.flags = 0
        self._line = bytearray()
