"""Log writers chosen by the file name, as CAN tools expect them.

- ``.log`` (and ``.log.gz``): candump ``-L`` exactly as can-utils writes it,
  ``(SECONDS.MICROS) IFACE ID#DATA`` (seconds zero-padded to 10 digits, 11-bit IDs as 3 hex
  digits, 29-bit as 8, remote ``ID#R`` with the DLC digit when not 0, CAN FD ``ID##F...``,
  error frames with ``CAN_ERR_FLAG`` in a 29-bit ID), with nothing after the data:
  Wireshark's candump reader refuses python-can's trailing ``R``/``T``, so that flag is
  written only with ``direction=True`` (python-can's ``.log`` variant). Written in batches
  of whole lines; when the disk is full (ENOSPC) or a file-size limit is hit (EFBIG) the
  file is cut back to its last whole line and :class:`LogWriteError` says so.
- ``.asc``, ``.blf``: python-can's writers. ``.asc`` gets its ``date`` header from
  ``start_s`` (the run's epoch in lockstep) instead of the wall clock, so a lockstep run's
  file is the same on every run.
- ``.mf4``: python-can's MF4 writer through asammdf (``pip install 'cdc-sil[mf4]'``), its
  measurement start set to ``start_s`` so viewers show the run's date and times from 0.

Every writer is called with a ``can.Message`` (``writer(msg)``) and closed with ``stop()``;
memory stays bounded (batches, python-can's containers, asammdf's temporary file).
"""

from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import NamedTuple

#: suffixes a run's log may have, by format
LOG_SUFFIXES = (".log", ".log.gz", ".asc", ".blf", ".mf4")
#: candump's error-frame flag and python-can's bus-error class (a reader needs both)
CAN_ERR_FLAG, CAN_ERR_BUSERROR = 0x20000000, 0x00000080
#: bytes of lines gathered before one write
BATCH_BYTES = 64 * 1024
#: stamps [us] whose seconds have exactly 10 digits (2001-09-09 to 2286-11-20): their
#: ``SECONDS.MICROS`` is the stamp's decimal digits with a point before the last six, which
#: costs half the divisions and padded formats (measured, one per lockstep cycle)
_TEN_DIGIT_S_US = (10 ** 15, 10 ** 16)


class LogWriteError(OSError):
    """The log cannot be written on (disk full, file-size limit, I/O error): one line."""

    def __init__(self, message: str, code: int | None = None) -> None:
        super().__init__(message)
        self.errno = code


def _why(exc: OSError) -> str:
    return {errno.ENOSPC: "disk full", errno.EFBIG: "file-size limit reached",
            errno.EDQUOT: "disk quota exceeded"}.get(exc.errno, exc.strerror or str(exc))


def trim_to_last_line(path: Path) -> None:
    """Cut a text file after its last newline (what a failed buffered write left is dropped)."""
    try:
        with open(path, "r+b") as fh:
            end = fh.seek(0, os.SEEK_END)
            pos = end
            while pos > 0:
                step = min(4096, pos)
                fh.seek(pos - step)
                nl = fh.read(step).rfind(b"\n")
                if nl >= 0:
                    pos = pos - step + nl + 1
                    break
                pos -= step
            if pos < end:
                fh.truncate(pos)
    except OSError:
        pass


def log_suffix(path: str | os.PathLike) -> str | None:
    """The format suffix of ``path`` (one of :data:`LOG_SUFFIXES`), None if it has none."""
    name = Path(path).name.lower()
    for s in sorted(LOG_SUFFIXES, key=len, reverse=True):
        if name.endswith(s) and len(name) > len(s):
            return s
    return None


def check_log_name(path: str | os.PathLike) -> str:
    """The format suffix of a log to write, or ValueError naming the suffixes known."""
    s = log_suffix(path)
    if s is None:
        raise ValueError(f"{path}: a log's name must end in {', '.join(LOG_SUFFIXES)} (the format)")
    if s == ".mf4":
        try:
            import asammdf  # noqa: F401
        except ImportError:
            raise ValueError(f"{path}: .mf4 logs need asammdf: pip install 'cdc-sil[mf4]'") from None
    return s


