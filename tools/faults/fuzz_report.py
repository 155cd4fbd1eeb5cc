"""What a fuzz run did, from its files: the checks and figures of ``cdc-sil fuzz``.

Inputs: the run's ``bus.log`` (every frame, in arrival order at the logger), the injector's
stats (frames by kind, each episode's first and last plant cycle), the ECU's, plant's and
logger's stats and the run's ``summary.json``. Time is the plant's simulated time: a frame's
time is the largest (unwrapped) CycleCounter of the PLANT_AccelAxle frames before it in the
log (the injector never sends a CycleCounter ahead of the plant's), so the figures do not
depend on the logger's stamping.

Deadlines (from the ECU configuration, stated in the report):

- flag: a fault shows on the next ECU_FaultCounters / ECU_Status after it, within one status
  period plus two cycles;
- failsafe: sensor data unusable (a CRC storm puts the E2E state machine in INVALID after
  ``max_error_valid + 1`` errors, in the next step) -> the failsafe bit on ECU_DamperCmd
  within ``failsafe_hold_ns`` plus three cycles. The clock starts at the storm's first
  injection or at the last sample the log shows as usable, whichever is later: an injector
  that a loaded machine starves for a few cycles lets the inputs recover in between (eight
  clean frames empty the E2E window), and the ECU's hold rightly starts again. Which samples
  were usable comes from the log alone: every ECU input frame, in log order, through the E2E
  profile and state machine of :mod:`dbc.e2e` with the ECU's configuration
  (:attr:`LogTimeline.valid_samples`). A storm that never made the inputs unusable for longer
  than the deadline did not test the failsafe and fails as not delivered;
- recovery: valid frames again -> the failsafe bit clears within ``window_size`` frames
  (the errors leave the E2E window) plus ``recover_cycles`` valid cycles plus five cycles.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CYCLE_S = 0.002


@dataclass
class LogTimeline:
    """The ECU's outputs and the frame counts of one log, on the plant's simulated time."""

    commands: list[tuple[float, int, int, int, bool]] = field(default_factory=list)  # t, status, i_f, i_r, crc ok
    counters: list[tuple[float, dict[str, int]]] = field(default_factory=list)
    fault_bits: list[tuple[float, int]] = field(default_factory=list)
    frames_by_id: dict[str, int] = field(default_factory=dict)
    lines: int = 0
    error_frames: int = 0
    #: times of the PLANT_AccelAxle frames that made a usable sample: the axle frame fresh and
    #: E2E VALID, the latest body frame fresh, VALID and not older than one cycle
    valid_samples: list[float] = field(default_factory=list)


class _InputModel:
    """The E2E view of the ECU's sensor inputs over a log (see :attr:`LogTimeline.valid_samples`)."""

    def __init__(self) -> None:
        import dbc
        from dbc.e2e import E2EConfig, E2EState, E2EStatus, integrity, receiver_for
        from ecu.config import EcuConfig

        cfg = EcuConfig()
        e2e = E2EConfig(max_delta_counter=cfg.max_counter_jump)
        self._integrity = integrity
        self._ok = E2EStatus.OK
        self._usable = (E2EStatus.OK, E2EStatus.OKSOMELOST)
        self._valid = E2EState.VALID
        self._rx = {dbc.FRAME_IDS[n]: receiver_for(n, cfg.sensor_timeout_ns, e2e)
                    for n in (dbc.MSG_ACCEL_AXLE, dbc.MSG_ACCEL_BODY)}
        self.axle_id = dbc.FRAME_IDS[dbc.MSG_ACCEL_AXLE]
        self._cycle_ns = cfg.cycle_ns
        self._body_ok_ns: int | None = None  # the last body frame that was usable

    def take(self, can_id: int, data: bytes, t_ns: int) -> bool | None:
        """Feed one frame; for an axle frame whether it made a usable sample, else None."""
        rx = self._rx.get(can_id)
        if rx is None:
            return None
        status = self._integrity(rx.data_id, rx.length, data)
        r = rx.check_verified(t_ns, status, data[1] & 0x0F if status is self._ok else 0)
        ok = r.status in self._usable and r.state is self._valid and not r.timed_out
        if can_id != self.axle_id:
            if ok:
                self._body_ok_ns = t_ns
            elif r.status in self._usable:  # fresh but the window says INVALID: not usable
                self._body_ok_ns = None
            return None
        body = self._body_ok_ns
        return ok and body is not None and t_ns - body <= self._cycle_ns


