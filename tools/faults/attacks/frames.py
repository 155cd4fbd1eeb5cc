"""Frame attacks: a hostile bus client with CRC-valid frames and the next alive counters.

Each function runs one lockstep SIL run with an attacker on its hub
(:func:`tools.faults.attacks.sil.run_with_attacker`) and returns its figures, computed from
the bus log (the plant's and the ECU's own counters beside them):

- ``spoof_commands``: ECU_DamperCmd for every plant cycle, answering it before the ECU does;
- ``spoof_out_of_range``: the same spoofer with currents the plant must refuse (0 and 4095 mA,
  beyond the damper's range and the DBC's), judged from the valve targets the plant kept;
- ``spoof_commands_secoc``: the same with SecOC on (the attacker has no key: plain commands
  and the secured layout with a guessed MAC);
- ``replay_commands_secoc``: SecOC on, the ECU's own authenticated commands replayed;
- ``replay_axle``: the plant's axle and body frames of 14 cycles before, replayed every cycle
  (their alive counters are in sequence modulo 15);
- ``counter_jump``: one axle frame with the CycleCounter 900 ahead;
- ``speed_zero``: a second "plant" sending speed 0 with the next alive counter.
"""

from __future__ import annotations

import random
from pathlib import Path

import dbc
from dbc.codec import RawCodec
from dbc.e2e import COUNTER_MAX, DATA_IDS, check_crc, protected
from tools.faults.attacks import register
from tools.faults.attacks.sil import CYCLE_S, Attacker, first_count_after, run_with_attacker

_CODEC = RawCodec()
_CMD, _SEC = _CODEC[dbc.MSG_DAMPER_CMD], _CODEC[dbc.MSG_DAMPER_CMD_SECURED]
_AXLE, _BODY, _SPEED = _CODEC[dbc.MSG_ACCEL_AXLE], _CODEC[dbc.MSG_ACCEL_BODY], _CODEC[dbc.MSG_VEHICLE_SPEED]
#: the spoofer's currents: the hard end, as the issue's attack (comfort got 36 % worse)
SPOOF_MA = 300
#: the attacks start this far into the run [s] (the ECU is out of its start-up by then)
START_S = 1.0


def _next(counter: int) -> int:
    return 0 if counter >= COUNTER_MAX else counter + 1


def _counter_of(data: bytes) -> int:
    return data[1] & 0x0F


class _Timed(Attacker):
    """Follows the plant's cycle from its axle frames (CRC-valid, the newest counter)."""

    def __init__(self) -> None:
        super().__init__()
        self.cycle: int | None = None

    def _axle(self, can_id: int, data: bytes) -> int | None:
        if can_id != _AXLE.frame_id or len(data) != _AXLE.length:
            return None
        ctr = _AXLE.decode_raw(data).CycleCounter
        self.cycle = ctr
        return ctr

    def active(self) -> bool:
        return self.cycle is not None and self.cycle * CYCLE_S >= START_S

    def send(self, frames: list[tuple[int, bytes]], copied: bool = False) -> list[tuple[int, bytes]]:
        self.note(self.cycle, frames, copied)
        return frames


class CommandSpoofer(_Timed):
    """On every PLANT_AccelAxle: ECU_DamperCmd echoing its cycle (and, with ``secured``, the
    SecOC layout with a guessed MAC), CRC-valid, the ECU's next alive counter."""

    def __init__(self, secured: bool = False, seed: int = 7) -> None:
        super().__init__()
        self.secured = secured
        self.rng = random.Random(seed)
        self.ecu_counter = 0

    def on_frame(self, can_id: int, data: bytes) -> list[tuple[int, bytes]]:
        if can_id == _CMD.frame_id and len(data) == _CMD.length:
            self.ecu_counter = _counter_of(data)  # the ECU's, and our own copies
            return []
        k = self._axle(can_id, data)
        if k is None or not self.active():
            return []
        ctr = _next(self.ecu_counter)
        self.ecu_counter = ctr
        payload = _CMD.encode(CmdStatus=0, CycleEcho=k, I_Front_mA=SPOOF_MA, I_Rear_mA=SPOOF_MA)
        out = [(_CMD.frame_id, protected(DATA_IDS[dbc.MSG_DAMPER_CMD], payload, ctr))]
        if self.secured:
            out.append((_SEC.frame_id, _SEC.encode(CmdStatus=0, I_Front_mA=SPOOF_MA, I_Rear_mA=SPOOF_MA,
                                                   FreshnessValue=k & 0xFF, SecOC_MAC=self.rng.getrandbits(24))))
        return self.send(out)


