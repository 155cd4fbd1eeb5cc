"""The ECU app over a recorded CAN log: frames in log order, decisions and a comparison out.

``replay_log(path, app)`` reads the log (:func:`tools.logs.reader.read_log_frames`: strict,
a bad line is named; ``.log``/``.log.gz`` through the candump -L reader, every other suffix
through python-can's ``can.LogReader``), hands every frame the ECU would have received to
:class:`ecu.drive.LockstepDriver` (the node's lockstep rule: one app step per valid
PLANT_AccelAxle, time from its cycle counter) and

- writes one decision row per ECU_DamperCmd and per ECU_Status the app produces
  (:data:`DECISION_COLUMNS`, raw DBC integers, Q format in the column name);
- compares, in order, the ECU frames it produces with the ECU frames in the log (the IDs the
  DBC lists with sender ECU), streaming, so an hour-long log needs no memory for it.

The ECU's own frames in the log are never fed back to the app: the node does not receive its
own frames (the hub has no echo; the app also ignores those IDs).

The comparison covers the interval the plant covered: from the log's first plant frame (an
ID the DBC lists with sender PLANT) to its last, and the ECU's answers to it. A recording
made by hand (hub, plant and ECU started one by one) holds ECU frames outside it: the
ECU's start-up frames before the plant came, and the failsafe frames it sends on wall-clock
time once the plant has stopped. Those are counted (``ecu_frames_outside``), not compared:
no log can reproduce steps the ECU took without a plant frame. Likewise, when the log ended
early, the replay's answer to its last plant frame may have no logged counterpart: counted
as ``replayed_after_cut``.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Callable

from dbc.frame import Frame
from tools.logs.reader import LogReadError, read_log_frames

#: columns of the decisions CSV (empty cells where a field does not belong to the row's frame)
DECISION_COLUMNS = (
    "t_ns", "frame", "cycle_echo", "i_front_ma", "i_rear_ma", "cmd_status",
    "road_level", "road_class", "sensor_used", "classifier_error_q6", "log_gd_q10", "beta_q7",
    "fault_bits", "crc_errors", "counter_errors", "length_errors", "timeouts", "unknown_ids",
    "out_of_range",
)
_CLASS_NAMES = "ABCDEFGH"
#: log frames read per progress callback
PROGRESS_EVERY = 50_000


class ReplayError(LogReadError):
    """The log cannot be replayed (unreadable, malformed line, unsupported frames)."""


@dataclass
class Mismatch:
    """The first ECU frame that differs between the log and the replay."""

    index: int               #: 0-based index among the ECU frames
    log_frame_no: int | None  #: 1-based position of the logged frame in the log (None: missing)
    t_ns: int | None          #: app time of the replayed frame (None: not produced)
    logged: Frame | None
    replayed: Frame | None

    def describe(self) -> str:
        def txt(f: Frame | None) -> str:
            return "nothing" if f is None else f"{f.can_id:03X}#{f.data.hex().upper()}"

        where = f"log frame {self.log_frame_no}" if self.log_frame_no is not None else "after the log's last ECU frame"
        when = f"t={self.t_ns * 1e-9:.6f} s" if self.t_ns is not None else "no replayed step"
        return (f"first difference at ECU frame #{self.index + 1} ({where}, {when}): "
                f"logged {txt(self.logged)}, replayed {txt(self.replayed)}")


@dataclass
class ReplayResult:
    """Counts of one replay."""

    frames_read: int = 0
    frames_to_ecu: int = 0
    steps: int = 0
    ecu_frames_logged: int = 0
    ecu_frames_replayed: int = 0
    matches: int = 0
    mismatches: int = 0
    first_mismatch: Mismatch | None = None
    skipped: dict[str, int] = field(default_factory=dict)
    decisions: int = 0
    wall_s: float = 0.0
    sim_time_s: float = 0.0
    ended_early: list[str] = field(default_factory=list)
    #: log positions (1-based) of the first and last plant frame, None without any
    plant_first_frame: int | None = None
    plant_last_frame: int | None = None
    #: app time of the first and last step [s]
    first_step_s: float | None = None
    last_step_s: float | None = None
    #: logged ECU frames before the first and after the last plant frame (not compared)
    ecu_outside_before: int = 0
    ecu_outside_after: int = 0
    #: replayed ECU frames after the end of a log that ended early (not compared)
    replayed_after_cut: int = 0

    @property
    def frames_per_s(self) -> float:
        return self.frames_read / self.wall_s if self.wall_s > 0 else float("inf")

    @property
    def ecu_frames_outside(self) -> int:
        return self.ecu_outside_before + self.ecu_outside_after

    @property
    def identical(self) -> bool:
        """Every logged ECU frame of the plant's interval was reproduced, in order, and nothing more."""
        return (self.mismatches == 0
                and self.ecu_frames_logged - self.ecu_frames_outside == self.matches
                and self.ecu_frames_replayed - self.replayed_after_cut == self.matches)

    def interval_text(self) -> str:
        """What was compared, one line."""
        if self.plant_first_frame is None:
            return "no plant frame in the log: nothing the ECU answered to compare"
        steps = (f", ECU steps at t = {self.first_step_s:.3f}..{self.last_step_s:.3f} s"
                 if self.first_step_s is not None else "")
        text = (f"compared the interval the plant covered (log frames {self.plant_first_frame}.."
                f"{self.plant_last_frame}{steps})")
        if self.ecu_frames_outside:
            text += (f"; {self.ecu_frames_outside} logged ECU frames outside it not compared "
                     f"({self.ecu_outside_before} before its first plant frame, {self.ecu_outside_after} after "
                     "its last: the ECU's own start-up and wall-clock steps)")
        if self.replayed_after_cut:
            text += f"; {self.replayed_after_cut} replayed ECU frames after the log's early end not compared"
        return text

    def summary(self) -> dict:
        return {"frames_read": self.frames_read, "frames_to_ecu": self.frames_to_ecu, "steps": self.steps,
                "ecu_frames_logged": self.ecu_frames_logged, "ecu_frames_replayed": self.ecu_frames_replayed,
                "matches": self.matches, "mismatches": self.mismatches,
                "first_mismatch": self.first_mismatch.describe() if self.first_mismatch else None,
                "skipped": dict(self.skipped), "decisions": self.decisions, "sim_time_s": self.sim_time_s,
                "ended_early": list(self.ended_early),
                "plant_interval": {"first_frame": self.plant_first_frame, "last_frame": self.plant_last_frame,
                                   "first_step_s": self.first_step_s, "last_step_s": self.last_step_s},
                "ecu_frames_outside": {"before": self.ecu_outside_before, "after": self.ecu_outside_after},
                "replayed_after_cut": self.replayed_after_cut,
                "wall_s": round(self.wall_s, 4), "frames_per_s": round(self.frames_per_s)}