def candump_line(msg, channel: str, direction: bool = False) -> str:
    """One candump -L line (with its newline) for a ``can.Message``."""
    us = max(round(msg.timestamp * 1_000_000), 0)
    if msg.is_error_frame:
        ident = f"{CAN_ERR_FLAG | CAN_ERR_BUSERROR | (msg.arbitration_id & 0x1FFFFFFF):08X}"
        body = bytes(msg.data).ljust(8, b"\0")[:8].hex().upper()  # candump prints the 8 error bytes
    else:
        ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
        if msg.is_remote_frame:
            body = "R" + (f"{msg.dlc:X}" if 0 < msg.dlc <= 8 else "")
        elif msg.is_fd:
            flags = (1 if msg.bitrate_switch else 0) | (2 if msg.error_state_indicator else 0)
            body = f"#{flags:X}{bytes(msg.data).hex().upper()}"
        else:
            body = bytes(msg.data).hex().upper()
    flag = (" R" if msg.is_rx else " T") if direction and not msg.is_error_frame else ""
    return f"({us // 1_000_000:010d}.{us % 1_000_000:06d}) {channel} {ident}#{body}{flag}\n"


class _StampedError(NamedTuple):
    """What :func:`candump_line` reads of an error frame."""

    timestamp: float
    arbitration_id: int
    data: bytes
    is_error_frame: bool = True


class CandumpWriter:
    """candump -L lines into ``path`` (``.log``, or gzip for ``.log.gz``), see the module doc.

    Parameters
    ----------
    path : path
    channel : str
        Interface name written on every line.
    direction : bool
        Append python-can's `` R``/`` T`` (off: exactly candump -L).
    """

    def __init__(self, path: str | os.PathLike, *, channel: str = "cdc0", direction: bool = False) -> None:
        self.path = Path(path)
        self.channel = channel
        self.direction = direction
        self.frames_written = 0
        self._lines: list[str] = []
        self._size = 0
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        self._gzip = None
        if self.path.name.lower().endswith(".gz"):
            import gzip

            # mtime 0 and no name in the header: the same frames give the same bytes
            self._raw = os.fdopen(self._fd, "wb")
            self._gzip = gzip.GzipFile(filename="", mode="wb", fileobj=self._raw, mtime=0)
        self._failed: str | None = None
        self._last_ts: float | None = None
        self._prefix = ""
        self._idents: dict[int, str] = {}

    def __call__(self, msg) -> None:
        self.on_message_received(msg)

    def on_message_received(self, msg) -> None:
        """Gather the candump line of ``msg``: a classic data frame without the direction flag
        by a short way, the same characters as :func:`candump_line` (the stamp and channel
        are formatted once per timestamp, which a lockstep cycle's frames share, an 11-bit
        ID once per ID, at most 2048 kept); every other frame by :func:`candump_line`."""
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd or self.direction:
            line = candump_line(msg, self.channel, self.direction)
        else:
            ts = msg.timestamp
            if ts != self._last_ts:
                self._stamp_prefix(ts)
            cid = msg.arbitration_id
            ident = None if msg.is_extended_id else self._idents.get(cid)
            if ident is None:
                ident = self._ident(cid, msg.is_extended_id)
            data = msg.data
            line = f"{self._prefix}{ident}{(data if type(data) is bytes else bytes(data)).hex().upper()}\n"
        self._lines.append(line)
        self._size += len(line)
        if self._size >= BATCH_BYTES:
            self.flush()

    def write_frames(self, timestamp: float, frames) -> None:
        """The lines of frames without a message object, all at ``timestamp`` [s]: each frame
        ``(can_id, data, is_extended_id, is_error_frame)`` (a ``dbc.frame.Frame``) gets the
        line :meth:`on_message_received` writes for a received message with these fields."""
        if self.direction:
            raise ValueError("write_frames writes no direction flag: use on_message_received")
        prefix = self._stamp_prefix(timestamp) if timestamp != self._last_ts else self._prefix
        idents, lines, size = self._idents, self._lines, self._size
        for can_id, data, extended, error in frames:
            if error:
                line = candump_line(_StampedError(timestamp, can_id, data), self.channel)
            else:
                ident = None if extended else idents.get(can_id)
                if ident is None:
                    ident = self._ident(can_id, extended)
                line = f"{prefix}{ident}{(data if type(data) is bytes else bytes(data)).hex().upper()}\n"
            lines.append(line)
            size += len(line)
        self._size = size
        if size >= BATCH_BYTES:
            self.flush()

    def _stamp_prefix(self, ts: float) -> str:
        """``(SECONDS.MICROS) CHANNEL `` of ``ts``, kept for the next lines of that stamp."""
        us = round(ts * 1_000_000)
        if _TEN_DIGIT_S_US[0] <= us < _TEN_DIGIT_S_US[1]:  # the seconds' digits, a point, the micros'
            digits = str(us)
            self._prefix = f"({digits[:10]}.{digits[10:]}) {self.channel} "
        else:
            us = max(us, 0)
            self._prefix = f"({us // 1_000_000:010d}.{us % 1_000_000:06d}) {self.channel} "
        self._last_ts = ts
        return self._prefix

    def _ident(self, cid: int, extended: bool) -> str:
        """``ID#`` of a data frame (an 11-bit one kept for the next frames of its ID)."""
        if extended:
            return f"{cid:08X}#"
        ident = f"{cid:03X}#"
        if 0 <= cid <= 0x7FF:
            self._idents[cid] = ident
        return ident

    def flush(self) -> None:
        """Write the gathered lines (whole lines only)."""
        if not self._lines:
            return
        data = "".join(self._lines).encode("ascii")
        n = len(self._lines)
        self._lines, self._size = [], 0
        if self._gzip is not None:
            try:
                self._gzip.write(data)
            except OSError as exc:
                raise self._error(exc) from None
            self.frames_written += n
            return
        view = memoryview(data)
        done = 0
        while done < len(data):
            try:
                k = os.write(self._fd, view[done:])
            except OSError as exc:
                cut = data.rfind(b"\n", 0, done) + 1  # end of the last whole line written
                if cut < done:
                    try:
                        os.ftruncate(self._fd, os.lseek(self._fd, 0, os.SEEK_CUR) - (done - cut))
                    except OSError:
                        pass
                self.frames_written += data.count(b"\n", 0, cut)
                raise self._error(exc) from None
            done += k
        self.frames_written += n

    def _error(self, exc: OSError) -> LogWriteError:
        self._failed = _why(exc)
        end = "the gzip stream is cut" if self._gzip is not None else "the log ends on its last whole line"
        return LogWriteError(f"{self.path}: {self._failed} after {self.frames_written} frames; {end}", exc.errno)

    def stop(self) -> None:
        """Write what is gathered and close the file (also after a failed write)."""
        try:
            if self._failed is None:
                self.flush()
        finally:
            self._close()

    def _close(self) -> None:
        if self._gzip is not None:
            gz, self._gzip = self._gzip, None
            try:
                gz.close()
            except OSError:
                if self._failed is None:
                    raise
            finally:
                try:
                    self._raw.close()
                except OSError:
                    if self._failed is None:
                        raise
        elif self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)