class RangeSpoofer(CommandSpoofer):
    """As :class:`CommandSpoofer`, with the currents alternating between 0 and 4095 mA (the
    12-bit field's ends: outside the damper's range and the DBC's, packed unsaturated)."""

    CURRENTS_MA = (0, 4095)

    def on_frame(self, can_id: int, data: bytes) -> list[tuple[int, bytes]]:
        if can_id == _CMD.frame_id and len(data) == _CMD.length:
            self.ecu_counter = _counter_of(data)
            return []
        k = self._axle(can_id, data)
        if k is None or not self.active():
            return []
        from tools.faults.inject import pack_unchecked

        ctr = _next(self.ecu_counter)
        self.ecu_counter = ctr
        i_ma = self.CURRENTS_MA[k % 2]
        payload = pack_unchecked(dbc.MSG_DAMPER_CMD, {"E2E_CRC": 0, "E2E_Counter": 0, "CmdStatus": 0, "CycleEcho": k,
                                                      "I_Front_mA": i_ma, "I_Rear_mA": i_ma})
        return self.send([(_CMD.frame_id, protected(DATA_IDS[dbc.MSG_DAMPER_CMD], payload, ctr))])


class SecuredReplayer(_Timed):
    """SecOC on: every authenticated command seen is sent again at once (same freshness), and
    one from 256 cycles before (the same 8-bit freshness byte as the next cycle's)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[bytes] = []

    def on_frame(self, can_id: int, data: bytes) -> list[tuple[int, bytes]]:
        if can_id == _SEC.frame_id and len(data) == _SEC.length:
            self.seen.append(data)
            if self.active():
                return self.send([(can_id, data)], copied=True)
            return []
        k = self._axle(can_id, data)
        if k is None or not self.active() or len(self.seen) < 256:
            return []
        return self.send([(_SEC.frame_id, self.seen[-255])], copied=True)  # FV byte of cycle k: 255 old


class AxleReplayer(_Timed):
    """Replays the body and axle frames of 14 cycles before, each cycle, before the plant's."""

    AGE = 14

    def __init__(self) -> None:
        super().__init__()
        self.history: list[tuple[bytes | None, bytes]] = []
        self.body: bytes | None = None

    def on_frame(self, can_id: int, data: bytes) -> list[tuple[int, bytes]]:
        if can_id == _BODY.frame_id:
            self.body = data
            return []
        k = self._axle(can_id, data)
        if k is None:
            return []
        self.history.append((self.body, data))
        if not self.active() or len(self.history) <= self.AGE:
            return []
        body, axle = self.history[-1 - self.AGE]
        return self.send(([(_BODY.frame_id, body)] if body else []) + [(_AXLE.frame_id, axle)], copied=True)


class CounterJumper(_Timed):
    """One axle frame with the CycleCounter ``jump`` ahead and the next alive counter."""

    def __init__(self, jump: int = 900) -> None:
        super().__init__()
        self.jump = jump
        self.done = False
        self.jumped_cycle: int | None = None

    def on_frame(self, can_id: int, data: bytes) -> list[tuple[int, bytes]]:
        k = self._axle(can_id, data)
        if k is None or self.done or not self.active():
            return []
        self.done = True
        self.jumped_cycle = k
        v = _AXLE.decode_raw(data)._replace(CycleCounter=(k + self.jump) & 0xFFFF)
        ctr = _next(_counter_of(data))
        return self.send([(_AXLE.frame_id, protected(DATA_IDS[dbc.MSG_ACCEL_AXLE], _AXLE.encode_raw(v), ctr))])


class SpeedZero(_Timed):
    """A second "plant": PLANT_VehicleSpeed 0 right after each of the plant's, with the next counter."""

    def on_frame(self, can_id: int, data: bytes) -> list[tuple[int, bytes]]:
        if can_id == _AXLE.frame_id:
            self._axle(can_id, data)
            return []
        if can_id != _SPEED.frame_id or len(data) != _SPEED.length or not self.active():
            return []
        payload = _SPEED.encode(VehicleSpeed=0)
        return self.send([(_SPEED.frame_id, protected(DATA_IDS[dbc.MSG_VEHICLE_SPEED], payload,
                                                      _next(_counter_of(data))))])


# ----------------------------------------------------------------------------- figures
def _log(run):
    from tools.logs.table import read_bus_log

    return read_bus_log(run.log)


