"""The SIL run's bus logger: every frame on the bus into a python-can log file.

``python -m tools.sil.logger --out bus.log [bus options] [--lockstep]``

The file format follows the suffix (:func:`tools.logs.writers.open_log_writer`): ``.log``
candump -L exactly as can-utils writes it (``--direction`` adds python-can's `` R``), ``.log.gz``,
python-can's ``.asc`` and ``.blf``, ``.mf4`` through asammdf. In realtime mode frames keep the
timestamps the bus gave them (the hub's). In lockstep mode each frame is stamped with the
*simulated* time of the plant cycle it belongs to, counted from ``--epoch-s`` (the scenario's
``log_epoch_s``, default 2026-01-01T00:00:00Z), so two runs with the same seed write
byte-identical files and log viewers show a real date:

- a PLANT_AccelAxle with a correct E2E CRC whose cycle counter is a new cycle by the ECU's
  rule (:mod:`ecu.cycle_rule`, through :class:`ecu.drive.CycleClock`: 1..64 cycles ahead,
  one more per CRC-correct PLANT_AccelBody with a fresh alive counter since the last cycle)
  closes the plant's group of a cycle (the plant sends it last); the counter, unwrapped,
  times the cycle is the group's time. Frames that arrive before it (speed, truth, body of
  the same cycle, or anything else) wait in a buffer and are written, in arrival order, with
  that time. An axle frame whose counter is no new cycle (a duplicate, a stale or replayed
  one, a forged jump) waits in the buffer like any other frame, as it waits in the ECU's
  pending frames: no frame moves the log's time but a real cycle;
- the ECU's frames (command, status, counters, diagnostic responses) follow the axle frame
  they answer and are written at once with the time of the last axle frame. The ECU decides
  when a counter the rule refuses starts a new time base (a restarted plant, after a silence
  the logger cannot see): an ECU_DamperCmd echoing such a refused counter says it did, and the
  logger takes the same counter as its new base, one cycle on.

Stopping: SIGINT or SIGTERM. The logger then keeps reading until the bus has been quiet for
``--drain-s`` (frames still in flight are not lost), but never longer than ``--max-drain-s``
after the signal, checked at every batch of frames already received (at most
``RECV_BATCH``), so a sender that never stops cannot keep it
reading until a supervisor kills it; then it writes every frame it has received (the count
of frames received equals the count written, ``drain_ended_by`` says why it stopped reading),
closes the file and writes its counts to ``--stats-file``. It also ends by itself after
``--idle-exit-s`` of silence once it has seen frames.
"""

from __future__ import annotations

import argparse
import sys
import time

#: python-can's ``.log`` writer prints the channel; fixed so the file does not depend on the bus
LOG_CHANNEL = "cdc0"
DRAIN_S = 0.3
#: the logger reads in batches: one wake-up per this period instead of one per frame [s]
BATCH_S = 0.01
#: messages already received handed to the recorder in one call, at most (the drain's cap
#: below is checked between such batches)
RECV_BATCH = 64
#: the drain ends after this long even if the bus never goes quiet [s]
MAX_DRAIN_S = 3.0
#: distinct IDs counted one by one; frames of further IDs (a sweep over 29-bit IDs) are
#: counted together, so the counts stay bounded whatever the bus carries
MAX_COUNTED_IDS = 4096
#: the file gets what is gathered at least this often when the bus pauses [s] (tail -f shows
#: the run as it goes; a killed logger loses at most this much)
FLUSH_S = 0.5
#: lockstep frames waiting for their cycle's axle frame beyond this are written at once
#: (stamped one cycle after the last): a bus without axle frames cannot grow the buffer
MAX_PENDING_FRAMES = 20_000


#: what the stamper does with a standard-ID data frame, by its ID (other frames wait)
_ECU, _AXLE, _BODY = 1, 2, 3


def _field(codec, signal: str) -> tuple[int, int]:
    """``(shift, mask)`` of an unsigned little-endian ``signal`` of ``codec``'s message:
    ``int.from_bytes(data, "little") >> shift & mask`` is the field :meth:`decode_raw` gives."""
    import dbc

    sig = dbc.load_database().get_message_by_name(codec.name).get_signal_by_name(signal)
    if sig.byte_order != "little_endian" or sig.is_signed:
        raise ValueError(f"{codec.name}.{signal}: the stamper reads unsigned little-endian fields only")
    return sig.start, (1 << sig.length) - 1


