"""ISO 15765-2 (ISO-TP) transport of the ECU, pure: CAN payloads in, CAN payloads out, ``t_ns`` in.

One :class:`IsoTpChannel` per address pair (the physical request/response IDs); classic
CAN, 8-byte frames padded with :data:`PADDING_BYTE`, normal (11-bit) addressing. It is the
model a C port would match: a fixed receive buffer (:attr:`IsoTpConfig.rx_buffer_bytes`), one message
in each direction at a time, and the timers of the standard taken from ``t_ns``:

- receive: a single frame (SF) completes at once; a first frame (FF) is answered with a flow
  control frame (FC, ContinueToSend, our block size and STmin), the consecutive frames (CF)
  must follow in sequence (SN 1..15, 0, 1 ...), another FC after each block, and a CF later
  than N_Cr after the previous frame aborts the reception (counted);
- send: up to 7 bytes go as one SF; longer ones as an FF, then CFs once the receiver's FC
  arrives (WAIT restarts the N_Bs timer, OVERFLOW or no FC within N_Bs aborts), paced by the
  receiver's STmin (or our own :attr:`IsoTpConfig.tx_gap_ns`, the longer) and block size. A call sends at most :attr:`IsoTpConfig.max_frames_per_poll`
  frames so a diagnostic response never bursts the bus inside one control cycle.

Frames that make no sense (wrong length, unexpected CF or FC, bad sequence number) are
dropped and counted in :attr:`IsoTpChannel.errors`; nothing raises on bus input.
"""

from __future__ import annotations

from dataclasses import dataclass

from ecu.diag.errors import DiagError

#: padding of every frame to 8 bytes (the value can-isotp and most testers use)
PADDING_BYTE = 0xCC
#: longest message of a classic-CAN first frame (12-bit length)
MAX_PAYLOAD = 4095
_SF, _FF, _CF, _FC = 0, 1, 2, 3
_FC_CTS, _FC_WAIT, _FC_OVFLW = 0, 1, 2
_MS = 1_000_000