def read_timeline(log_path: str | Path) -> LogTimeline:
    """Read a run's log (:func:`tools.logs.reader.read_log_frames`: every line must parse)."""
    import dbc
    from dbc.codec import RawCodec
    from dbc.e2e import DATA_IDS, check_crc
    from tools.logs.reader import read_log_frames
    from dbc.link.stats import id_names

    codec = RawCodec()
    names = id_names()
    axle, cmd = codec[dbc.MSG_ACCEL_AXLE], codec[dbc.MSG_DAMPER_CMD]
    fc, st = codec[dbc.MSG_FAULT_COUNTERS], codec[dbc.MSG_ECU_STATUS]
    i_ctr = axle.index("CycleCounter")
    i_cs, i_f, i_r = cmd.index("CmdStatus"), cmd.index("I_Front_mA"), cmd.index("I_Rear_mA")
    i_fb = st.index("FaultBits")
    fc_names = [n for n in fc.signal_names if not n.startswith("E2E")]
    tl = LogTimeline()
    inputs = _InputModel()
    cycles, last = -1, None
    for f in read_log_frames(log_path):
        tl.lines += 1
        if f.is_error_frame:
            tl.error_frames += 1
        cid = 0 if f.is_error_frame else f.can_id  # an error frame has no ID of its own
        key = names.get(cid, f"0x{cid:03X}") if not f.is_extended_id else f"0x{cid:03X}"
        tl.frames_by_id[key] = tl.frames_by_id.get(key, 0) + 1
        if f.is_extended_id or f.is_error_frame:
            continue
        data = f.data
        if cid == axle.frame_id and len(data) == axle.length and check_crc(DATA_IDS[axle.name], data):
            ctr = axle.decode_raw(data)[i_ctr]
            if last is None:
                cycles, last = max(cycles, 0), ctr
            else:
                delta = (ctr - last) & 0xFFFF
                if 0 < delta < 0x8000:
                    cycles += delta
                    last = ctr
        t = max(cycles, 0) * CYCLE_S
        if inputs.take(cid, data, max(cycles, 0) * 2_000_000):
            tl.valid_samples.append(t)
        if cid == axle.frame_id:
            continue
        if cid == cmd.frame_id and len(data) == cmd.length:
            v = cmd.decode_raw(data)
            tl.commands.append((t, v[i_cs], v[i_f], v[i_r], check_crc(DATA_IDS[cmd.name], data)))
        elif cid == fc.frame_id and len(data) == fc.length:
            v = fc.decode_raw(data)
            tl.counters.append((t, {n: v[fc.index(n)] for n in fc_names}))
        elif cid == st.frame_id and len(data) == st.length:
            tl.fault_bits.append((t, st.decode_raw(data)[i_fb]))
    return tl


#: ECU_FaultCounters signal -> the ECU app's fault key
APP_FAULT_OF = {"UnknownIds": "unknown_id", "LengthErrors": "wrong_length", "CrcErrors": "crc",
                "CounterErrors": "counter", "OutOfRange": "out_of_range", "Timeouts": "timeout"}