class SimTimeStamper:
    """Assigns simulated timestamps [s] to the frames of a lockstep run (see module doc).

    Parameters
    ----------
    cycle_s : float
        The control cycle [s].
    offset_s : float
        Added to every stamp (the log's epoch: the recorder's calendar time of t = 0).
    """

    def __init__(self, cycle_s: float = 0.002, offset_s: float = 0.0) -> None:
        import dbc
        from dbc import FRAME_IDS, MSG_ACCEL_AXLE, MSG_ACCEL_BODY, MSG_DAMPER_CMD, MSG_DAMPER_CMD_SECURED, e2e
        from dbc.codec import RawCodec
        from ecu.drive import CycleClock

        self.cycle_s = cycle_s
        self.offset_s = float(offset_s)
        # one rule for the ECU and its log (ecu.cycle_rule): a rule of the logger's own once
        # stamped a stale copy of an old frame as a restart and the next real frame as a jump
        self._clock = CycleClock(round(cycle_s * 1e9))
        codec = RawCodec()
        self._axle = codec[MSG_ACCEL_AXLE]
        self._cmd = codec[MSG_DAMPER_CMD]
        self._secured = codec[MSG_DAMPER_CMD_SECURED]
        self._axle_id = FRAME_IDS[MSG_ACCEL_AXLE]
        self._check_crc = e2e.check_crc
        self._axle_data_id = e2e.DATA_IDS[MSG_ACCEL_AXLE]
        # the body frames the ECU's clock hears widen its step (ecu.cycle_rule.max_step)
        self._body = codec[MSG_ACCEL_BODY]
        self._body_data_id = e2e.DATA_IDS[MSG_ACCEL_BODY]
        # the one field of each plant frame the clock reads, without decoding the rest
        self._counter_field = _field(self._axle, "CycleCounter")
        self._alive_field = _field(self._body, "E2E_Counter")
        # every message the DBC names the ECU as sender of (commands, status, counters,
        # diagnostic responses: written at once, in the step's order)
        self._ecu_ids = {m.frame_id for m in dbc.load_database().messages if "ECU" in m.senders}
        self._kinds = {**{i: _ECU for i in self._ecu_ids}, self._axle_id: _AXLE, self._body.frame_id: _BODY}
        self._refused: set[int] = set()  # axle counters refused since the last cycle taken
        self._buffer: list = []
        self._stamp = self._cycle_stamp()  # the stamp of the current cycle, kept with the clock

    @property
    def pending(self) -> int:
        """Frames waiting for their cycle's axle frame."""
        return len(self._buffer)

    @property
    def t_s(self) -> float:
        return max(self._clock.cycles, 0) * self.cycle_s

    def _cycle_stamp(self) -> float:
        """:attr:`t_s` plus the offset (computed whenever the clock's cycle changes)."""
        return max(self._clock.cycles, 0) * self.cycle_s + self.offset_s

    @property
    def stamp(self) -> float:
        """The stamp of the frames :meth:`take` returns: :attr:`t_s` plus the offset [s]."""
        return self._stamp

    def _release(self, item=None) -> list:
        out = self._buffer
        if item is not None:
            out.append(item)
        self._buffer = []
        return out

    def push(self, msg) -> list:
        """Take one received message; return the messages ready to write (timestamps set)."""
        ready = self.take(msg.arbitration_id, msg.data, msg.is_extended_id or msg.is_error_frame, msg)
        if ready is None:
            return []
        t = self._stamp
        for m in ready:
            m.timestamp = t
        return ready

    def take(self, can_id: int, data, special: bool, item) -> list | None:
        """:meth:`push` of a frame given by its fields (``special``: a 29-bit ID or an error
        frame), for a caller without a message object: the ``item`` of each frame ready to
        write, all stamped :attr:`stamp` (the caller puts it on them), or None."""
        if special:
            self._buffer.append(item)
            return None
        kind = self._kinds.get(can_id)
        if kind is _ECU:
            if self._refused:
                return self._ecu_after_refusal(can_id, data, item)
            return [item]
        if kind is _AXLE:
            return self._take_axle(data, item)
        if kind is _BODY:
            self._hear_body(data)
        self._buffer.append(item)
        return None

    def take_frames(self, frames, write, max_pending: int) -> None:
        """:meth:`take` of each of ``frames`` (a cycle's frames in bus order, each
        ``(can_id, data, is_extended_id, is_error_frame)``: a ``dbc.frame.Frame`` or a tuple of
        its fields, which is the item the stamper holds and hands on) in one call: ``write(stamp, items)`` gets the frames made ready, those made ready
        one after the other with one stamp in one call; once more than ``max_pending`` frames
        wait, they go to ``write`` as :meth:`flush_items` gives them."""
        kinds, buffer = self._kinds, self._buffer
        batch: list = []
        batch_t = None
        for f in frames:
            can_id, data, extended, error = f
            kind = None if extended or error else kinds.get(can_id)
            if kind is _ECU and not self._refused:  # a cycle's command and status: ready at once
                t = self._stamp
                if t != batch_t:
                    if batch:
                        write(batch_t, batch)
                        batch = []
                    batch_t = t
                batch.append(f)
                continue
            if kind is _AXLE:
                ready = self._take_axle(data, f)
                buffer = self._buffer  # a released buffer is a new list
            elif kind is _ECU:
                ready = self._ecu_after_refusal(can_id, data, f)
                buffer = self._buffer
            else:
                if kind is _BODY:
                    self._hear_body(data)
                buffer.append(f)
                ready = None
            if ready is not None:
                t = self._stamp
                if t != batch_t and batch:
                    write(batch_t, batch)
                    batch = []
                batch_t = t
                batch += ready
            elif len(buffer) > max_pending:
                if batch:
                    write(batch_t, batch)
                    batch = []
                write(*self.flush_items())
                buffer = self._buffer
        if batch:
            write(batch_t, batch)

    def _take_axle(self, data, item) -> list | None:
        """A PLANT_AccelAxle: the buffer and ``item`` if its counter is a new cycle (the stamp
        moved on), else None (``item`` waits)."""
        if len(data) == self._axle.length and self._check_crc(self._axle_data_id, data):
            shift, mask = self._counter_field
            counter = int.from_bytes(data, "little") >> shift & mask
            if self._clock.t_ns(counter) is not None:
                self._refused.clear()
                self._stamp = self._cycle_stamp()
                return self._release(item)
            self._refused.add(counter)
        self._buffer.append(item)
        return None

    def _hear_body(self, data) -> None:
        """A PLANT_AccelBody: its alive counter to the clock if its CRC is correct."""
        if len(data) == self._body.length and self._check_crc(self._body_data_id, data):
            shift, mask = self._alive_field
            self._clock.hear_body(int.from_bytes(data, "little") >> shift & mask)

    def _ecu_after_refusal(self, can_id: int, data, item) -> list:
        """An ECU frame while axle counters were refused: a command echoing one of them says
        the ECU took it as a new time base (see the module doc)."""
        echo = self._echo_of(can_id, data)
        if echo is not None:
            value, mask = echo
            taken = next((c for c in self._refused if c & mask == value), None)
            if taken is not None:  # the ECU took a refused counter as a new time base
                self._clock.rebase(taken)
                self._refused.clear()
                self._stamp = self._cycle_stamp()
                return self._release(item)
        return [item]

    def _echo_of(self, cid: int, data) -> tuple[int, int] | None:
        """``(value, mask)`` of the cycle a command answers: CycleEcho (16 bits), or the SecOC
        variant's freshness (its low 8 bits)."""
        if cid == self._cmd.frame_id and len(data) == self._cmd.length:
            return self._cmd.decode_raw(bytes(data)).CycleEcho, 0xFFFF
        if cid == self._secured.frame_id and len(data) == self._secured.length:
            return self._secured.decode_raw(bytes(data)).FreshnessValue, 0xFF
        return None

    def convert_pending(self, convert) -> None:
        """Each frame waiting for its cycle's axle frame replaced by ``convert(frame)``."""
        self._buffer = [convert(item) for item in self._buffer]

    def flush(self) -> list:
        """What is still buffered, stamped one cycle after the last (the end of a run)."""
        t, out = self.flush_items()
        for m in out:
            m.timestamp = t
        return out

    def flush_items(self) -> tuple[float, list]:
        """:meth:`flush` for :meth:`take`'s callers: ``(stamp, items)``."""
        out, self._buffer = self._buffer, []
        cycles = self._clock.cycles
        return ((cycles + 1) * self.cycle_s if cycles >= 0 else 0.0) + self.offset_s, out