# ---------------------------------------------------------------------------------- decisions
class DecisionWriter:
    """Decision rows (:data:`DECISION_COLUMNS`) from the app's output frames, as CSV text."""

    def __init__(self, out: IO[str] | None, db=None) -> None:
        import dbc
        from dbc.codec import RawCodec

        codec = RawCodec(db)
        self.out = out
        self.rows = 0
        self._cmd = codec[dbc.MSG_DAMPER_CMD]
        self._status = codec[dbc.MSG_ECU_STATUS]
        self._counters = codec[dbc.MSG_FAULT_COUNTERS]
        if out is not None:
            out.write(",".join(DECISION_COLUMNS) + "\n")

    def rows_of(self, t_ns: int, frames: list[Frame]) -> list[str]:
        """CSV lines (without newline) for one step's output."""
        lines = []
        counters = ",,,,,"
        for f in frames:
            if f.can_id == self._counters.frame_id:
                v = self._counters.decode_raw(f.data)
                counters = (f"{v.CrcErrors},{v.CounterErrors},{v.LengthErrors},{v.Timeouts},"
                            f"{v.UnknownIds},{v.OutOfRange}")
        for f in frames:
            if f.can_id == self._cmd.frame_id:
                v = self._cmd.decode_raw(f.data)
                lines.append(f"{t_ns},cmd,{v.CycleEcho},{v.I_Front_mA},{v.I_Rear_mA},{v.CmdStatus},,,,,,,,,,,,,")
            elif f.can_id == self._status.frame_id:
                v = self._status.decode_raw(f.data)
                lvl = v.RoadLevel
                cls = _CLASS_NAMES[lvl] if 0 <= lvl < 8 else "unknown"
                lines.append(f"{t_ns},status,,,,,{lvl},{cls},{v.SensorUsed},{v.ClassifierError},"
                             f"{v.LogGdEstimate},{v.Beta},{v.FaultBits},{counters}")
        return lines

    def write(self, t_ns: int, frames: list[Frame]) -> None:
        lines = self.rows_of(t_ns, frames)
        self.rows += len(lines)
        if self.out is not None and lines:
            self.out.write("\n".join(lines) + "\n")


# ---------------------------------------------------------------------------------- replay
def ecu_sent_ids(db=None) -> frozenset[int]:
    """11-bit IDs the DBC lists with sender ECU (the frames a replay reproduces)."""
    return _sent_ids("ECU", db)


def plant_sent_ids(db=None) -> frozenset[int]:
    """11-bit IDs the DBC lists with sender PLANT (the frames that bound the compared interval)."""
    return _sent_ids("PLANT", db)


def _sent_ids(node: str, db) -> frozenset[int]:
    import dbc

    db = dbc.load_database() if db is None else db
    return frozenset(m.frame_id for m in db.messages if node in m.senders and not m.is_extended_frame)