def app_count_times(log_path: str | Path) -> list[tuple[float, dict[str, int]]]:
    """When the ECU counted each fault: the log replayed through a fresh ECU app.

    The hub gives every receiver one total order and the log keeps the order of the frames the
    ECU consumes, so :class:`ecu.drive.LockstepDriver` (the node's own step rule) reproduces the
    ECU's steps; returns ``(t_s, faults)`` at every step where a count changed. This separates
    the ECU's reaction (the count) from the injector's timing (a frame that reaches the ECU
    late, with a stale alive counter, is counted as a counter error instead).
    """
    from ecu.app import EcuApp
    from ecu.config import EcuConfig
    from ecu.drive import LockstepDriver
    from ecu.classifier.tables import load_transfer_tables
    import dbc
    from tools.logs.reader import read_log_frames

    app = EcuApp(EcuConfig(), load_transfer_tables())
    drv = LockstepDriver(app)
    own = {dbc.FRAME_IDS[n] for n in (dbc.MSG_DAMPER_CMD, dbc.MSG_ECU_STATUS, dbc.MSG_FAULT_COUNTERS)}
    out: list[tuple[float, dict[str, int]]] = []
    last: dict[str, int] = dict(app.faults)
    for f in read_log_frames(log_path):
        if f.can_id in own and not f.is_extended_id:
            continue
        if drv.push(f) is not None and app.faults != last:
            last = dict(app.faults)
            out.append((drv.last_t_ns * 1e-9, last))
    return out


def deadlines_s(cfg) -> dict[str, float]:
    """The stated deadlines [s] for an :class:`ecu.config.EcuConfig` (module doc)."""
    from dbc.e2e import E2EConfig

    e = E2EConfig(max_delta_counter=cfg.max_counter_jump)
    cyc = cfg.cycle_ns * 1e-9
    return {"flag_s": round(cfg.status_period_ns * 1e-9 + 2 * cyc, 6),
            "failsafe_s": round(cfg.failsafe_hold_ns * 1e-9 + 3 * cyc, 6),
            "recovery_s": round((e.window_size + cfg.recover_cycles + 5) * cyc, 6)}


def _counter_at(tl: LogTimeline, t: float, sig: str, before: bool) -> tuple[float, int] | None:
    """The last counter record at or before ``t`` (before=True) or the first after ``t``."""
    if before:
        rec = [(tt, c[sig]) for tt, c in tl.counters if tt <= t]
        return rec[-1] if rec else (0.0, 0)
    rec = [(tt, c[sig]) for tt, c in tl.counters if tt > t]
    return rec[0] if rec else None