class LogRecorder:
    """What the logger does with each received message: counted per ID, stamped (lockstep),
    written. The logger process feeds it from its bus; the one-process lockstep run
    (:mod:`tools.sil.inprocess`) feeds it the frames in bus order, so both write the same bytes.

    Parameters
    ----------
    path : path
        The log file (format by suffix, :func:`tools.logs.writers.open_log_writer`).
    lockstep : bool
        Stamp frames with the simulated time of their cycle (:class:`SimTimeStamper`).
    epoch_s : float
        Lockstep: the log time of simulated t = 0 [s since 1970 UTC].
    direction : bool
        candump lines end with python-can's `` R``.
    """

    def __init__(self, path, *, lockstep: bool, epoch_s: float, direction: bool = False) -> None:
        from tools.logs.writers import CandumpWriter, open_log_writer

        self.epoch_s = float(epoch_s) if lockstep else 0.0
        self.writer = open_log_writer(path, channel=LOG_CHANNEL, direction=direction,
                                      start_s=self.epoch_s if lockstep else None)
        # the stamper puts the simulated time on the calendar (its stamps count from the epoch)
        self.stamper = SimTimeStamper(offset_s=self.epoch_s) if lockstep else None
        self.counts: dict[int, int] = {}
        self.other_ids = 0
        self.written = 0
        self._put = self.writer.on_message_received
        # the candump writer writes its own channel; python-can's writers read the message's
        self._set_channel = not isinstance(self.writer, CandumpWriter)
        self._frames = False  # take_frame was used (the stamper holds frames, not messages)
        self._by_frames = self.takes_frames  # take_messages goes through take_frames

    def _write(self, msgs) -> None:
        put = self._put
        for m in msgs:
            if self._set_channel:
                m.channel = LOG_CHANNEL
            put(m)
            self.written += 1

    def _count(self, cid: int) -> None:
        counts = self.counts
        n = counts.get(cid)
        if n is not None:
            counts[cid] = n + 1
        elif len(counts) < MAX_COUNTED_IDS:
            counts[cid] = 1
        else:
            self.other_ids += 1

    @property
    def takes_frames(self) -> bool:
        """True if :meth:`take_frame` can be used: lockstep into a candump file without the
        direction flag (the writer's lines then need nothing a message has beyond a frame's fields)."""
        from tools.logs.writers import CandumpWriter

        return self.stamper is not None and isinstance(self.writer, CandumpWriter) and not self.writer.direction

    def take_frame(self, f) -> None:
        """:meth:`take` of a ``dbc.frame.Frame`` as a bus client receives it, when
        :attr:`takes_frames`: the same counts, stamps and lines without a message object."""
        self.take_frames((f,))

    def take_frames(self, frames) -> None:
        """:meth:`take_frame` of each of ``frames`` in turn (a cycle's frames in bus order):
        the frames made ready with one stamp one after the other go to the writer in one call
        (:meth:`SimTimeStamper.take_frames`)."""
        counts = self.counts
        self._frames = True
        for f in frames:
            cid = f[0]
            n = counts.get(cid)
            if n is None:  # a new ID, or one beyond those counted one by one
                self._count(cid)
            else:
                counts[cid] = n + 1
        self.stamper.take_frames(frames, self._write_frames, MAX_PENDING_FRAMES)

    def take_messages(self, msgs) -> None:
        """:meth:`take` of each of ``msgs`` (received ``can.Message``, in bus order): when
        :attr:`takes_frames`, as frames through :meth:`take_frames` (the same lines, counts
        and stamps, fewer calls per frame) until a remote or CAN FD frame, which a candump
        line needs the message for: from then on message by message (what the stamper holds
        becomes messages too)."""
        if self._by_frames:
            frames = []  # (can_id, data, is_extended_id, is_error_frame): a Frame's fields
            for m in msgs:
                if m.is_remote_frame or m.is_fd:
                    break
                frames.append((m.arbitration_id, m.data, m.is_extended_id, m.is_error_frame))
            self.take_frames(frames)
            if len(frames) == len(msgs):
                return
            self._to_messages()
            msgs = msgs[len(frames):]
        for m in msgs:
            self.take(m)

    def _to_messages(self) -> None:
        """Leave the frame path for good: the frames the stamper holds become message objects
        that :meth:`take`'s writes read alike (:class:`tools.sil.inprocess._Received`)."""
        from dbc.frame import Frame
        from tools.sil.inprocess import _Received

        self._by_frames = self._frames = False
        self.stamper.convert_pending(lambda f: _Received(Frame(*f)))

    def _write_frames(self, t: float, frames) -> None:
        self.writer.write_frames(t, frames)
        self.written += len(frames)

    def take(self, msg) -> None:
        """Count one received message and write what it makes ready."""
        self._count(msg.arbitration_id)
        stamper = self.stamper
        if stamper is None:
            self._write((msg,))
            return
        ready = stamper.push(msg)
        if ready:
            self._write(ready)
        elif stamper.pending > MAX_PENDING_FRAMES:  # a push that writes leaves the buffer empty or as it was
            self._write(stamper.flush())

    def flush(self) -> None:
        """Hand what the file writer gathered to the file (``tail -f`` shows the run)."""
        flush = getattr(self.writer, "flush", None)
        if flush is not None:
            flush()

    def close(self, failed=None):
        """Write what the stamper still holds and close the file; after a failed write
        (``failed``) only close it. Returns the write error: ``failed``, or one raised now."""
        from tools.logs.writers import LogWriteError

        try:
            if failed is None:
                if self._frames:  # what the stamper holds came through take_frame
                    self._write_frames(*self.stamper.flush_items())
                elif self.stamper is not None:
                    self._write(self.stamper.flush())
                self.writer.stop()
        except LogWriteError as exc:
            failed = exc
        if failed is not None:
            self.writer.stop()  # closes without writing more
        return failed

    def counts_stats(self) -> dict:
        """The counting part of the logger's stats."""
        from dbc.link.stats import named_counts

        return {"frames": named_counts(self.counts), "frames_total": sum(self.counts.values()) + self.other_ids,
                "frames_other_ids": self.other_ids,
                # what the file holds, not what was handed over
                "written": getattr(self.writer, "frames_written", self.written)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dbc.link.options import add_bus_arguments

    from plant.scenario import DEFAULT_LOG_EPOCH_S

    parser.add_argument("--out", required=True, metavar="FILE",
                        help="log file, format by suffix: .log (candump -L), .log.gz, .asc, .blf, .mf4")
    parser.add_argument("--lockstep", action="store_true", help="stamp frames with the simulated time of their cycle")
    parser.add_argument("--epoch-s", type=float, default=DEFAULT_LOG_EPOCH_S, metavar="S",
                        help="lockstep: the log time of simulated t = 0 [s since 1970 UTC] "
                             f"(default {DEFAULT_LOG_EPOCH_S}, 2026-01-01T00:00:00Z)")
    parser.add_argument("--direction", action="store_true",
                        help="candump lines end with python-can's direction flag ' R' (not candump -L: "
                             "Wireshark refuses it)")
    parser.add_argument("--stats-file", metavar="FILE", help="write frame counts as JSON here")
    parser.add_argument("--drain-s", type=float, default=DRAIN_S, metavar="S",
                        help=f"after a stop signal, read on until the bus is quiet this long (default {DRAIN_S})")
    parser.add_argument("--max-drain-s", type=float, default=MAX_DRAIN_S, metavar="S",
                        help=f"after a stop signal, stop reading this long after it whatever the traffic, then "
                             f"write and close (default {MAX_DRAIN_S})")
    parser.add_argument("--idle-exit-s", type=float, metavar="S",
                        help="end by itself after this long without frames (once frames were seen)")
    parser.add_argument("--batch-s", type=float, default=BATCH_S, metavar="S",
                        help=f"read the bus in batches this far apart (default {BATCH_S})")
    parser.add_argument("--nice", type=int, default=0, metavar="N",
                        help="lower this process's CPU priority by N: the logger only has to keep up on "
                             "average (the hub buffers), so it yields to the plant/ECU round trip")
    add_bus_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import can

    from dbc.link.events import announcer
    from dbc.link.link import BusLink
    from dbc.link.options import open_bus, reopener
    from dbc.link.stats import emit_stats
    from dbc.link.stop import StopFlag

    if args.nice > 0:
        import os

        try:
            os.nice(args.nice)
        except OSError:
            pass
    stop = StopFlag().install()
    # a receive-only client: BusLink notices a closed hub connection and reconnects
    link = BusLink(open_bus(args), reopen=reopener(args), on_event=announcer("logger"))
    from tools.logs.writers import LogWriteError

    recorder = LogRecorder(args.out, lockstep=args.lockstep, epoch_s=args.epoch_s, direction=args.direction)
    print("logger: ready", file=sys.stderr, flush=True)
    cpu0 = time.process_time()
    seen = False
    last_rx = time.monotonic()
    t_start = time.monotonic()

    drain_end = None
    failed = None
    last_flush = time.monotonic()
    try:
        drain_until = None  # after a stop: end once the bus is quiet until then ...
        drain_cap = None    # ... or at this time, measured from the stop, under any traffic
        while True:
            now = time.monotonic()
            if stop and drain_cap is None:
                drain_until, drain_cap = now + args.drain_s, now + args.max_drain_s
            if drain_cap is not None and now >= drain_cap:
                drain_end = "cap"  # a sender that never stops: what was received is written below
                break
            timeout = 0.05 if drain_until is None else max(min(drain_until, drain_cap) - now, 0.0)
            try:
                msg = link.recv(0.0)
                if msg is None:
                    # nothing buffered: sleep a batch period instead of waking per frame (two
                    # wake-ups per 2 ms cycle would take CPU from the plant/ECU round trip on a
                    # small machine); the hub holds the frames meanwhile
                    time.sleep(min(args.batch_s, timeout))
                    msg = link.recv(0.0) if drain_until is None else link.recv(min(timeout, args.batch_s))
            except can.CanError:
                msg = None
                if drain_until is not None:
                    drain_end = "bus closed"
                    break
                time.sleep(0.01)
            now = time.monotonic()
            if msg is not None:
                seen = True
                last_rx = now
                recorder.take_messages(_with_buffered(link, msg))
                if drain_until is not None:
                    drain_until = now + args.drain_s
                continue
            if drain_until is not None and now >= drain_until:
                drain_end = "quiet"
                break
            if now - last_flush >= FLUSH_S:
                last_flush = now
                recorder.flush()
            if args.idle_exit_s is not None and seen and now - last_rx >= args.idle_exit_s:
                drain_end = "idle"
                break
    except LogWriteError as exc:  # disk full, file-size limit: the writer cut the file back to a whole line
        failed = exc
        drain_end = "write error"
    finally:
        try:
            failed = recorder.close(failed)
        finally:
            link.shutdown()
            stop.restore()
    stats = {"node": "logger", **recorder.counts_stats(),
             "bus_events": link.events,
             "file": args.out, "lockstep": bool(args.lockstep),
             "wall_time_s": round(time.monotonic() - t_start, 3), "cpu_time_s": round(time.process_time() - cpu0, 3),
             "stopped_by": stop.name, "drain_ended_by": drain_end,
             "error": str(failed) if failed is not None else None,
             "max_rss_kib": _max_rss_kib()}
    try:
        emit_stats(stats, args.stats_file)
    except OSError as exc:  # the stats share the log's full disk
        print(f"logger: cannot write its stats to {args.stats_file}: {exc.strerror or exc}", file=sys.stderr)
    if failed is not None:
        raise failed  # one line "logger: error: ..." and a non-zero exit (the entry-point policy)
    return 0


def _with_buffered(link, msg) -> list:
    """``msg`` and the messages the link holds already, at most :data:`RECV_BATCH` in all
    (one batch for the recorder; a bus error is left for the next read to see)."""
    import can

    batch = [msg]
    recv = link.recv
    try:
        while len(batch) < RECV_BATCH:
            m = recv(0.0)
            if m is None:
                break
            batch.append(m)
    except can.CanError:
        pass
    return batch


def _max_rss_kib() -> int | None:
    """Peak resident memory of this process [KiB] (the logger streams: it stays flat over a run)."""
    from dbc.link.stats import max_rss_kib

    return max_rss_kib()


def main(argv=None) -> int:
    from tools.errors import module_main

    return module_main(argv, prog="python -m tools.sil.logger",
                       description="log every frame on the bus (the cdc-sil run's logger)",
                       add_arguments=add_arguments, run=run, name="logger")


if __name__ == "__main__":
    sys.exit(main())