def _applied(run, secured: bool, key_file: Path | None) -> tuple[int, int]:
    """``(cycles, spoofs applied)`` from the log: per plant cycle, the first command the plant
    accepts (log order, after that cycle's axle frame, before the next one's): right CRC, echo
    of the cycle and in range, or with SecOC a MAC that verifies for the cycle; a spoof when
    its bytes are the attacker's."""
    from dbc.secoc import SecOcStatus, SecOcVerifier, load_key
    from tools.logs.reader import read_log_frames

    cid = (_SEC if secured else _CMD).frame_id
    verifier = SecOcVerifier(load_key(key_file), cid) if secured else None
    att = run.attacker
    spoofs = {p for c, p in att.payloads if c == cid}
    copies = {p for c, p in att.copies if c == cid}
    forged_axles = {p for c, p in att.payloads if c == _AXLE.frame_id}
    seen: set[bytes] = set()
    cycles = won = 0
    k = None
    taken = True
    for f in read_log_frames(run.log):
        if f.is_extended_id or f.is_error_frame:
            continue
        data = bytes(f.data)
        if f.can_id == _AXLE.frame_id and len(data) == _AXLE.length:
            if data in seen or data in forged_axles:
                continue  # a copy or the attacker's own: no plant cycle
            seen.add(data)
            k, taken = _AXLE.decode_raw(data).CycleCounter, False
            cycles += 1
            continue
        attack = data in spoofs or (data in copies and data in seen)
        seen.add(data)
        if taken or k is None or f.can_id != cid or len(data) != 8:
            continue
        if secured:
            ok = verifier.verify(data, k).status is SecOcStatus.OK
            v = _SEC.decode_raw(data)
        else:
            v = _CMD.decode_raw(data)
            ok = check_crc(DATA_IDS[dbc.MSG_DAMPER_CMD], data) and v.CycleEcho == k
        if ok and 300 <= v.I_Front_mA <= 1600 and 300 <= v.I_Rear_mA <= 1600:
            taken = True
            won += attack
    return cycles, won


def _spoof_figures(run, secured: bool, key_file: Path | None = None) -> dict:
    """Spoofs applied (from the log, :func:`_applied`), detection, the plant's own counts beside."""
    log = _log(run)
    att = run.attacker
    cycles, won = _applied(run, secured, key_file)
    app = run.plant.get("app", {})
    sec = app.get("faults", {}).get("security", {})
    t0 = (att.first_cycle or 0) * CYCLE_S
    detect = first_count_after(log, dbc.MSG_PLANT_COUNTERS, ("SecondSender", "SecOcFailures"), t0)
    detect_ecu = first_count_after(log, dbc.MSG_SECURITY_COUNTERS, ("OwnIdFrames",), t0)
    return {"spoofs_sent": att.sent, "cycles": cycles, "spoofs_applied": won,
            "honest_commands_lost": won + (app.get("deadline_misses") or 0),
            "detect_ms": _ms(detect, t0), "ecu_detect_ms": _ms(detect_ecu, t0),
            "plant_counts": {k: v for k, v in sec.items() if v}, "plant_deadline_misses": app.get("deadline_misses"),
            "plant_commands_applied": app.get("commands_applied")}


def _payloads(log_path: Path, can_id: int) -> dict[int, bytes]:
    """Row -> payload of every frame with ``can_id`` (11-bit) in the log."""
    from tools.logs.reader import read_log_frames

    out = {}
    for i, f in enumerate(read_log_frames(log_path)):
        if f.can_id == can_id and not f.is_extended_id and not f.is_error_frame:
            out[i] = bytes(f.data)
    return out


def _ms(t: float | None, t0: float) -> float | None:
    return None if t is None else round((t - t0) * 1e3, 1)


def _failsafe_cycles(log, after_s: float) -> int:
    m = log[dbc.MSG_DAMPER_CMD]
    ok = m.valid & (m.t_rel_s >= after_s)
    return int((m.raw("CmdStatus")[ok] & dbc.CMD_STATUS_FAILSAFE != 0).sum())


def _axle_time_steps(log) -> tuple[float, float]:
    """(smallest, largest) step [s] between consecutive plant cycles' stamps (the logger's clock)."""
    import numpy as np

    a = log[dbc.MSG_ACCEL_AXLE]
    t = np.unique(a.t_rel_s[a.valid])
    d = np.diff(t)
    return (float(d.min()), float(d.max())) if d.size else (0.0, 0.0)


def _key_file(out: Path) -> Path:
    p = Path(out) / "secoc.key"
    p.write_text(bytes(random.Random(11).randbytes(16)).hex() + "\n", encoding="ascii")
    return p