def analyse_episode(tl: LogTimeline, ep: dict, next_start_s: float | None, dl: dict[str, float],
                    counted: list[tuple[float, dict[str, int]]] | None = None) -> dict:
    """Counts, detection and (for crc_storm) failsafe entry and recovery of one episode.

    ``detect_s``: from the first injection to the first ECU_FaultCounters frame whose counter
    rose. With ``counted`` (:func:`app_count_times`) also ``counted_s`` (first injection to
    the ECU's first count) and ``flag_latency_s`` (that count to the frame showing it); the
    deadline applies to the latency, the ECU's part.
    """
    from tools.faults.inject import EXPECTED_COUNTER

    kind = ep["kind"]
    sig = EXPECTED_COUNTER[kind]
    first = ep.get("first_cycle")
    if kind == "burst" and ep.get("sim_start_cycle") is not None:
        first = ep["sim_start_cycle"]
    out: dict[str, Any] = {"kind": kind, "frames": ep["frames"], "counter": sig,
                           "late_cycles": ep.get("late_cycles", 0)}
    if not ep["frames"] or first is None:
        out.update(injected=False)
        return out
    last = ep.get("sim_end_cycle", ep.get("last_cycle")) or first
    t0, t1 = first * CYCLE_S, (last + 1) * CYCLE_S
    out.update(injected=True, start_s=round(t0, 4), end_s=round(t1, 4))
    _, base = _counter_at(tl, t0 - 1e-9, sig, before=True)
    horizon = next_start_s if next_start_s is not None else float("inf")
    after = [(tt, c[sig]) for tt, c in tl.counters if t0 <= tt < horizon]
    rise = next(((tt, v) for tt, v in after if v > base), None)
    final = after[-1][1] if after else base
    out["counter_before"] = base
    out["counter_after"] = final
    out["counter_delta"] = final - base
    out["counter_saturated"] = final >= 255
    # where the frames went: every counter's change over the episode (a frame that reaches
    # the ECU late, with a stale alive counter, counts as a counter error instead)
    if tl.counters:
        names = list(tl.counters[0][1])
        before_all = next((c for tt, c in reversed(tl.counters) if tt <= t0 - 1e-9), {n: 0 for n in names})
        after_all = next((c for tt, c in reversed(tl.counters) if tt < horizon), before_all)
        out["all_counter_deltas"] = {n: after_all[n] - before_all[n] for n in names
                                     if after_all[n] != before_all[n]}
    out["flagged"] = rise is not None
    out["detect_s"] = round(rise[0] - t0, 4) if rise else None
    out["detect_within_deadline"] = rise is not None and rise[0] - t0 <= dl["flag_s"] + 1e-9
    if counted is not None:
        key = APP_FAULT_OF[sig]
        base_app = next((c[key] for tt, c in reversed(counted) if tt < t0), 0)
        first_count = next((tt for tt, c in counted if tt >= t0 and c[key] > base_app), None)
        out["counted_s"] = None if first_count is None else round(first_count - t0, 4)
        if first_count is not None and rise is not None:
            # the first status frame after the count (the rise seen from the episode start may
            # be the same frame)
            shown = next((tt for tt, c in tl.counters if tt >= first_count and c[sig] > base), None)
            out["flag_latency_s"] = None if shown is None else round(shown - first_count, 4)
        else:
            out["flag_latency_s"] = None
        out["detect_within_deadline"] = out["flag_latency_s"] is not None and \
            out["flag_latency_s"] <= dl["flag_s"] + 1e-9
    bits = 0
    for tt, b in tl.fault_bits:
        if t0 <= tt <= t1 + dl["flag_s"]:
            bits |= b
    out["fault_bits_seen"] = bits
    cmds = [(tt, cs & 1) for tt, cs, _f, _r, _ok in tl.commands if t0 <= tt < horizon]
    out["failsafe_cycles"] = sum(fs for _t, fs in cmds)
    if kind == "crc_storm":
        entered = next((tt for tt, fs in cmds if fs), None)
        out["failsafe_entered_s"] = None if entered is None else round(entered - t0, 4)
        out.update(storm_failsafe(tl.valid_samples, t0, t1, entered, dl["failsafe_s"]))
        still = [tt for tt, fs in cmds if tt >= t1 and fs]
        cleared = next((tt for tt, fs in cmds if tt >= t1 and not fs and (not still or tt > still[-1])), None)
        out["recovery_s"] = None if cleared is None else round(cleared - t1, 4)
        out["recovery_within_deadline"] = cleared is not None and cleared - t1 <= dl["recovery_s"] + 1e-9
    return out


def storm_failsafe(valid_s: list[float], t0: float, t1: float, entered: float | None,
                   deadline_s: float) -> dict:
    """The failsafe verdict of a storm over ``[t0, t1)`` (module doc, "failsafe").

    ``valid_s``: the times of the usable samples (sorted); ``entered``: the first failsafe
    command at or after ``t0`` (None: none). The clock starts at ``t0`` or at the last usable
    sample before the entry, whichever is later. Without an entry, the longest stretch
    without a usable sample inside the storm decides: longer than the deadline, the ECU
    missed it; shorter, the storm was not delivered (the check fails either way).
    """
    import bisect

    eps = 1e-9
    if entered is not None:
        i = bisect.bisect_left(valid_s, entered + eps)  # samples at or before the entry
        start = max(t0, valid_s[i - 1]) if i else t0
        latency = entered - start
        return {"failsafe_clock_start_s": round(start - t0, 4), "failsafe_latency_s": round(latency, 4),
                "storm_delivered": True, "failsafe_within_deadline": latency <= deadline_s + eps}
    inside = [t for t in valid_s if t0 <= t < t1]
    edges = [t0] + inside + [t1]
    gap = max(b - a for a, b in zip(edges, edges[1:]))
    return {"failsafe_clock_start_s": None, "failsafe_latency_s": None,
            "longest_unusable_s": round(gap, 4), "storm_delivered": gap > deadline_s + eps,
            "failsafe_within_deadline": False}


