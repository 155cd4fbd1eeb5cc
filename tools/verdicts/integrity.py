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
        in_log = len(log.messages[msg.name]) if msg.name in log.messages else 0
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


def _plant_cycles(a_rows: np.ndarray, a_counter: np.ndarray, c_rows: np.ndarray, c_echo: np.ndarray,
                  c_mask: np.ndarray, cycle_ns: int, b_rows: np.ndarray | None = None,
                  b_alive: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The valid axle frames that are plant cycles by the cycle rule, and their cycle numbers.

    The rule is the lockstep logger's (:class:`tools.sil.logger.SimTimeStamper`, through
    :class:`ecu.drive.CycleClock`): a counter 1..64 cycles ahead, one more per valid body frame
    (``b_rows``, ``b_alive``: rows and E2E alive counters) since the last cycle taken, is a new
    cycle; a repeated, stale or jumping one is none (another sender's frame), unless the ECU's
    next command echoes it: then the ECU took it as a new time base (a restarted plant) and so
    does this check.

    Returns
    -------
    (index, cycle) : ndarray of int64
        Indices into the axle arrays, in log order, and each frame's cycle number.
    """
    from ecu.drive import CycleClock

    clock = CycleClock(cycle_ns)
    events = sorted([(int(r), 0, j) for j, r in enumerate(a_rows.tolist())]
                    + [(int(r), 1, j) for j, r in enumerate(c_rows.tolist())]
                    + ([] if b_rows is None else [(int(r), 2, j) for j, r in enumerate(b_rows.tolist())]))
    refused: dict[int, int] = {}  # counter -> index of the axle frame that carried it
    index: list[int] = []
    cycle: list[int] = []
    for _, kind, j in events:
        if kind == 0:
            c = int(a_counter[j])
            if clock.t_ns(c) is not None:
                refused.clear()
                index.append(j)
                cycle.append(clock.cycles)
            else:
                refused[c] = j
        elif kind == 2:
            clock.hear_body(int(b_alive[j]))
        elif refused:
            e, m = int(c_echo[j]), int(c_mask[j])
            taken = next((c for c in refused if c & m == e), None)
            if taken is not None:  # the ECU took a refused counter as a new time base
                clock.rebase(taken)
                index.append(refused[taken])
                cycle.append(clock.cycles)
                refused.clear()
    return np.asarray(index, dtype=np.int64), np.asarray(cycle, dtype=np.int64)


def _commands(log) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The valid commands in log order, plain and SecOC-secured alike: rows, the cycle each
    echoes (CycleEcho, or the secured variant's 8-bit FreshnessValue), its mask, times, and
    the count of invalid ones."""
    import dbc as _dbc

    parts = []
    invalid = 0
    for name, signal, mask in ((_dbc.MSG_DAMPER_CMD, "CycleEcho", 0xFFFF),
                               (_dbc.MSG_DAMPER_CMD_SECURED, "FreshnessValue", 0xFF)):
        m = log[name]
        ok = m.valid
        invalid += int(np.count_nonzero(~ok))
        parts.append((m.row[ok], m.raw(signal)[ok], np.full(int(ok.sum()), mask, dtype=np.int64), m.t_s[ok]))
    rows = np.concatenate([p[0] for p in parts])
    order = np.argsort(rows, kind="stable")
    return (rows[order], np.concatenate([p[1] for p in parts])[order],
            np.concatenate([p[2] for p in parts])[order], np.concatenate([p[3] for p in parts])[order], invalid)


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
    import dbc as _dbc

    axle, body = log[_dbc.MSG_ACCEL_AXLE], log[_dbc.MSG_ACCEL_BODY]
    ok_a, ok_b = axle.valid, body.valid
    c_rows, echo, mask, c_t, c_invalid = _commands(log)
    keep, cycles = _plant_cycles(axle.row[ok_a], axle.raw("CycleCounter")[ok_a], c_rows, echo, mask,
                                 round(cycle_s * 1e9), body.row[ok_b], body.raw("E2E_Counter")[ok_b])
    refused = np.ones(int(ok_a.sum()), dtype=bool)
    refused[keep] = False
    r_t, r_counter = axle.t_s[ok_a][refused], axle.raw("CycleCounter")[ok_a][refused]
    a_rows = axle.row[ok_a][keep]
    a_counter = axle.raw("CycleCounter")[ok_a][keep]
    a_t = axle.t_s[ok_a][keep]
    first_t: dict[int, float] = {}
    for k, t in zip(cycles.tolist(), a_t.tolist()):
        first_t.setdefault(k, t)
    before = np.searchsorted(a_rows, c_rows) - 1  # the newest plant cycle before each command
    in_time: set[int] = set()
    answered: set[int] = set()
    unmatched = 0
    realtime = mode == "realtime"
    for i, e, m, t in zip(before.tolist(), echo.tolist(), mask.tolist(), c_t.tolist()):
        if i < 0:
            unmatched += 1
            continue
        age = (int(a_counter[i]) - e) & m
        target = int(cycles[i]) - age
        if age > MAX_ECHO_AGE_CYCLES or target not in first_t:
            unmatched += 1
            continue
        answered.add(target)
        if realtime:
            if t - first_t[target] <= cycle_s + STAMP_SLACK_S:
                in_time.add(target)
        elif age == 0:
            in_time.add(target)
    plant_cycles = len(first_t)
    missing = sorted(set(first_t) - answered)
    late = len(answered - in_time)
    return {"mode": mode, "plant_cycles": plant_cycles, "axle_frames_invalid": int(np.count_nonzero(~ok_a)),
            "commands": int(len(c_rows)), "commands_invalid": c_invalid,
            "answered_in_time": len(in_time), "late": late, "missing": len(missing),
            "deadline_misses": late + len(missing),
            "first_missing_t_s": None if not missing else round(first_t[missing[0]], 6),
            "unmatched_commands": unmatched,
            "axle_frames_refused": int(refused.sum()),
            "first_refused": None if not refused.any() else
            {"t_s": round(float(r_t[0]), 6), "counter": int(r_counter[0])}}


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
        ``read(log_path)`` -> the decoded log (default :func:`tools.logs.table.read_bus_log`;
        the run passes its cached read, so a long run's log is decoded and held once).

    Returns
    -------
    dict
        ``log``, ``frames`` (:func:`frames_check`), ``commands`` (:func:`commands_check`),
        ``nodes`` (their own counters), ``failures`` (one line each) and ``ok``.
    """
    from tools.logs.reader import LogReadError
    from tools.logs.table import read_bus_log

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
        log = (read or read_bus_log)(log_path)
    except (LogReadError, OSError) as exc:
        out["log"]["error"] = " ".join(str(exc).split()) or type(exc).__name__
        out["failures"] = [f"the bus log cannot be read ({out['log']['error']}): nothing of the run can be checked"]
        out["ok"] = False
        return out
    out["log"].update(readable=True, frames=log.n_frames)
    out["frames"] = frames_check(log, {"plant": plant, "ecu": ecu}, db)
    out["commands"] = commands_check(log, mode=mode, cycle_s=cycle_s)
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