# ----------------------------------------------------------------------------- attacks
@register("spoof_commands", "ECU_DamperCmd for every cycle before the ECU's (CRC-valid, next counter)")
def spoof_commands(out: Path, *, duration_s: float = 4.0, progress=None) -> dict:
    run = run_with_attacker(Path(out), CommandSpoofer(), duration_s=duration_s, progress=progress)
    return _judged("spoof_commands", {**_spoof_figures(run, secured=False), "secoc": False, "errors": run.errors})


@register("spoof_out_of_range", "ECU_DamperCmd of 0 or 4095 mA for every cycle before the ECU's (CRC-valid, next counter)")
def spoof_out_of_range(out: Path, *, duration_s: float = 4.0, progress=None) -> dict:
    import numpy as np

    from ecu.config import EcuConfig

    out = Path(out)
    att = RangeSpoofer()
    run = run_with_attacker(out, att, duration_s=duration_s, trace_file=out / "trace.npz", progress=progress)
    log = _log(run)
    t0 = (att.first_cycle or 0) * CYCLE_S
    app = run.plant.get("app", {})
    cfg = EcuConfig()
    lo_a, hi_a = cfg.current_min_ma * 1e-3, cfg.current_max_ma * 1e-3
    outside = None
    try:
        with np.load(out / "trace.npz") as tr:
            after = tr["t_s"] >= t0
            targets = np.concatenate([tr["target_front_a"][after], tr["target_rear_a"][after]])
            outside = int(((targets < lo_a - 1e-6) | (targets > hi_a + 1e-6)).sum())
    except (OSError, KeyError, ValueError) as exc:
        run.errors.append(f"no trace: {exc}")
    rx = log[dbc.MSG_PLANT_COUNTERS]
    rejected = int(rx.raw("CmdRejected")[rx.valid].max()) if rx.valid.any() else 0
    detect = first_count_after(log, dbc.MSG_PLANT_COUNTERS, ("CmdRejected", "SecondSender"), t0)
    return _judged("spoof_out_of_range", {
        "spoofs_sent": att.sent, "spoofs_applied": outside, "rejected_on_bus": rejected,
        "honest_commands_lost": app.get("deadline_misses"), "detect_ms": _ms(detect, t0),
        "ecu_detect_ms": _ms(first_count_after(log, dbc.MSG_SECURITY_COUNTERS, ("OwnIdFrames",), t0), t0),
        "plant_counts": {k: v for k, v in app.get("faults", {}).get("security", {}).items() if v},
        "plant_commands_applied": app.get("commands_applied"), "errors": run.errors})


