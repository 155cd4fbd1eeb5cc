"""``decode_log``: a CAN log decoded with a DBC into CSV, chunk by chunk.

Memory stays bounded by the chunk size (4 MB of log text at a time, a few tens of MB of
working arrays and at most two CSV chunks queued for writing), so hour-long logs (~6 M
frames, ~300 MB) decode in one pass. Writing runs in a background thread, overlapping the
next chunk's computation (file writes release the GIL).
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable, Iterator

import numpy as np

from tools.logs.blocks import ERROR, EXTENDED_KEY_BIT, FD, REMOTE, FrameBlock, frame_key
from tools.logs.candump import (CHUNK_BYTES, iter_blocks, iter_text_chunks, open_log,
                                open_stream, parse_chunk)
from tools.logs.decode.csvout import CsvEncoder
from tools.logs.decode.signals import compile_database
from tools.logs.paths import STDIN, check_log_path, is_stream
from tools.logs.reader import LogReadError, early_end_message, is_candump, logreader_blocks

_KIND_NAMES = {REMOTE: "remote frames", FD: "CAN FD frames", ERROR: "error frames"}


@dataclass
class DecodeStats:
    """Counts of one decode run.

    Attributes
    ----------
    frames : int
        Frames read (every kind).
    rows : int
        CSV rows written (header excluded).
    decoded : dict of str to int
        Decoded frames per message name.
    unknown_ids : dict of int to int
        Frames per frame key whose ID is not in the DBC (key: ID, bit 31 set for 29-bit IDs).
    bad_length : dict of (str, int) to int
        Frames per (message name, length in bytes) whose length is not the DBC's.
    other_message : int
        Frames of DBC messages left out by ``message``.
    non_classic : dict of str to int
        Remote, CAN FD and error frames (never decoded).
    malformed_lines : int
        Lines that are not frames (blank lines excepted).
    malformed_examples : list of (int, str)
        The first few malformed lines: 1-based line number and text.
    ended_early : list of str
        Why the log ended early (cut mid-line, a gzip stream or BLF cut short, an ASC
        without its end, a BLF never closed); empty for a whole log.
    elapsed_s : float
        Wall time of the decode, seconds.
    """

    frames: int = 0
    rows: int = 0
    decoded: dict[str, int] = field(default_factory=dict)
    unknown_ids: dict[int, int] = field(default_factory=dict)
    bad_length: dict[tuple[str, int], int] = field(default_factory=dict)
    other_message: int = 0
    non_classic: dict[str, int] = field(default_factory=dict)
    malformed_lines: int = 0
    malformed_examples: list[tuple[int, str]] = field(default_factory=list)
    ended_early: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    @property
    def decoded_frames(self) -> int:
        return sum(self.decoded.values())

    def report_lines(self) -> list[str]:
        """Human-readable lines about everything that was not decoded."""
        lines = [f"{self.frames} frames, {self.decoded_frames} decoded, {self.rows} rows "
                 f"in {self.elapsed_s:.2f} s"]
        if self.unknown_ids:
            top = sorted(self.unknown_ids.items(), key=lambda kv: -kv[1])[:8]
            ids = ", ".join(f"{_key_text(k)}: {c}" for k, c in top)
            more = ", ..." if len(self.unknown_ids) > 8 else ""
            lines.append(f"{sum(self.unknown_ids.values())} frames with IDs not in the DBC "
                         f"({ids}{more})")
        if self.bad_length:
            parts = ", ".join(f"{name} with {dlc} bytes: {c}"
                              for (name, dlc), c in sorted(self.bad_length.items()))
            lines.append(f"{sum(self.bad_length.values())} frames whose length is not the "
                         f"DBC's ({parts})")
        for kind, c in sorted(self.non_classic.items()):
            lines.append(f"{c} {kind} (not decoded)")
        if self.malformed_lines:
            ex = "; ".join(f"line {n}: {t[:60]!r}" for n, t in self.malformed_examples)
            lines.append(f"{self.malformed_lines} malformed lines skipped ({ex})")
        if self.ended_early:
            lines.append(f"warning: the file ended early ({'; '.join(self.ended_early)}): "
                         f"{self.frames} frames read (--strict makes this an error)")
        return lines


def _key_text(key: int) -> str:
    if key & EXTENDED_KEY_BIT:
        return f"0x{key & ~EXTENDED_KEY_BIT:08X}"
    return f"0x{key:03X}"


def decode_log(log_path: str | Path, out: str | Path | BinaryIO, db, *,
               message: str | None = None, fill: bool = False, keep_raw: bool = False,
               strict: bool = False, chunk_bytes: int = CHUNK_BYTES, jobs: int = 1,
               progress: Callable[[int, int, int], None] | None = None) -> DecodeStats:
    """Decode a CAN log with a DBC into CSV.

    Parameters
    ----------
    log_path : path
        ``.log`` / ``.log.gz`` (candump -L, python-can): vectorised reader; any other suffix
        python-can's ``can.LogReader`` knows (``.asc``, ``.blf``, ``.trc``, ...): its reader.
        ``-`` (standard input), a FIFO or a socket: candump -L text (gzip too), read as it
        arrives and written on as it is decoded.
    out : path or binary file
        CSV destination (written as it goes).
    db : cantools.database.can.Database
        The DBC.
    message : str, optional
        Decode only this message; its frames are the only rows.
    fill : bool
        Forward-fill every cell with the last value of its signal (default: empty cells for
        signals not in the row's frame).
    keep_raw : bool
        Also write unknown-ID and wrong-length frames, with ``raw_id`` and ``raw_data``.
    strict : bool
        A malformed line raises :class:`LogReadError` naming its line number, and so does a
        log that ended early, after its last whole frame (default: both are counted and
        reported, ``stats.ended_early``).
    jobs : int
        Worker processes parsing and formatting chunks of a ``.log`` in parallel (the CSV
        is written in log order all the same); ``fill`` and other formats always use one.
    progress : callable(bytes_done, bytes_total, frames_done), optional
        Called after each chunk.

    Returns
    -------
    DecodeStats

    Raises
    ------
    LogReadError
        The log is missing or unreadable, or holds lines but not a single frame.
    ValueError
        ``message`` is not in the DBC.
    """
    t0 = time.perf_counter()
    path = check_log_path(log_path, LogReadError, streams=True)
    live = is_stream(log_path)
    plans = compile_database(db, message)
    if not db.messages:
        raise ValueError("the DBC has no messages")
    all_keys = [frame_key(m.frame_id, m.is_extended_frame) for m in db.messages]
    names = {frame_key(m.frame_id, m.is_extended_frame): m.name for m in db.messages}
    encoder = CsvEncoder(plans, all_keys, [m.length for m in db.messages], fill=fill,
                         keep_raw=keep_raw)
    stats = DecodeStats(decoded={p.name: 0 for p in plans})
    total = 0 if live else path.stat().st_size
    text_log = live or is_candump(path)
    if live:
        path = Path("<stdin>") if str(log_path) == STDIN else path

    own = not hasattr(out, "write")
    sink = open(out, "wb") if own else out
    try:
        sink.write(encoder.header())
        if live:
            sink.flush()
        parallel = jobs > 1 and not fill and text_log
        stream = None
        if live:
            stream = open_stream(sys.stdin.buffer if str(log_path) == STDIN else open(log_path, "rb"))
        elif text_log and total:
            stream = open_log(path)
        try:
            if not total and not live:
                pass  # an empty file is an empty log in any format (python-can's BLF reader fails on it)
            elif parallel:
                _decode_parallel(path, stream, sink, encoder, stats, plans, names, strict,
                                 chunk_bytes, jobs, progress, total, live)
            else:
                blocks = (iter_blocks(stream, chunk_bytes, live=live, ended_early=stats.ended_early)
                          if stream is not None else logreader_blocks(path, ended_early=stats.ended_early))
                _decode_sequential(path, blocks, sink, encoder, stats, plans, names, strict,
                                   progress, total, live)
        except (UnicodeDecodeError, EOFError, OSError) as exc:
            # gzip reports a corrupt file as OSError/EOFError: that is the log's fault
            if isinstance(exc, OSError) and not str(exc).startswith(("Not a gzipped", "CRC")):
                raise
            raise LogReadError(f"{path}: cannot be read: {exc}") from exc
        finally:
            if stream is not None and str(log_path) != STDIN:
                stream.close()
    finally:
        if own:
            sink.close()
        else:
            sink.flush()
    stats.elapsed_s = time.perf_counter() - t0
    if strict and stats.ended_early:
        raise LogReadError(early_end_message(path, stats.frames, stats.ended_early))
    return stats


def _decode_sequential(path, blocks, sink, encoder, stats, plans, names, strict, progress,
                       total, live=False) -> None:
    """One process; CSV writes overlap the next chunk's computation in a thread."""
    writer = _BackgroundWriter(sink, flush=live)
    done = 0
    try:
        for block, nbytes in blocks:
            if block.n_malformed and strict:
                line_no, text = block.malformed[0]
                raise LogReadError(f"{path}:{line_no}: malformed line {text[:80]!r}")
            text, counts = encoder.encode(block)
            if len(text):
                writer.put(text)
            _merge(stats, counts, block.n_malformed, block.malformed, plans, names)
            _check_is_log(path, stats)
            done += nbytes
            if progress is not None:
                progress(done, total, stats.frames)
    except BaseException:
        try:  # stop the thread; the first error is the one to report
            writer.close()
        except Exception:
            pass
        raise
    writer.close()


class _BackgroundWriter:
    """Writes byte chunks to a binary file in a thread; errors surface on put/close."""

    def __init__(self, sink: BinaryIO, depth: int = 2, flush: bool = False) -> None:
        self._sink = sink
        self._flush = flush  # live input: each chunk reaches the reader at once
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="csv-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            if self._error is None:
                try:
                    self._sink.write(item)
                    if self._flush:
                        self._sink.flush()
                except BaseException as exc:  # re-raised in the caller's thread
                    self._error = exc

    def put(self, data) -> None:
        if self._error is not None:
            raise self._error
        self._q.put(data)

    def close(self) -> None:
        self._q.put(None)
        self._thread.join()
        if self._error is not None:
            raise self._error


def _check_is_log(path: Path, stats: DecodeStats) -> None:
    if stats.frames == 0 and stats.malformed_lines:
        line_no, text = stats.malformed_examples[0]
        raise LogReadError(f"{path}: not a candump -L log (line {line_no}: {text[:60]!r})")


_WORKER_ENCODER: CsvEncoder | None = None


def _worker_init(encoder: CsvEncoder) -> None:
    global _WORKER_ENCODER
    _WORKER_ENCODER = encoder


def _worker_chunk(text: bytes, first_line: int):
    block, _ = parse_chunk(np.frombuffer(text, dtype=np.uint8), first_line)
    csv, counts = _WORKER_ENCODER.encode(block)
    return bytes(csv), counts, block.n_malformed, block.malformed


def _decode_parallel(path, stream, sink, encoder, stats, plans, names, strict, chunk_bytes,
                     jobs, progress, total, live=False) -> None:
    """Chunks parsed and formatted by ``jobs`` processes; results written in log order."""
    import collections
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # fork shares the encoder's text tables with the workers for free; spawn pickles them
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    ctx = multiprocessing.get_context(method)
    pending: collections.deque = collections.deque()
    done = 0
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init,
                             initargs=(encoder,)) as pool:
        try:
            def drain_one() -> None:
                nonlocal done
                future, nbytes = pending.popleft()
                csv, counts, n_malformed, malformed = future.result()
                if n_malformed and strict:
                    line_no, text = malformed[0]
                    raise LogReadError(f"{path}:{line_no}: malformed line {text[:80]!r}")
                if csv:
                    sink.write(csv)
                    if live:
                        sink.flush()
                _merge(stats, counts, n_malformed, malformed, plans, names)
                _check_is_log(path, stats)
                done += nbytes
                if progress is not None:
                    progress(done, total, stats.frames)

            for text, first_line, nbytes in iter_text_chunks(stream, chunk_bytes, live=live,
                                                             ended_early=stats.ended_early):
                pending.append((pool.submit(_worker_chunk, text, first_line), nbytes))
                if len(pending) > 2 * jobs:  # bounded memory: a few chunks in flight
                    drain_one()
            while pending:
                drain_one()
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def _merge(stats: DecodeStats, counts, n_malformed: int, malformed, plans, names) -> None:
    stats.frames += counts.frames
    stats.rows += counts.rows
    for plan, c in zip(plans, counts.decoded):
        stats.decoded[plan.name] += int(c)
    for k, c in counts.unknown.items():
        stats.unknown_ids[k] = stats.unknown_ids.get(k, 0) + c
    for (k, dlc), c in counts.bad_length.items():
        key = (names[k], dlc)
        stats.bad_length[key] = stats.bad_length.get(key, 0) + c
    stats.other_message += counts.other_message
    for kind, c in counts.non_classic.items():
        name = _KIND_NAMES[kind]
        stats.non_classic[name] = stats.non_classic.get(name, 0) + c
    stats.malformed_lines += n_malformed
    room = 5 - len(stats.malformed_examples)
    if room > 0:
        stats.malformed_examples.extend(malformed[:room])


def stderr_progress(prefix: str = "decode") -> Callable[[int, int, int], None]:
    """A progress callback printing percent and frames to stderr (a line per 10 % off a tty)."""
    tty = sys.stderr.isatty()
    last = [-1]

    def show(done: int, total: int, frames: int) -> None:
        pct = int(100 * done / total) if total else 100
        if tty:
            end = "\n" if done >= total else ""
            print(f"\r{prefix}: {pct:3d} % {frames / 1e6:.2f} M frames", end=end,
                  file=sys.stderr, flush=True)
        elif pct // 10 != last[0]:
            last[0] = pct // 10
            print(f"{prefix}: {pct} % {frames / 1e6:.2f} M frames", file=sys.stderr, flush=True)

    return show