def replay_log(path: str | Path, app, *, decisions: IO[str] | None = None, compare: bool = True,
               cycle_ns: int | None = None, db=None, strict: bool = False,
               progress: Callable[[int, float | None, float], None] | None = None) -> ReplayResult:
    """Run ``app`` (an :class:`ecu.app.EcuApp`) over the log at ``path``.

    Parameters
    ----------
    path : str or Path
        ``.log`` (candump -L), ``.asc``, ``.blf`` or any suffix ``can.LogReader`` knows.
    app : object with ``step(t_ns, frames) -> frames``
        A freshly reset ECU app.
    decisions : text stream, optional
        Receives the decisions CSV; None writes none (rows are still counted).
    compare : bool
        Compare the produced ECU frames with the logged ones.
    cycle_ns : int, optional
        Control cycle of the cycle clock [ns]; default ``app.config.cycle_ns`` or 2 ms.
    progress : callable(frames_read, fraction, sim_s), optional
        Called every :data:`PROGRESS_EVERY` frames and once at the end: frames read, the
        share of the file read (None when unknown) and the app's time [s].
    strict : bool
        A log that ended early (see :func:`tools.logs.reader.read_log_frames`) raises
        :class:`ReplayError` after its last whole frame; by default the replay goes to that
        frame and ``result.ended_early`` says why.

    Raises
    ------
    ReplayError
        The log cannot be read or holds a malformed line (the message names the line).
    """
    from ecu.drive import CYCLE_NS, LockstepDriver

    if cycle_ns is None:
        cycle_ns = getattr(getattr(app, "config", None), "cycle_ns", CYCLE_NS)
    res = ReplayResult()
    driver = LockstepDriver(app, cycle_ns=cycle_ns, db=db)
    writer = DecisionWriter(decisions, db)
    ecu_ids = ecu_sent_ids(db)
    plant_ids = plant_sent_ids(db)
    logged: deque[tuple[int, Frame]] = deque()
    replayed: deque[tuple[int, Frame]] = deque()

    def settle() -> None:
        while logged and replayed:
            (n, lf), (t, rf) = logged.popleft(), replayed.popleft()
            if lf == rf:
                res.matches += 1
            else:
                if res.first_mismatch is None:
                    res.first_mismatch = Mismatch(res.matches + res.mismatches, n, t, lf, rf)
                res.mismatches += 1

    t0 = time.perf_counter()
    push = driver.push
    n = 0
    where = [0]
    size = Path(path).stat().st_size if progress is not None else 0

    def report() -> None:
        progress(n, min(where[0] / size, 1.0) if size and where[0] else None, max(driver.last_t_ns, 0) * 1e-9)

    for f in read_log_frames(path, res.skipped, error=ReplayError,
                             ended_early=None if strict else res.ended_early, position=where):
        n += 1
        if progress is not None and n % PROGRESS_EVERY == 0:
            report()  # before the ECU frames' early continue: every frame counts towards progress
        std = not f.is_extended_id and not f.is_error_frame
        if std and f.can_id in ecu_ids:
            res.ecu_frames_logged += 1
            if res.plant_first_frame is None:
                res.ecu_outside_before += 1  # the ECU before any plant: nothing it answered
            elif compare:
                logged.append((n, f))
                settle()
            continue
        if std and f.can_id in plant_ids:
            if res.plant_first_frame is None:
                res.plant_first_frame = n
            res.plant_last_frame = n
        res.frames_to_ecu += 1
        out = push(f)
        if out is not None:
            t = driver.last_t_ns
            if res.first_step_s is None:
                res.first_step_s = t * 1e-9
            res.last_step_s = t * 1e-9
            res.ecu_frames_replayed += len(out)
            writer.write(t, out)
            if compare:
                replayed.extend((t, g) for g in out)
                settle()
    if progress is not None:
        where[0] = size
        report()
    res.frames_read = n
    res.steps = driver.steps
    res.decisions = writer.rows
    res.sim_time_s = max(driver.last_t_ns, 0) * 1e-9
    if compare:
        # logged ECU frames after the plant's last frame that the replay did not answer with
        # are the ECU's own wall-clock steps: outside the interval the plant covered
        last = res.plant_last_frame or 0
        while logged and logged[-1][0] > last and not replayed:
            logged.pop()
            res.ecu_outside_after += 1
        if res.ended_early and not logged:
            res.replayed_after_cut = len(replayed)  # the log's end cut off what answered its last frames
            replayed.clear()
        # what is left over on one side has no counterpart on the other
        leftovers = len(logged) + len(replayed)
        if leftovers and res.first_mismatch is None:
            if logged:
                k, lf = logged[0]
                res.first_mismatch = Mismatch(res.matches, k, None, lf, None)
            else:
                t, rf = replayed[0]
                res.first_mismatch = Mismatch(res.matches, None, t, None, rf)
        res.mismatches += leftovers
    res.wall_s = time.perf_counter() - t0
    return res