class _PythonCanWriter:
    """A python-can writer with write errors turned into one :class:`LogWriteError`.

    A text format (``.asc``) is cut back to its last whole line after a failed write.
    """

    def __init__(self, path: Path, writer, *, text: bool) -> None:
        self.path = path
        self._w = writer
        self._text = text
        self._failed = False
        self.frames_written = 0

    def __call__(self, msg) -> None:
        self.on_message_received(msg)

    def on_message_received(self, msg) -> None:
        try:
            self._w.on_message_received(msg)
        except OSError as exc:
            raise self._fail(exc) from None
        self.frames_written += 1

    def _fail(self, exc: OSError) -> LogWriteError:
        self._failed = True
        try:
            self._w.file.close()  # what python-can still buffers cannot be written either
        except (OSError, ValueError, AttributeError):
            pass
        if self._text:
            trim_to_last_line(self.path)
        handed = self.frames_written
        self.frames_written = _frames_in(self.path, handed)  # python-can buffered some of them
        end = "the log ends on its last whole line" if self._text else "the file is cut"
        return LogWriteError(f"{self.path}: {_why(exc)} after {self.frames_written} frames; {end}", exc.errno)

    def flush(self) -> None:
        """Hand what python-can's text writer buffers to the file (binary formats keep their blocks)."""
        if self._text and not self._failed:
            try:
                self._w.file.flush()
            except OSError as exc:
                raise self._fail(exc) from None

    def stop(self) -> None:
        if self._failed:
            return
        try:
            self._w.stop()
        except OSError as exc:
            raise self._fail(exc) from None


#: a file cut by a failed write is read back to count its frames up to this size [bytes]
_COUNT_BACK_BYTES = 64 << 20


def _frames_in(path: Path, handed: int) -> int:
    """Frames python-can reads back from a cut file (``handed`` when too large to read back)."""
    import can

    try:
        if path.stat().st_size > _COUNT_BACK_BYTES:
            return handed
        n = 0
        with can.LogReader(str(path)) as reader:
            try:
                for _ in reader:
                    n += 1
            except Exception:  # a cut end: what came before it counts
                pass
        return n
    except Exception:
        return handed


def _asc_writer(path: Path, start_s: float | None):
    from datetime import datetime

    import can

    class AscWriter(can.ASCWriter):
        """python-can's ASC writer dated by the measurement's start, not by the wall clock."""

        def _format_header_datetime(self, dt):
            if start_s is not None and not getattr(self, "_dated", False):
                self._dated = True  # the first date is the file's "date" line, written at creation
                dt = datetime.fromtimestamp(start_s)
            return super()._format_header_datetime(dt)

    return AscWriter(str(path))