@dataclass(frozen=True, kw_only=True)
class IsoTpConfig:
    """Transport settings.

    Attributes
    ----------
    block_size : int
        Consecutive frames the sender may send before waiting for the next FC (0 = all), 0..255.
    stmin_ms : int
        Minimum separation of the peer's consecutive frames we ask for [ms], 0..127 (10:
        with :attr:`tx_gap_ns` it bounds the diagnostic bus load, docs/can-matrix.md).
    tx_gap_ns : int
        Minimum separation of our own consecutive frames [ns], also when the receiver
        allows less (ISO 15765-2 lets a sender be slower than STmin).
    n_bs_ns : int
        Longest wait for a flow control frame after an FF or a block [ns] (ISO default 1 s).
    n_cr_ns : int
        Longest wait for the next consecutive frame [ns] (ISO default 1 s).
    max_frames_per_poll : int
        Most frames :meth:`IsoTpChannel.poll` returns in one call.
    rx_buffer_bytes : int
        Longest message received; a longer FF is answered with FC OVERFLOW (64: the longest
        request this ECU serves, a WriteDataByIdentifier of the beta table, is 19 bytes).
    """

    block_size: int = 8
    stmin_ms: int = 10
    tx_gap_ns: int = 10 * _MS
    n_bs_ns: int = 1000 * _MS
    n_cr_ns: int = 1000 * _MS
    max_frames_per_poll: int = 4
    rx_buffer_bytes: int = 64

    def __post_init__(self) -> None:
        for name, lo, hi in (("block_size", 0, 255), ("stmin_ms", 0, 127), ("max_frames_per_poll", 1, 64),
                             ("rx_buffer_bytes", 7, MAX_PAYLOAD)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
                raise DiagError(f"{name} must be an int in [{lo}, {hi}], got {v!r}")
        for name in ("n_bs_ns", "n_cr_ns"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise DiagError(f"{name} must be a positive int [ns], got {v!r}")
        if not isinstance(self.tx_gap_ns, int) or isinstance(self.tx_gap_ns, bool) or self.tx_gap_ns < 0:
            raise DiagError(f"tx_gap_ns must be a non-negative int [ns], got {self.tx_gap_ns!r}")


def _pad(data: bytes) -> bytes:
    return data + bytes([PADDING_BYTE]) * (8 - len(data))


def stmin_ns(raw: int) -> int:
    """STmin byte of a flow control frame -> separation time [ns] (ISO 15765-2 table).

    0x00..0x7F: milliseconds; 0xF1..0xF9: 100..900 us; reserved values count as 127 ms.
    """
    if raw <= 0x7F:
        return raw * _MS
    if 0xF1 <= raw <= 0xF9:
        return (raw - 0xF0) * 100_000
    return 127 * _MS


class IsoTpChannel:
    """One ISO-TP connection (one address pair).

    Parameters
    ----------
    config : IsoTpConfig, optional

    Usage: :meth:`on_frame` for each received CAN payload of the request ID; :meth:`pop`
    gives a complete received message; :meth:`send` queues a message; :meth:`poll` gives
    the payloads (8 bytes each) to send now on the response ID.
    """

    def __init__(self, config: IsoTpConfig | None = None) -> None:
        self.config = IsoTpConfig() if config is None else config
        self.errors = 0  #: frames dropped or receptions/transmissions aborted
        self._done: bytes | None = None
        self._fc_out = False
        self._rx_buf = bytearray()
        self._rx_len = 0
        self._rx_sn = 0
        self._rx_block = 0
        self._rx_deadline_ns: int | None = None
        self._tx_data = b""
        self._tx_pos = 0
        self._tx_sn = 0
        self._tx_state = "idle"  # idle | ff | wait_fc | send
        self._tx_left_in_block = 0
        self._tx_stmin_ns = 0
        self._tx_next_ns = 0
        self._tx_deadline_ns = 0
        self._rx_overflow = False

    # ---------------------------------------------------------------- state
    @property
    def rx_busy(self) -> bool:
        """A segmented reception is in progress."""
        return self._rx_deadline_ns is not None

    @property
    def tx_busy(self) -> bool:
        """A message is being sent."""
        return self._tx_state != "idle"

    @property
    def idle(self) -> bool:
        """Nothing in flight either way and no flow control due: :meth:`poll` would return
        nothing and change nothing, at any time."""
        return self._rx_deadline_ns is None and not self._fc_out and self._tx_state == "idle"

    def reset(self) -> None:
        """Drop everything in flight (ECU reset)."""
        errors = self.errors
        self.__init__(self.config)
        self.errors = errors

    # ---------------------------------------------------------------- receive
    def on_frame(self, t_ns: int, data: bytes) -> None:
        """Take one received CAN payload of this channel's request ID at ``t_ns`` [ns]."""
        if len(data) != 8:  # padding is mandatory on this matrix (the DBC's DLC is 8)
            self.errors += 1
            return
        pci = data[0] >> 4
        if pci == _SF:
            n = data[0] & 0x0F
            if not 1 <= n <= 7:
                self.errors += 1
                return
            if self.rx_busy:  # an SF interrupts a segmented reception (ISO 15765-2 9.8.3)
                self.errors += 1
                self._rx_deadline_ns = None
            self._done = bytes(data[1:1 + n])
        elif pci == _FF:
            n = ((data[0] & 0x0F) << 8) | data[1]
            if n < 8:
                self.errors += 1
                return
            if self.rx_busy:
                self.errors += 1
            if n > self.config.rx_buffer_bytes:
                self._rx_deadline_ns = None
                self._rx_overflow = True
                self._fc_out = True
                self.errors += 1
                return
            self._rx_buf = bytearray(data[2:8])
            self._rx_len = n
            self._rx_sn = 1
            self._rx_block = 0
            self._rx_deadline_ns = t_ns + self.config.n_cr_ns
            self._fc_out = True
        elif pci == _CF:
            if not self.rx_busy or (data[0] & 0x0F) != self._rx_sn:
                self.errors += 1
                self._rx_deadline_ns = None  # a lost or repeated CF ends the reception
                return
            if t_ns > self._rx_deadline_ns:
                self.errors += 1
                self._rx_deadline_ns = None
                return
            need = self._rx_len - len(self._rx_buf)
            self._rx_buf += data[1:1 + min(7, need)]
            self._rx_sn = (self._rx_sn + 1) & 0x0F
            if len(self._rx_buf) >= self._rx_len:
                self._done = bytes(self._rx_buf)
                self._rx_deadline_ns = None
                return
            self._rx_deadline_ns = t_ns + self.config.n_cr_ns
            bs = self.config.block_size
            self._rx_block += 1
            if bs and self._rx_block >= bs:
                self._rx_block = 0
                self._fc_out = True
        elif pci == _FC:
            self._on_flow_control(t_ns, data)
        else:
            self.errors += 1

    def _on_flow_control(self, t_ns: int, data: bytes) -> None:
        if self._tx_state != "wait_fc":
            self.errors += 1
            return
        flag = data[0] & 0x0F
        if flag == _FC_CTS:
            self._tx_state = "send"
            self._tx_left_in_block = data[1] or -1
            self._tx_stmin_ns = max(stmin_ns(data[2]), self.config.tx_gap_ns)
            self._tx_next_ns = t_ns
        elif flag == _FC_WAIT:
            self._tx_deadline_ns = t_ns + self.config.n_bs_ns
        else:  # OVERFLOW or reserved: the receiver cannot take the message
            self.errors += 1
            self._tx_state = "idle"

    def pop(self) -> bytes | None:
        """The last complete received message, once (None if there is none)."""
        done, self._done = self._done, None
        return done

    # ---------------------------------------------------------------- send
    def send(self, payload: bytes) -> bool:
        """Queue ``payload`` (1..MAX_PAYLOAD bytes); False (and counted) while a send is in flight."""
        if self.tx_busy or not 1 <= len(payload) <= MAX_PAYLOAD:
            self.errors += 1
            return False
        self._tx_data = bytes(payload)
        self._tx_pos = 0
        self._tx_state = "ff"
        return True

    def poll(self, t_ns: int) -> list[bytes]:
        """The payloads to send at ``t_ns`` [ns]: a pending FC first, then our message's frames."""
        out: list[bytes] = []
        cfg = self.config
        if self.rx_busy and t_ns > self._rx_deadline_ns:  # N_Cr expired: the sender gave up
            self.errors += 1
            self._rx_deadline_ns = None
        if self._fc_out:
            self._fc_out = False
            if self._rx_overflow:
                self._rx_overflow = False
                out.append(_pad(bytes([0x30 | _FC_OVFLW, 0, 0])))
            elif self.rx_busy:
                out.append(_pad(bytes([0x30 | _FC_CTS, cfg.block_size, cfg.stmin_ms])))
        state = self._tx_state
        if state == "ff":
            data = self._tx_data
            if len(data) <= 7:
                out.append(_pad(bytes([len(data)]) + data))
                self._tx_state = "idle"
            else:
                n = len(data)
                out.append(bytes([0x10 | (n >> 8), n & 0xFF]) + data[:6])
                self._tx_pos, self._tx_sn = 6, 1
                self._tx_state = "wait_fc"
                self._tx_deadline_ns = t_ns + cfg.n_bs_ns
        elif state == "wait_fc":
            if t_ns > self._tx_deadline_ns:  # N_Bs expired
                self.errors += 1
                self._tx_state = "idle"
        elif state == "send":
            data = self._tx_data
            while len(out) < cfg.max_frames_per_poll and t_ns >= self._tx_next_ns:
                chunk = data[self._tx_pos:self._tx_pos + 7]
                out.append(_pad(bytes([0x20 | self._tx_sn]) + chunk))
                self._tx_pos += len(chunk)
                self._tx_sn = (self._tx_sn + 1) & 0x0F
                self._tx_next_ns = t_ns + self._tx_stmin_ns
                if self._tx_pos >= len(data):
                    self._tx_state = "idle"
                    break
                if self._tx_left_in_block > 0:
                    self._tx_left_in_block -= 1
                    if self._tx_left_in_block == 0:
                        self._tx_state = "wait_fc"
                        self._tx_deadline_ns = t_ns + cfg.n_bs_ns
                        break
                if self._tx_stmin_ns:  # paced: one CF per poll at most once STmin > 0
                    break
        return out

    @staticmethod
    def memory_bytes(config: IsoTpConfig | None = None) -> int:
        """RAM of one channel in a C port: the receive buffer, one TX frame and the state.

        The response is built into the server's buffer and sent from there (no copy);
        state: lengths and positions (4 x uint16), sequence numbers, block counters, flags
        (6 x uint8) and three int64 timers.
        """
        cfg = IsoTpConfig() if config is None else config
        return cfg.rx_buffer_bytes + 8 + 8 + 6 + 24
