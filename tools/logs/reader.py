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
                    error: type[Exception] = LogReadError) -> Iterator[Frame]:
    """Frames of a log in log order; ``error`` (a message naming the file) on any unreadable part.

    Parameters
    ----------
    path : str or Path
        ``.log``/``.log.gz`` (candump -L) or any suffix ``can.LogReader`` knows.
    skipped : dict, optional
        Receives the counts of frames left out, by kind (``"fd"``).
    error : exception class
        Raised with a one-line message (e.g. :class:`tools.logs.replay.ReplayError`).
    """
    from tools.logs.paths import check_log_path

    path = check_log_path(path, error)
    skipped = {} if skipped is None else skipped
    if path.stat().st_size == 0:
        return iter(())  # an empty log is valid input: no frames (as cdc-sil decode reads it)
    if is_candump(path):
        return _candump_frames(path, skipped, error)
    return _logreader_frames(path, skipped, error)


def _candump_frames(path: Path, skipped: dict[str, int], error: type[Exception]) -> Iterator[Frame]:
    line_no = 0
    try:
        with open_log(path) as stream:
            chunks = iter_text_chunks(stream)
            item = next(chunks, None)
            while item is not None:
                text, first_line, _nbytes = item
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
    except (OSError, EOFError) as exc:  # unreadable, or a truncated .gz
        raise error(f"{path}: cannot be read after line {line_no}: "
                    f"{getattr(exc, 'strerror', None) or exc}") from None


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


def _logreader_frames(path: Path, skipped: dict[str, int], error: type[Exception]) -> Iterator[Frame]:
    n = 0
    for msg in logreader_messages(path, error):
        n += 1
        if msg.is_fd:
            skipped["fd"] = skipped.get("fd", 0) + 1
            continue
        data = b"" if msg.is_remote_frame else bytes(msg.data)
        yield Frame(msg.arbitration_id, data, bool(msg.is_extended_id), bool(msg.is_error_frame))
    if n == 0:
        raise error(f"{path}: no frames (empty or unreadable log)")


def logreader_messages(path: Path, error: type[Exception] = LogReadError) -> Iterator["can.Message"]:
    """python-can's ``can.LogReader`` over ``path``, its many failure modes as one ``error``.

    A cut BLF is refused: python-can reads it up to its last whole container without a word,
    but the header holds the size the writer closed the file with.
    """
    import can

    try:
        reader = can.LogReader(str(path))
    except ValueError as exc:
        raise error(f"{path}: {exc}") from None
    except Exception as exc:  # python-can readers raise a variety of errors on bad files
        raise error(f"{path}: cannot be read: {type(exc).__name__}: {exc}") from None
    announced = getattr(reader, "file_size", None)
    if isinstance(announced, int) and announced > 0 and path.stat().st_size < announced:
        reader.stop()
        raise error(f"{path}: truncated: the BLF header announces {announced} bytes, "
                    f"the file has {path.stat().st_size}")
    n = 0
    try:
        with reader:
            for msg in reader:
                n += 1
                yield msg
    except Exception as exc:
        raise error(f"{path}: cannot be read after {n} frames: {type(exc).__name__}: {exc}") from None


def logreader_blocks(path: Path, chunk_frames: int = 200_000, *, error: type[Exception] = LogReadError
                     ) -> Iterator[tuple[FrameBlock, int]]:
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
    for msg in logreader_messages(path, error):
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


def iter_log_blocks(path: str | Path, *, error: type[Exception] = LogReadError) -> Iterator[FrameBlock]:
    """Blocks of frames of any log python-can or the candump reader knows, in log order.

    A candump block is cut at its first malformed line, which raises ``error`` naming the
    line (as :func:`read_log_frames` does); an empty file gives no blocks.
    """
    from tools.logs.candump import iter_blocks
    from tools.logs.paths import check_log_path

    path = check_log_path(path, error)
    if path.stat().st_size == 0:
        return
    if not is_candump(path):
        for block, _ in logreader_blocks(path, error=error):
            yield block
        return
    try:
        with open_log(path) as stream:
            for block, _ in iter_blocks(stream):
                if block.n_malformed:
                    bad_no, bad_text = block.malformed[0]
                    raise error(f"{path}:{bad_no}: not a candump -L frame line: {bad_text.strip()[:80]!r}")
                yield block
    except (OSError, EOFError) as exc:
        raise error(f"{path}: cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
