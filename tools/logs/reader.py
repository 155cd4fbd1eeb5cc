"""Frames of a CAN log in log order, whatever its format: the one log reader of the tools.

``.log`` and ``.log.gz`` files (candump ``-L``, python-can's format) are parsed by the
vectorised reader of :mod:`tools.logs.candump`, a chunk of the file at a time; every other
suffix goes through python-can's ``can.LogReader`` (:func:`logreader_messages`). Replay,
the fuzz checks and the process-fault checks take :class:`dbc.frame.Frame` objects from
:func:`read_log_frames`; ``cdc-sil decode`` takes the candump blocks themselves and the same
``can.LogReader`` messages.

The frame reader is strict: the first line that is not a frame line stops it with an error
naming the file and the line (blank lines are skipped). Remote frames come with no data (as
the node receives them), error frames (29-bit ID with CAN_ERR_FLAG) with the flag removed
and ``is_error_frame`` set; CAN FD frames are skipped and counted in ``skipped["fd"]``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Iterator

import numpy as np

from dbc.frame import Frame
from tools.logs.blocks import CLASSIC, ERROR, EXTENDED_KEY_BIT, FD, REMOTE, FrameBlock, frame_key
from tools.logs.candump import CAN_ERR_FLAG, iter_text_chunks, open_log, parse_chunk

if TYPE_CHECKING:
    import can

#: suffixes read by the vectorised candump -L reader (also under ``.gz``)
CANDUMP_SUFFIXES = (".log",)


class LogReadError(ValueError):
    """The log cannot be read (missing, unsupported format, a malformed line, no frames)."""


def is_candump(path: Path) -> bool:
    """True for a candump -L log by suffix (``.log``, ``.log.gz``)."""
    suffixes = [s.lower() for s in Path(path).suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    return bool(suffixes) and suffixes[-1] in CANDUMP_SUFFIXES


def read_log_frames(path: str | Path, skipped: dict[str, int] | None = None, *,
                    error: type[Exception] = LogReadError,
                    ended_early: list[str] | None = None,
                    position: list[int] | None = None) -> Iterator[Frame]:
    """Frames of a log in log order; ``error`` (a message naming the file) on any unreadable part.

    Parameters
    ----------
    path : str or Path
        ``.log``/``.log.gz`` (candump -L) or any suffix ``can.LogReader`` knows.
    skipped : dict, optional
        Receives the counts of frames left out, by kind (``"fd"``).
    error : exception class
        Raised with a one-line message (e.g. :class:`tools.logs.replay.ReplayError`).
    ended_early : list, optional
        A log that ends early (cut mid-line, a gzip stream or a BLF cut short, an ASC without
        its end, a BLF its writer never closed) yields every whole frame; then, with this
        list, the reasons are appended to it; without it, ``error`` is raised saying so and
        how many frames were read (a verdict must not take half a log for a whole one).
    position : list, optional
        ``position[0]`` follows the bytes of the file read so far (for progress: compare
        with the file's size); updated per chunk or every few thousand frames.
    """
    from tools.logs.paths import check_log_path

    path = check_log_path(path, error)
    skipped = {} if skipped is None else skipped
    position = [0] if position is None else position
    if path.stat().st_size == 0:
        return iter(())  # an empty log is valid input: no frames (as cdc-sil decode reads it)
    frames = (_candump_frames(path, skipped, error, position) if is_candump(path)
              else _logreader_frames(path, skipped, error, position))
    return _ended_early(path, frames, error, ended_early)


def _ended_early(path: Path, frames: Iterator, error: type[Exception], ended_early: list[str] | None) -> Iterator:
    """Pass ``frames`` on; at the end, report an early end (see :func:`read_log_frames`)."""
    n = 0
    try:
        for item in frames:
            n += 1
            yield item
    except _EarlyEnd as end:
        if ended_early is not None:
            ended_early.extend(end.reasons)
            return
        raise error(early_end_message(path, n, end.reasons)) from None


def early_end_message(path: Path, n_frames: int, reasons: list[str]) -> str:
    """One line: the file, that it ended early and why, and how many frames were read."""
    return f"{path}: the file ended early ({'; '.join(reasons)}): {n_frames} frames read"


class _EarlyEnd(Exception):
    """Raised by a frame generator after its last whole frame when the log ended early."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = reasons


def _file_position(f) -> int:
    """Bytes of the file under ``f`` read so far (a gzip or text stream: its raw file's)."""
    raw = getattr(f, "fileobj", None) or getattr(f, "buffer", None) or f
    try:
        return raw.tell()
    except (OSError, ValueError, AttributeError):
        return 0


def _candump_frames(path: Path, skipped: dict[str, int], error: type[Exception],
                    position: list[int]) -> Iterator[Frame]:
    line_no = 0
    notes: list[str] = []
    try:
        with open_log(path) as stream:
            chunks = iter_text_chunks(stream, ended_early=notes)
            item = next(chunks, None)
            while item is not None:
                text, first_line, _nbytes = item
                position[0] = _file_position(stream)
                block, n_lines = parse_chunk(np.frombuffer(text, dtype=np.uint8), first_line)
                # the frames before the first malformed line are the log's, as far as it goes
                yield from block_frames(block, skipped, stop=block.first_malformed_row)
                if block.n_malformed:
                    bad_no, bad_text = block.malformed[0]
                    raise error(f"{path}:{bad_no}: not a candump -L frame line: {bad_text.strip()[:80]!r}")
                line_no = first_line + n_lines - 1
                try:
                    item = chunks.send(n_lines)
                except StopIteration:
                    item = None
    except OSError as exc:  # unreadable, or a corrupt .gz
        raise error(f"{path}: cannot be read after line {line_no}: "
                    f"{getattr(exc, 'strerror', None) or exc}") from None
    if notes:
        raise _EarlyEnd(notes)


def block_frames(block: FrameBlock, skipped: dict[str, int], stop: int | None = None) -> Iterator[Frame]:
    """The frames of a candump block (its first ``stop`` rows), as the node would receive them."""
    n = len(block) if stop is None else stop
    keys = block.key[:n].tolist()
    dlcs = block.dlc[:n].tolist()
    kinds = block.kind[:n].tolist()
    raw = block.payload[:n].astype("<u8", copy=False).tobytes()
    for i in range(n):
        key, kind = keys[i], kinds[i]
        ext = key >= EXTENDED_KEY_BIT
        can_id = key & ~EXTENDED_KEY_BIT
        if kind == CLASSIC:
            yield Frame(can_id, raw[8 * i:8 * i + dlcs[i]], ext)
        elif kind == REMOTE:
            yield Frame(can_id, b"", ext)  # the node gives remote frames no data
        elif kind == ERROR:
            yield Frame(can_id & ~CAN_ERR_FLAG, b"", True, True)
        else:
            skipped["fd"] = skipped.get("fd", 0) + 1


def _logreader_frames(path: Path, skipped: dict[str, int], error: type[Exception],
                      position: list[int]) -> Iterator[Frame]:
    n = 0
    notes: list[str] = []
    for msg in logreader_messages(path, error, ended_early=notes, position=position):
        n += 1
        if msg.is_fd:
            skipped["fd"] = skipped.get("fd", 0) + 1
            continue
        data = b"" if msg.is_remote_frame else bytes(msg.data)
        yield Frame(msg.arbitration_id, data, bool(msg.is_extended_id), bool(msg.is_error_frame))
    if n == 0:
        raise error(f"{path}: no frames (empty or unreadable log" + (f"; {'; '.join(notes)})" if notes else ")"))
    if notes:
        raise _EarlyEnd(notes)


#: python-can's BLF header size: a file whose header still announces this was never closed
_BLF_HEADER_BYTES = 144


def _blf_problem(reader, path: Path) -> str | None:
    """Why a BLF ends early, from its header (size and frame count the writer closed it with)."""
    announced = getattr(reader, "file_size", None)
    if not isinstance(announced, int):
        return None
    size = path.stat().st_size
    if announced > size:
        return f"the BLF header announces {announced} bytes and {reader.object_count} objects, the file has {size} bytes"
    if announced <= _BLF_HEADER_BYTES < size and not getattr(reader, "object_count", 0):
        return "the BLF was never closed by its writer (its header announces no objects)"
    return None


def _asc_ends_properly(path: Path) -> bool:
    """True when an ASC file ends with ``End TriggerBlock`` (what every ASC writer closes with)."""
    with open(path, "rb") as fh:
        fh.seek(max(path.stat().st_size - 256, 0))
        tail = fh.read().rstrip().lower()
    return tail.endswith(b"end triggerblock")


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as fh:
        fh.seek(max(path.stat().st_size - 1, 0))
        return fh.read(1) in (b"\n", b"")


def logreader_messages(path: Path, error: type[Exception] = LogReadError, *,
                       ended_early: list[str] | None = None,
                       position: list[int] | None = None) -> Iterator["can.Message"]:
    """python-can's ``can.LogReader`` over ``path``, its many failure modes as one ``error``.

    An early end is noticed where python-can reads on without a word: a BLF shorter than its
    header announces (or never closed), an ASC without its ``End TriggerBlock`` (a parse
    error on its last line then ends it instead of failing). With ``ended_early`` the
    reason is appended once the frames are read; without it ``error`` is raised then.
    """
    import can

    try:
        reader = can.LogReader(str(path))
    except ValueError as exc:
        raise error(f"{path}: {exc}") from None
    except Exception as exc:  # python-can readers raise a variety of errors on bad files
        raise error(f"{path}: cannot be read: {type(exc).__name__}: {exc}") from None
    notes: list[str] = []
    blf = _blf_problem(reader, path)
    asc = path.suffix.lower() == ".asc"
    # an ASC cut mid-line may still parse, as a shorter frame: its last frame waits until the
    # file is known to end on a whole line
    held = None
    n = 0
    try:
        with reader:
            for msg in reader:
                if asc:
                    msg, held = held, msg
                    if msg is None:
                        continue
                n += 1
                if position is not None and n % 4096 == 0:
                    position[0] = _file_position(getattr(reader, "file", None))
                yield msg
    except Exception as exc:
        rest = ""
        if asc:
            try:
                rest = reader.file.read()
            except (OSError, ValueError):
                rest = "?"
        if not (asc and not rest.strip() and not _asc_ends_properly(path)):
            raise error(f"{path}: cannot be read after {n} frames: {type(exc).__name__}: {exc}") from None
        notes.append(f"its last line is cut: {type(exc).__name__}: {exc}")
    if held is not None:
        if not notes and not _ends_with_newline(path):
            notes.append("its last line is cut")
        else:
            n += 1
            yield held
    if blf:
        announced = getattr(reader, "object_count", 0)
        notes.append(blf + (f"; {n} of {announced} frames" if announced else ""))
    if asc and not _asc_ends_properly(path) and not notes:
        notes.append("no End TriggerBlock at its end")
    if notes:
        if ended_early is None:
            raise error(early_end_message(path, n, notes))
        ended_early.extend(notes)


def logreader_blocks(path: Path, chunk_frames: int = 200_000, *, error: type[Exception] = LogReadError,
                     ended_early: list[str] | None = None) -> Iterator[tuple[FrameBlock, int]]:
    """Blocks from python-can's LogReader (asc, blf, trc, csv, mf4, ...): the slower path.

    Yields ``(block, 0)`` pairs like :func:`tools.logs.candump.iter_blocks` (no byte count).
    """
    def flush(ts, keys, dlcs, payloads, kinds):
        text, lengths = timestamp_texts(ts)
        return FrameBlock(
            ts_text=text, ts_len=lengths,
            key=np.asarray(keys, dtype=np.int64), dlc=np.asarray(dlcs, dtype=np.int16),
            payload=np.frombuffer(b"".join(payloads), dtype="<u8").astype(np.uint64),
            kind=np.asarray(kinds, dtype=np.uint8))

    ts, keys, dlcs, payloads, kinds = [], [], [], [], []
    for msg in logreader_messages(path, error, ended_early=ended_early):
        ts.append(msg.timestamp)
        keys.append(frame_key(msg.arbitration_id, msg.is_extended_id))
        data = bytes(msg.data)
        dlcs.append(len(data) if not msg.is_remote_frame else msg.dlc)
        payloads.append(data[:8].ljust(8, b"\0"))
        kinds.append(REMOTE if msg.is_remote_frame else FD if msg.is_fd
                     else ERROR if msg.is_error_frame else CLASSIC)
        if len(keys) >= chunk_frames:
            yield flush(ts, keys, dlcs, payloads, kinds), 0
            ts, keys, dlcs, payloads, kinds = [], [], [], [], []
    if keys:
        yield flush(ts, keys, dlcs, payloads, kinds), 0


def timestamp_texts(ts_s) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps [s] as candump prints them (``SECONDS.MICROS``, rounded to the microsecond).

    Returns the text left-aligned in a zero-padded uint8 matrix and each row's length, as
    :class:`tools.logs.blocks.FrameBlock` holds it.
    """
    # the float's correctly rounded decimal (as python-can's own writers print it), not
    # rint(t * 1e6): that product rounds first and moves ...x.5 us stamps of a BLF
    texts = [f"{t:.6f}" for t in np.asarray(ts_s, dtype=np.float64).tolist()]
    width = max(map(len, texts), default=1)
    text = np.frombuffer(b"".join(t.encode().ljust(width, b"\0") for t in texts), dtype=np.uint8)
    return text.reshape(len(texts), width).copy(), np.fromiter(map(len, texts), dtype=np.int64, count=len(texts))


def iter_log_blocks(path: str | Path, *, error: type[Exception] = LogReadError,
                    ended_early: list[str] | None = None) -> Iterator[FrameBlock]:
    """Blocks of frames of any log python-can or the candump reader knows, in log order.

    A candump block is cut at its first malformed line, which raises ``error`` naming the
    line (as :func:`read_log_frames` does); an empty file gives no blocks; a log that ended
    early as :func:`read_log_frames` says (``ended_early``).
    """
    from tools.logs.paths import check_log_path

    path = check_log_path(path, error)
    if path.stat().st_size == 0:
        return
    yield from _ended_early_blocks(path, _log_blocks(path, error), error, ended_early)


def _ended_early_blocks(path, blocks, error, ended_early):
    n = 0
    try:
        for block in blocks:
            n += len(block)
            yield block
    except _EarlyEnd as end:
        if ended_early is not None:
            ended_early.extend(end.reasons)
            return
        raise error(early_end_message(path, n, end.reasons)) from None


def _log_blocks(path: Path, error: type[Exception]) -> Iterator[FrameBlock]:
    from tools.logs.candump import iter_blocks

    notes: list[str] = []
    if not is_candump(path):
        for block, _ in logreader_blocks(path, error=error, ended_early=notes):
            yield block
    else:
        try:
            with open_log(path) as stream:
                for block, _ in iter_blocks(stream, ended_early=notes):
                    if block.n_malformed:
                        bad_no, bad_text = block.malformed[0]
                        raise error(f"{path}:{bad_no}: not a candump -L frame line: {bad_text.strip()[:80]!r}")
                    yield block
        except OSError as exc:
            raise error(f"{path}: cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    if notes:
        raise _EarlyEnd(notes)