def commands_per_cycle(log_path: str | Path) -> dict:
    """ECU_DamperCmd frames per plant cycle, from the decoded bus log (:func:`tools.logs.table.read_bus_log`).

    A command's cycle is its CycleEcho (unwrapped in log order: the 16-bit echo wraps every
    131 s); only frames with a right length and CRC count (what the plant would take). The
    rule (``ecu/app.py``): every CycleEcho at most once, also for the cycles the ECU answers
    on its own timing (each stands for the next plant cycle).

    Returns ``max_per_cycle``, ``cycles_answered``, ``answered_more_than_once`` (the first
    few such cycles with their counts), and the axle cycles (valid PLANT_AccelAxle
    CycleCounters) that got no command.
    """
    import numpy as np

    import dbc
    from tools.logs.table import read_bus_log

    log = read_bus_log(log_path)
    cmd = log[dbc.MSG_DAMPER_CMD]
    echo = cmd.raw("CycleEcho")[cmd.valid].astype(np.int64)
    axle = log[dbc.MSG_ACCEL_AXLE]
    ctr = axle.raw("CycleCounter")[axle.valid].astype(np.int64)

    def unwrap(x: np.ndarray) -> np.ndarray:
        if x.size == 0:
            return x
        step = np.diff(x)
        return x[0] + np.concatenate(([0], np.cumsum(np.where(step < -0x8000, step + 0x10000, step))))

    e = unwrap(echo)
    cycles, counts = np.unique(e, return_counts=True)
    twice = cycles[counts > 1]
    missing = np.setdiff1d(np.unique(unwrap(ctr)), cycles)
    return {"commands": int(e.size), "cycles_answered": int(cycles.size),
            "max_per_cycle": int(counts.max()) if counts.size else 0,
            "answered_more_than_once": {int(c): int(n) for c, n in zip(twice[:10], counts[counts > 1][:10])},
            "n_answered_more_than_once": int(twice.size),
            "axle_cycles_without_command": int(missing.size)}


def command_range(tl: LogTimeline, i_min_ma: int, i_max_ma: int) -> dict:
    """Every logged ECU_DamperCmd: currents inside [i_min, i_max] and an intact CRC."""
    bad = [(t, f, r) for t, _cs, f, r, _ok in tl.commands if not (i_min_ma <= f <= i_max_ma and i_min_ma <= r <= i_max_ma)]
    return {"count": len(tl.commands), "i_min_ma": i_min_ma, "i_max_ma": i_max_ma,
            "out_of_range": len(bad), "first_out_of_range": bad[0] if bad else None,
            "bad_crc": sum(1 for c in tl.commands if not c[4]),
            "min_ma": min((min(c[2], c[3]) for c in tl.commands), default=None),
            "max_ma": max((max(c[2], c[3]) for c in tl.commands), default=None)}


def frames_sent(plant: dict, ecu: dict, injector: dict) -> dict[str, int]:
    """Frames put on the bus per ID by the three senders (error frames arrive as ID 0x000)."""
    out: dict[str, int] = {}
    for stats in (plant, ecu, injector):
        for k, n in (stats or {}).get("frames_sent_bus", {}).items():
            out[k] = out.get(k, 0) + n
    err = (injector or {}).get("error_frames_sent", 0)
    if err:
        out["0x000"] = out.get("0x000", 0) + err
    return out


def load_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