#: data frames gathered before one append to an MF4 file
MF4_BLOCK_FRAMES = 65536


def _mf4_writer(path: Path, start_s: float | None, block: int = MF4_BLOCK_FRAMES):
    from datetime import datetime, timezone

    import numpy as np
    from can.io import mf4
    from can.util import channel2int, len2dlc

    class Mf4Writer(mf4.MF4Writer):
        """python-can's MF4 writer with data frames appended in blocks.

        python-can extends the file one frame at a time (a data block and its records per
        frame, about 0.24 ms of CPU each here: 40 % of a core at this bus's 1600 frames/s, on
        a machine the nodes share). Data frames are gathered in blocks of ``block`` frames
        and appended at once, the same records python-can writes (remote and error frames,
        rare, go python-can's way, one by one).
        """

        def __init__(self, file, block: int) -> None:
            super().__init__(file)
            self._block = block
            self._new_block()

        def _new_block(self) -> None:
            self._rows = np.zeros(self._block, dtype=mf4.STD_DTYPE)
            self._times = np.zeros(self._block, dtype="<f8")
            self._n = 0

        def on_message_received(self, msg) -> None:
            if msg.is_remote_frame or msg.is_error_frame:
                super().on_message_received(msg)
                return
            t = msg.timestamp
            if t is None:
                t = self.last_timestamp
            else:
                self.last_timestamp = max(self.last_timestamp, t)
            i = self._n
            row = self._rows[i]
            channel = channel2int(msg.channel)
            if channel is not None:
                row["CAN_DataFrame.BusChannel"] = channel
            row["CAN_DataFrame.ID"] = msg.arbitration_id
            row["CAN_DataFrame.IDE"] = int(msg.is_extended_id)
            row["CAN_DataFrame.Dir"] = 0 if msg.is_rx else 1
            data = bytes(msg.data)
            row["CAN_DataFrame.DataLength"] = len(data)
            self._rows["CAN_DataFrame.DataBytes"][i, :len(data)] = np.frombuffer(data, dtype=np.uint8)
            if msg.is_fd:
                row["CAN_DataFrame.DLC"] = len2dlc(msg.dlc)
                row["CAN_DataFrame.ESI"] = int(msg.error_state_indicator)
                row["CAN_DataFrame.BRS"] = int(msg.bitrate_switch)
                row["CAN_DataFrame.EDL"] = 1
            else:
                row["CAN_DataFrame.DLC"] = msg.dlc
            self._times[i] = t - self._start_time
            self._n = i + 1
            if self._n == self._block:
                self._append_block()

        def _append_block(self) -> None:
            if self._n:
                self._mdf.extend(0, [(self._times[:self._n], None), (self._rows[:self._n], None)])
            self._new_block()

        def stop(self) -> None:
            self._append_block()
            super().stop()

    w = Mf4Writer(str(path), block)
    if start_s is not None:
        # python-can starts the measurement at the writer's creation (wall clock): a lockstep
        # log stamped from the epoch would show negative times; start it at the epoch
        w._mdf.header.start_time = datetime.fromtimestamp(start_s, timezone.utc)
        w.last_timestamp = w._start_time = float(start_s)
    return w


def open_log_writer(path: str | os.PathLike, *, channel: str = "cdc0", direction: bool = False,
                    start_s: float | None = None):
    """The writer for ``path`` by its suffix (see the module doc).

    Parameters
    ----------
    path : path
        ``.log``, ``.log.gz``, ``.asc``, ``.blf`` or ``.mf4``.
    channel : str
        Interface name of candump lines.
    direction : bool
        candump lines with python-can's `` R``/`` T``.
    start_s : float, optional
        Start of the measurement [s since 1970] for the formats that carry one (``.asc``
        date, ``.mf4`` start); None: python-can's default (the wall clock).

    Raises
    ------
    ValueError
        Unknown suffix, or ``.mf4`` without asammdf.
    """
    import can

    p = Path(path)
    suffix = check_log_name(p)
    if suffix in (".log", ".log.gz"):
        return CandumpWriter(p, channel=channel, direction=direction)
    if suffix == ".asc":
        return _PythonCanWriter(p, _asc_writer(p, start_s), text=True)
    if suffix == ".mf4":
        return _PythonCanWriter(p, _mf4_writer(p, start_s), text=False)
    return _PythonCanWriter(p, can.BLFWriter(str(p)), text=False)
