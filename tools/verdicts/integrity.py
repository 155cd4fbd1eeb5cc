"""Run integrity from the bus log: frames lost, plant cycles without their command, a silent ECU.

A run tells the truth only when its log holds what happened. :func:`check_run` makes three
checks on the decoded bus log (:func:`tools.logs.table.read_bus_log`), each with the nodes'
own counters reported beside it, never instead of it:

- **frames**: per message, the frames its sender (the DBC's sender node) says it put on the
  bus (``frames_sent_bus`` of that node's stats file) against the frames with that ID in the
  log. Frames sent and not logged are *lost*; frames logged and not sent came from another
  sender (a restarted node, a fault injector, a masquerade) and are *extra*. A node whose
  stats file is missing has sent an *unknown* number of frames: the loss is unknown (None),
  never 0. Frames a node failed to send (its bus refused them or was lost) are counted too.
- **commands**: every plant cycle in the log (a PLANT_AccelAxle with the right length and
  E2E CRC whose CycleCounter is a new cycle by the cycle rule, :mod:`ecu.cycle_rule` through
  :class:`ecu.drive.CycleClock`, as the lockstep logger reads it, the valid PLANT_AccelBody
  frames of the log widening its step as they widen the ECU's: a repeated, stale or jumping
  counter is another sender's frame, no cycle, unless the ECU takes it as a new time base)
  must be answered by a valid
  ECU_DamperCmd whose CycleEcho is that cycle's counter (SecOC on: an ECU_DamperCmdSecured
  whose FreshnessValue is its low 8 bits), in time:
  in lockstep before the plant's next cycle (the plant starts it only after the command or
  its wall-clock timeout), in realtime within one cycle of the axle frame by the log's
  timestamps. A cycle with no command is *missing*, one answered only later *late*; both
  are deadline misses. The plant's own miss counter is reported beside.
- **axle frames refused**: a verdict must not share the bug of the node it judges, so the
  rule's refusals are counted, not trusted: the valid PLANT_AccelAxle frames of the log that
  no plant cycle took (``axle_frames_refused``, the first one's time and counter). When the
  log holds no axle frame of another sender (the plant's ``frames_sent_bus`` accounts for
  all of them: no injector, no attack), every one is the plant's and a refused one is a plant
  cycle the check could not judge: a failure. With another sender's axle frames in the log
  (a fault injector, ``cdc-sil attack``/``fuzz``), refusals are expected and only reported.
- **ECU alive**: the plant ran cycles and the ECU answered at least one.

:func:`check_run` returns a JSON-ready dict whose ``failures`` are one-line statements of
what went wrong (empty: the run kept its integrity).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any, Mapping

import numpy as np

#: a command's CycleEcho at most this many cycles behind the newest plant cycle still
#: answers a cycle of this run (older: it answers nothing here); realtime plants take
#: commands up to 50 cycles old
MAX_ECHO_AGE_CYCLES = 50
#: the log's timestamp resolution (candump -L: microseconds) as slack on the realtime deadline [s]
STAMP_SLACK_S = 1e-6
#: nodes by the DBC's sender names, as their stats files name them
NODE_OF_SENDER = {"PLANT": "plant", "ECU": "ecu"}
_AXLE = "PLANT_AccelAxle"


def _stat(stats: Mapping[str, Any] | None, *keys: str) -> Any:
    """``stats[k0][k1]...`` or None where a level is missing (a missing file is None)."""
    cur: Any = stats
    for k in keys:
        if not isinstance(cur, Mapping) or k not in cur:
            return None
        cur = cur[k]
    return cur


def frames_check(log, stats: Mapping[str, Mapping[str, Any] | None], db=None) -> dict[str, Any]:
    """Frames sent by each node against frames in the log, per message (see the module doc).

    Parameters
    ----------
    log : tools.logs.table.BusLog
    stats : mapping
        ``{"plant": plant.json, "ecu": ecu.json}`` as dicts, None for a missing file.
    db : cantools Database, optional
        The matrix (senders of each message); default the packaged one.
    """
    import dbc as _dbc

    db = _dbc.load_database() if db is None else db
    by_message: dict[str, dict[str, Any]] = {}
    outside: dict[str, int] = {}
    for msg in db.messages:
        sender = msg.senders[0] if msg.senders else None
        node = NODE_OF_SENDER.get(sender or "")
        in_log = log.count(msg.name)
        if node is None:  # a message no node of the run sends (a tester's): nothing to lose
            if in_log:
                outside[msg.name] = in_log
            continue
        sent = None
        if node is not None:
            sent_map = _stat(stats.get(node), "frames_sent_bus")
            if isinstance(sent_map, Mapping):
                sent = int(sent_map.get(msg.name, 0))
        row = {"sender": node, "sent": sent, "in_log": in_log,
               "missing": None if sent is None else max(sent - in_log, 0),
               "extra": None if sent is None else max(in_log - sent, 0)}
        by_message[msg.name] = row
    unknown = sorted(n for n, r in by_message.items() if r["sent"] is None)
    missing = {n: r["missing"] for n, r in by_message.items() if r["missing"]}
    send_errors = {node: _stat(stats.get(node), "send_errors") for node in ("plant", "ecu")}
    return {"by_message": by_message,
            "missing_total": None if unknown else sum(missing.values()),
            "missing_known": sum(missing.values()),
            "missing_by_message": missing,
            "extra_total": sum(r["extra"] or 0 for r in by_message.values()) + sum(outside.values()),
            "outside_senders_in_log": outside,
            "unknown": unknown,
            "unknown_ids_in_log": sum(log.unknown_ids.values()),
            "send_errors": send_errors}


class CommandsCheck:
    """Plant cycles against the commands that answered them, in one pass over the log in
    log order (see the module doc), in bounded memory: fed block after block
    (:func:`tools.logs.table.scan_bus_log`), it keeps the cycles a command may still answer
    (:data:`MAX_ECHO_AGE_CYCLES`), not the log.

    The cycle rule is the lockstep logger's (:class:`tools.sil.logger.SimTimeStamper`,
    through :class:`ecu.drive.CycleClock`): a counter 1..64 cycles ahead, one more per valid
    body frame since the last cycle taken, is a new cycle; a repeated, stale or jumping one
    is none (another sender's frame), unless the ECU's next command echoes it: then the ECU
    took it as a new time base (a restarted plant) and so does this check. A command is
    matched against the newest plant cycle before it in the log; while refused axle frames
    may still become that cycle (a later command may take one as a new time base), the
    commands after them wait.

    Parameters
    ----------
    mode : str
        ``"lockstep"`` or ``"realtime"`` (:func:`commands_check`).
    cycle_s : float
        The control cycle [s].
    """

    def __init__(self, *, mode: str, cycle_s: float = 0.002) -> None:
        import dbc as _dbc
        from ecu.drive import CycleClock

        self.mode, self.cycle_s = mode, cycle_s
        self._axle, self._body = _dbc.MSG_ACCEL_AXLE, _dbc.MSG_ACCEL_BODY
        #: the commands' messages, the signal with the cycle each answers and its mask
        self._commands = ((_dbc.MSG_DAMPER_CMD, "CycleEcho", 0xFFFF),
                          (_dbc.MSG_DAMPER_CMD_SECURED, "FreshnessValue", 0xFF))
        self.names = frozenset((self._axle, self._body) + tuple(c[0] for c in self._commands))
        self._clock = CycleClock(round(cycle_s * 1e9))
        self._refused: dict[int, tuple[int, int, float]] = {}  # counter -> (axle index, row, t), in order heard
        self._pending: list[tuple[int, int, int, float]] = []  # commands (row, echo, mask, t) waiting
        self._last: tuple[int, int, int] | None = None  # newest plant cycle: (row, counter, cycle)
        self._first_t: dict[int, float] = {}  # cycles a command may still answer -> their first axle time
        self._open: deque[int] = deque()  # the same cycles, in order (cycles only grow)
        self._answered: set[int] = set()
        self._in_time: set[int] = set()
        self._axles = 0  # valid axle frames seen (their index)
        self.plant_cycles = self.kept = self.missing = self.late = self.unmatched = 0
        self.axle_invalid = self.commands = self.commands_invalid = 0
        self._first_missing: tuple[int, float] | None = None  # (cycle, t)
        self._first_refused: tuple[int, float, int] | None = None  # (axle index, t, counter)

    def feed(self, rows: Mapping[str, Any]) -> None:
        """The next block's frames: ``{name: MessageRows}`` of the axle, body and command messages."""
        events = []  # (rows, kind, columns): 0 axle, 1 command, 2 body, as arrays of the valid frames
        axle = rows.get(self._axle)
        if axle is not None:
            ok = axle.valid
            self.axle_invalid += int(np.count_nonzero(~ok))
            events.append((axle.row[ok], 0, (axle.raw("CycleCounter")[ok], axle.t_s[ok])))
        body = rows.get(self._body)
        if body is not None:
            ok = body.valid
            events.append((body.row[ok], 2, (body.raw("E2E_Counter")[ok],)))
        for name, signal, mask in self._commands:
            m = rows.get(name)
            if m is not None:
                ok = m.valid
                self.commands_invalid += int(np.count_nonzero(~ok))
                self.commands += int(np.count_nonzero(ok))
                events.append((m.row[ok], 1, (m.raw(signal)[ok], np.full(int(ok.sum()), mask), m.t_s[ok])))
        if not events:
            return
        row = np.concatenate([e[0] for e in events])
        order = np.argsort(row, kind="stable")
        kind = np.concatenate([np.full(len(e[0]), e[1], dtype=np.int8) for e in events])[order]
        # the columns of every kind, padded to three, in the events' order
        cols = [np.concatenate([(e[2] + (np.zeros(len(e[0])),) * 3)[i].astype(np.float64) for e in events])[order]
                for i in range(3)]
        for r, k, a, b, c in zip(row[order].tolist(), kind.tolist(), cols[0].tolist(), cols[1].tolist(),
                                 cols[2].tolist()):
            if k == 0:
                self._axle_frame(r, int(a), b)
            elif k == 2:
                self._clock.hear_body(int(a))
            else:
                self._command(r, int(a), int(b), c)

    def _axle_frame(self, row: int, counter: int, t: float) -> None:
        j = self._axles
        self._axles += 1
        if self._clock.t_ns(counter) is not None:
            for cmd in self._pending:  # they came before this cycle, after the last one
                self._match(cmd, self._last)
            self._pending = []
            self._take(row, counter, t)
            return
        old = self._refused.get(counter)
        if old is not None:  # the same counter again: the earlier frame can be no cycle now
            self._refuse(old[0], old[2], counter)
        self._refused[counter] = (j, row, t)

    def _command(self, row: int, echo: int, mask: int, t: float) -> None:
        cmd = (row, echo, mask, t)
        if not self._refused:
            self._match(cmd, self._last)
            return
        taken = next((c for c in self._refused if c & mask == echo), None)
        if taken is None:
            self._pending.append(cmd)
            return
        j, a_row, a_t = self._refused.pop(taken)  # the ECU took a refused counter as a new time base
        self._clock.rebase(taken)
        before = self._last
        now = (a_row, taken, self._clock.cycles)
        self._open_cycle(now[2], a_t)
        for p in self._pending:  # the commands after the taken frame answer against it
            self._match(p, now if a_row < p[0] else before)
        self._pending = []
        self._match(cmd, now)
        self._take(a_row, taken, a_t)

    def _take(self, row: int, counter: int, t: float) -> None:
        """A plant cycle (by the rule or a rebase): the refused frames before it are no cycle."""
        for c, (j, _r, rt) in self._refused.items():
            self._refuse(j, rt, c)
        self._refused.clear()
        cycle = self._clock.cycles
        self.kept += 1
        self._last = (row, counter, cycle)
        self._open_cycle(cycle, t)
        self._settle(cycle - MAX_ECHO_AGE_CYCLES)

    def _open_cycle(self, cycle: int, t: float) -> None:
        if cycle not in self._first_t:
            self._first_t[cycle] = t
            self._open.append(cycle)

    def _refuse(self, j: int, t: float, counter: int) -> None:
        if self._first_refused is None or j < self._first_refused[0]:
            self._first_refused = (j, t, counter)

    def _match(self, cmd: tuple[int, int, int, float], last: tuple[int, int, int] | None) -> None:
        """The command ``cmd`` against ``last``, the newest plant cycle before it."""
        _row, e, m, t = cmd
        if last is None:
            self.unmatched += 1
            return
        age = (last[1] - e) & m
        target = last[2] - age
        if age > MAX_ECHO_AGE_CYCLES or target not in self._first_t:
            self.unmatched += 1
            return
        self._answered.add(target)
        if self.mode == "realtime":
            if t - self._first_t[target] <= self.cycle_s + STAMP_SLACK_S:
                self._in_time.add(target)
        elif age == 0:
            self._in_time.add(target)

    def _settle(self, below: int | None) -> None:
        """Count the cycles before ``below`` (None: all), which no later command can answer."""
        opened = self._open
        while opened and (below is None or opened[0] < below):
            cycle = opened.popleft()
            t = self._first_t.pop(cycle)
            self.plant_cycles += 1
            if cycle not in self._answered:
                self.missing += 1
                if self._first_missing is None or cycle < self._first_missing[0]:
                    self._first_missing = (cycle, t)
            elif cycle not in self._in_time:
                self.late += 1
            self._answered.discard(cycle)
            self._in_time.discard(cycle)

    def result(self) -> dict[str, Any]:
        """The figures of :func:`commands_check` (the log's end: what still waits is settled)."""
        for cmd in self._pending:
            self._match(cmd, self._last)
        self._pending = []
        for c, (j, _r, t) in self._refused.items():
            self._refuse(j, t, c)
        self._refused.clear()
        self._settle(None)
        refused = self._axles - self.kept
        first = self._first_refused
        return {"mode": self.mode, "plant_cycles": self.plant_cycles, "axle_frames_invalid": self.axle_invalid,
                "commands": self.commands, "commands_invalid": self.commands_invalid,
                "answered_in_time": self.plant_cycles - self.missing - self.late, "late": self.late,
                "missing": self.missing, "deadline_misses": self.late + self.missing,
                "first_missing_t_s": None if self._first_missing is None else round(self._first_missing[1], 6),
                "unmatched_commands": self.unmatched,
                "axle_frames_refused": refused,
                "first_refused": None if not refused or first is None else
                {"t_s": round(float(first[1]), 6), "counter": int(first[2])}}


def commands_check(log, *, mode: str, cycle_s: float = 0.002) -> dict[str, Any]:
    """Plant cycles against the commands that answered them (see the module doc).

    Parameters
    ----------
    log : tools.logs.table.BusLog
    mode : str
        ``"lockstep"`` (in time = before the plant's next cycle in the log) or
        ``"realtime"`` (in time = within ``cycle_s`` of the axle frame's timestamp).
    cycle_s : float
        The control cycle [s].
    """
    check = CommandsCheck(mode=mode, cycle_s=cycle_s)
    check.feed({name: log[name] for name in check.names})
    return check.result()


def read_run_log(log_path: str | Path, *, mode: str, cycle_s: float = 0.002, keep=None, db=None):
    """A run's bus log in one pass, in bounded memory: ``(log, commands)``.

    ``log`` (:func:`tools.logs.table.scan_bus_log`) holds the messages of ``keep`` whole
    (default :data:`tools.verdicts.tracking.TRACKING_MESSAGES`: truth, status and speed, a
    few frames a second) and counts every message; the per-cycle ones stream through
    :class:`CommandsCheck`, whose figures are ``commands`` (:func:`commands_check`'s).
    """
    from tools.logs.table import scan_bus_log
    from tools.verdicts.tracking import TRACKING_MESSAGES

    check = CommandsCheck(mode=mode, cycle_s=cycle_s)
    log = scan_bus_log(log_path, db, keep=TRACKING_MESSAGES if keep is None else keep, consumers=[check])
    return log, check.result()


def check_run(log_path: str | Path, *, mode: str, plant: Mapping[str, Any] | None,
              ecu: Mapping[str, Any] | None, logger: Mapping[str, Any] | None = None,
              cycle_s: float = 0.002, db=None, read=None) -> dict[str, Any]:
    """Every integrity check of a run from its bus log, the nodes' counters beside them.

    Parameters
    ----------
    log_path : str or Path
        The run's bus log (any format :func:`tools.logs.table.read_bus_log` reads).
    mode : str
        ``"lockstep"`` or ``"realtime"``.
    plant, ecu, logger : dict or None
        The nodes' stats files as read (None: the file is missing or unreadable).
    cycle_s : float
        The control cycle [s].
    read : callable, optional
        ``read(log_path, mode=, cycle_s=)`` -> ``(log, commands)`` as :func:`read_run_log`
        gives them (its default; the run passes its cached read, so a long run's log is
        read once for the verdict, the tracking and the plots).

    Returns
    -------
    dict
        ``log``, ``frames`` (:func:`frames_check`), ``commands`` (:func:`commands_check`),
        ``nodes`` (their own counters), ``failures`` (one line each) and ``ok``.
    """
    from tools.logs.reader import LogReadError

    nodes = {"plant_deadline_misses": _stat(plant, "app", "deadline_misses"),
             "plant_realtime_deadline_misses": _stat(plant, "realtime_deadline_misses"),
             "ecu_steps": _stat(ecu, "steps"),
             "ecu_self_steps": _stat(ecu, "self_steps"),
             "logger_received": _stat(logger, "frames_total"),
             "logger_written": _stat(logger, "written"),
             "stats_files_missing": [n for n, s in (("plant", plant), ("ecu", ecu), ("logger", logger))
                                     if s is None]}
    out: dict[str, Any] = {"log": {"path": str(log_path), "readable": False, "frames": None, "error": None},
                           "frames": None, "commands": None, "nodes": nodes}
    try:
        if read is None:
            log, commands = read_run_log(log_path, mode=mode, cycle_s=cycle_s, db=db)
        else:
            log, commands = read(log_path, mode=mode, cycle_s=cycle_s)
    except (LogReadError, OSError) as exc:
        out["log"]["error"] = " ".join(str(exc).split()) or type(exc).__name__
        out["failures"] = [f"the bus log cannot be read ({out['log']['error']}): nothing of the run can be checked"]
        out["ok"] = False
        return out
    out["log"].update(readable=True, frames=log.n_frames)
    out["frames"] = frames_check(log, {"plant": plant, "ecu": ecu}, db)
    out["commands"] = commands
    out["failures"] = failures(out)
    out["ok"] = not out["failures"]
    return out


def failures(report: Mapping[str, Any]) -> list[str]:
    """One line per integrity failure of a :func:`check_run` report (empty: none)."""
    out: list[str] = []
    fr, cm = report["frames"], report["commands"]
    if fr["missing_by_message"]:
        detail = ", ".join(f"{n} {k}" for n, k in fr["missing_by_message"].items())
        out.append(f"{fr['missing_known']} frames lost: sent by the nodes, not in the log ({detail})")
    for node in sorted({fr["by_message"][n]["sender"] for n in fr["unknown"] if fr["by_message"][n]["sender"]}):
        out.append(f"frames sent by the {node}: unknown ({node}.json missing), so their loss cannot be checked")
    for node, n in fr["send_errors"].items():
        if n:
            out.append(f"{n} frames the {node} could not send (its bus refused them or was lost)")
    axle_row = fr["by_message"].get(_AXLE, {})
    if cm["axle_frames_refused"] and not axle_row.get("extra"):
        first = cm["first_refused"]
        out.append(f"{cm['axle_frames_refused']} valid {_AXLE} frames that no plant cycle took (first at "
                   f"t={first['t_s']} s, CycleCounter {first['counter']}), with no other sender's "
                   f"{_AXLE} in the log: the plant's own cycles, refused by the cycle rule")
    if cm["plant_cycles"] == 0:
        out.append("no plant cycle in the log (no valid PLANT_AccelAxle)")
    elif cm["commands"] == 0:
        out.append(f"the ECU made no steps: no ECU_DamperCmd in the log for {cm['plant_cycles']} plant cycles")
    elif cm["deadline_misses"]:
        out.append(f"{cm['deadline_misses']} of {cm['plant_cycles']} plant cycles without their command in time "
                   f"({cm['missing']} missing, {cm['late']} late; first at t={cm['first_missing_t_s']} s)"
                   if cm["missing"] else
                   f"{cm['deadline_misses']} of {cm['plant_cycles']} plant cycles answered late "
                   f"(after the plant's next cycle began)")
    return out