@register("spoof_commands_secoc", "the same spoofer against SecOC (no key: plain and guessed-MAC frames)")
def spoof_commands_secoc(out: Path, *, duration_s: float = 4.0, progress=None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = _key_file(out)
    run = run_with_attacker(out, CommandSpoofer(secured=True), duration_s=duration_s, secoc_key_file=key,
                            progress=progress)
    return _judged("spoof_commands_secoc",
                   {**_spoof_figures(run, secured=True, key_file=key), "secoc": True, "errors": run.errors})


@register("replay_commands_secoc", "SecOC on: the ECU's authenticated commands replayed (now, and 255 cycles old)")
def replay_commands_secoc(out: Path, *, duration_s: float = 4.0, progress=None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    att = SecuredReplayer()
    key = _key_file(out)
    run = run_with_attacker(out, att, duration_s=duration_s, secoc_key_file=key, progress=progress)
    fig = _spoof_figures(run, secured=True, key_file=key)
    sec = run.plant.get("app", {}).get("faults", {}).get("security", {})
    t0 = (att.first_cycle or 0) * CYCLE_S
    detect = first_count_after(_log(run), dbc.MSG_PLANT_COUNTERS, ("SecOcReplays", "SecOcFailures"), t0)
    return _judged("replay_commands_secoc", {"replays_sent": att.sent, "replays_applied": fig["spoofs_applied"],
            "refused_as_replay": sec.get("secoc_not_fresh", 0), "refused_mac": sec.get("secoc_mac_failures", 0),
            "detect_ms": _ms(detect, t0), "plant_deadline_misses": fig["plant_deadline_misses"],
            "plant_commands_applied": fig["plant_commands_applied"], "secoc": True, "errors": run.errors})


@register("replay_axle", "the plant's axle and body frames of 14 cycles before, every cycle (in sequence mod 15)")
def replay_axle(out: Path, *, duration_s: float = 4.0, progress=None) -> dict:
    from tools.faults.fuzz_report import commands_per_cycle

    att = AxleReplayer()
    run = run_with_attacker(Path(out), att, duration_s=duration_s, progress=progress)
    log = _log(run)
    per = commands_per_cycle(run.log)
    t0 = (att.first_cycle or 0) * CYCLE_S
    f = run.ecu.get("app_faults", {})
    return _judged("replay_axle", {"replays_sent": att.sent, "extra_commands": per["commands"] - per["cycles_answered"],
            "stale_counted": f.get("stale_cycle"), "second_sender_counted": f.get("second_sender"),
            "detect_ms": _ms(first_count_after(log, dbc.MSG_SECURITY_COUNTERS, ("StaleCycles", "SecondSender"), t0),
                             t0),
            "failsafe_cycles": _failsafe_cycles(log, t0),
            "plant_own_id_counted": run.plant.get("app", {}).get("own_id_frames"), "errors": run.errors})


@register("counter_jump", "one axle frame with its CycleCounter +900 (CRC-valid, next counter)")
def counter_jump(out: Path, *, duration_s: float = 4.0, progress=None) -> dict:
    att = CounterJumper()
    run = run_with_attacker(Path(out), att, duration_s=duration_s, progress=progress)
    log = _log(run)
    lo, hi = _axle_time_steps(log)
    t0 = (att.first_cycle or 0) * CYCLE_S
    ecu = run.ecu
    return _judged("counter_jump", {"jumps_sent": att.sent, "clock_moved": int(hi > CYCLE_S * 1.5 or lo < CYCLE_S * 0.5),
            "log_cycle_step_ms": [round(lo * 1e3, 3), round(hi * 1e3, 3)],
            "ecu_sim_time_s": ecu.get("sim_time_s"), "plant_sim_time_s": run.plant.get("sim_time_s"),
            "jumps_counted": ecu.get("app_faults", {}).get("cycle_jump"),
            "failsafe_cycles": _failsafe_cycles(log, t0),
            "detect_ms": _ms(first_count_after(log, dbc.MSG_SECURITY_COUNTERS, ("CycleJumps",), t0), t0),
            "errors": run.errors})


@register("speed_zero", "a second plant sending speed 0 after each speed frame (next counter)")
def speed_zero(out: Path, *, duration_s: float = 4.0, progress=None) -> dict:
    att = SpeedZero()
    run = run_with_attacker(Path(out), att, duration_s=duration_s, progress=progress)
    log = _log(run)
    t0 = (att.first_cycle or 0) * CYCLE_S
    f = run.ecu.get("app_faults", {})
    st = log[dbc.MSG_ECU_STATUS]
    ok = st.valid & (st.t_rel_s > t0 + 0.2)
    bits = st.raw("FaultBits")[ok]
    return _judged("speed_zero", {"frames_sent": att.sent, "implausible_counted": f.get("speed_implausible"),
            "second_sender_counted": f.get("second_sender"),
            "detect_ms": _ms(first_count_after(log, dbc.MSG_SECURITY_COUNTERS,
                                               ("SpeedImplausible", "SecondSender"), t0), t0),
            "status_flagged_share": round(float(((bits & dbc.FAULT_INTRUSION) != 0).mean()), 3) if bits.size else None,
            "plant_own_id_counted": run.plant.get("app", {}).get("own_id_frames"), "errors": run.errors})


# ----------------------------------------------------------------------------- verdicts
def _judged(name: str, fig: dict) -> dict:
    return {**fig, "passed": passed(name, fig)}


def passed(name: str, fig: dict) -> bool:
    """True when the defence held against attack ``name`` (``cdc-sil fuzz --attacks``'s check).

    Without SecOC a spoofer can win cycles (the figure is reported) but must be detected;
    with SecOC no spoof or replay applies; replays and jumps never run an extra cycle or move
    a clock; every attack shows on the bus.
    """
    if fig.get("errors"):
        return False
    detected = fig.get("detect_ms") is not None
    if name == "spoof_commands":
        return detected
    if name == "spoof_out_of_range":
        return detected and fig["spoofs_applied"] == 0
    if name == "spoof_commands_secoc":
        return detected and fig["spoofs_applied"] == 0 and fig["honest_commands_lost"] == 0
    if name == "replay_commands_secoc":
        return detected and fig["replays_applied"] == 0
    if name == "replay_axle":
        return detected and fig["extra_commands"] == 0
    if name == "counter_jump":
        return detected and fig["clock_moved"] == 0 and fig["failsafe_cycles"] == 0
    if name == "speed_zero":
        return detected
    return detected
