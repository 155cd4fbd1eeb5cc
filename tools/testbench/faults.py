"""The ``[[fault]]`` entries of a test scenario and who carries each out (docs/testbench.md).

A fault starts at a simulated time (``at_s``) or at a distance driven (``at_m``, turned into a
time with the scenario's speed profile) and lasts ``duration_s``. Three carriers:

- the plant's transmitter (:mod:`plant.app.frame_faults`): ``drop``, ``delay``,
  ``freeze_counter``, ``corrupt_crc``, ``stick``, ``bias``, ``noise`` of one of the plant's
  sensor messages. Only the sender can withhold or alter its own frames; doing it in the
  plant keeps them in step with its cycles in both modes, with no extra hop on the bus;
- the fault injector process (:mod:`tools.faults.injector`): frames added to the bus,
  ``repeat_counter``, ``skip_counter``, ``random_id``, ``wrong_length``, ``out_of_range``,
  ``error_frame``, ``crc_storm``, ``burst``;
- the node's process: ``pause`` (SIGSTOP, then SIGCONT) and ``kill`` (SIGKILL, for the rest of
  the run: no ``duration_s``) of the ECU (:mod:`tools.testbench.nodes`).

In lockstep the plant's PLANT_AccelAxle is the cycle's clock: the ECU steps on it, so a
fault that takes it away (drop, delay, freeze_counter, corrupt_crc on that message) is refused
there; give ``mode = "realtime"`` for it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping

from dbc.validate import integer, real, reject_unknown, table
from plant.app.frame_faults import FAULTABLE_MESSAGES, FRAME_FAULT_KINDS, MAX_DELAY_CYCLES, SIGNAL_KINDS, FrameFault
from plant.errors import ParameterError

CYCLE_S = 0.002
#: fault kind in the scenario -> the injector's kind (tools.faults.inject.KINDS)
INJECTOR_KINDS = {"repeat_counter": "repeated_counter", "skip_counter": "skipped_counter",
                  "random_id": "random_id", "wrong_length": "wrong_length", "out_of_range": "out_of_range",
                  "error_frame": "error_frame", "crc_storm": "crc_storm", "burst": "burst"}
NODE_KINDS = ("pause", "kill")
FAULT_KINDS = FRAME_FAULT_KINDS + tuple(INJECTOR_KINDS) + NODE_KINDS
#: injector kinds that can be aimed at one message (the others take every input in turn)
MESSAGE_KINDS = ("repeat_counter", "skip_counter", "out_of_range")
#: faults on the cycle clock refused in lockstep (see the module doc)
CLOCK_KINDS = ("drop", "delay", "freeze_counter", "corrupt_crc")
FAULT_KEYS = ("kind", "at_s", "at_m", "duration_s", "message", "signal", "value", "bias", "sigma", "delay_ms",
              "every_cycles", "node")
MAX_FAULTS = 50
MAX_FAULT_S = 600.0
MAX_PAUSE_S = 30.0


@dataclass(frozen=True, kw_only=True)
class FaultSpec:
    """One ``[[fault]]`` entry, its start resolved to simulated time.

    ``start_s``/``end_s``: simulated window [s]; ``at_m``: the distance it was given at (or
    None); ``carrier``: ``"plant"``, ``"injector"`` or ``"node"``; ``frame``: the plant's
    episode of a ``plant`` fault (its signal and values, in plant cycles).
    """

    index: int
    kind: str
    carrier: str
    start_s: float
    end_s: float
    at_m: float | None = None
    message: str | None = None
    every_cycles: int = 1
    node: str | None = None
    frame: FrameFault | None = None

    @property
    def label(self) -> str:
        signal = self.frame.signal if self.frame is not None else None
        what = ".".join(x for x in (self.message, signal) if x) or self.node or ""
        return f"fault[{self.index}] {self.kind}{' ' + what if what else ''}"

    def to_dict(self) -> dict:
        return dict(asdict(self), label=self.label)

    def injector_episode(self) -> dict:
        """The injector's :class:`tools.faults.inject.Episode` fields of an ``injector`` fault."""
        from tools.faults.inject import bus_limit_frames_per_s

        kind = INJECTOR_KINDS[self.kind]
        ep: dict[str, Any] = {"kind": kind, "start_s": round(self.start_s, 6), "end_s": round(self.end_s, 6),
                              "every_cycles": self.every_cycles, "message": self.message}
        if kind == "burst":  # paced on wall time (the bus limit), for the duration
            ep.update(end_s=ep["start_s"], burst_wall_s=round(self.end_s - self.start_s, 6),
                      burst_rate_fps=bus_limit_frames_per_s())
        return ep


def _number(key: str, tab: Mapping[str, Any], name: str, lo: float, hi: float, default=None):
    if name not in tab:
        return default
    out = real(f"{key}.{name}", tab[name], ParameterError)
    if not lo <= out <= hi:
        raise ParameterError(f"{key}.{name} must be in [{lo:g}, {hi:g}], got {out:g}")
    return out


def parse_fault(i: int, data: Any, scenario) -> FaultSpec:
    """The ``i``-th ``[[fault]]`` table of a scenario (:class:`plant.scenario.Scenario`)."""
    key = f"fault[{i}]"
    tab = table(key, data, ParameterError)
    reject_unknown(key, tab, FAULT_KEYS, ParameterError)
    kind = tab.get("kind")
    if kind not in FAULT_KINDS:
        raise ParameterError(f"{key}.kind must be one of {', '.join(FAULT_KINDS)}, got {kind!r}")
    carrier = "plant" if kind in FRAME_FAULT_KINDS else ("injector" if kind in INJECTOR_KINDS else "node")
    if ("at_s" in tab) == ("at_m" in tab):
        raise ParameterError(f"{key}: give at_s (simulated time) or at_m (distance driven), exactly one")
    at_m = _number(key, tab, "at_m", 0.0, 50_000.0)
    if at_m is not None:
        from plant.speed_profile import PiecewiseLinearSpeed

        try:
            start = float(PiecewiseLinearSpeed(points=scenario.speed_points).time_at_position_s(at_m))
        except ParameterError:
            raise ParameterError(f"{key}.at_m: the vehicle never reaches {at_m:g} m") from None
    else:
        start = _number(key, tab, "at_s", 0.0, scenario.duration_s)
    if kind == "kill":  # the node stays dead: the episode lasts to the end
        if "duration_s" in tab:
            raise ParameterError(f"{key}.duration_s does not apply to kill (the ECU stays dead to the end)")
        duration = round(scenario.duration_s - start, 6)
        if duration <= 0:
            raise ParameterError(f"{key}: a kill at the scenario's end kills nothing")
    elif "duration_s" not in tab:
        raise ParameterError(f"{key}.duration_s is missing")
    else:
        duration = _number(key, tab, "duration_s", CYCLE_S, MAX_PAUSE_S if kind == "pause" else MAX_FAULT_S)
    if start + duration > scenario.duration_s:
        raise ParameterError(f"{key}: ends at {start + duration:.3f} s, after the scenario's {scenario.duration_s:g} s")
    kw: dict[str, Any] = {}
    _message_keys(key, kind, tab, kw)
    _value_keys(key, kind, tab, kw)
    if "every_cycles" in tab:
        if carrier != "injector":
            raise ParameterError(f"{key}.every_cycles only applies to the injector's kinds")
        n = integer(f"{key}.every_cycles", tab["every_cycles"], ParameterError)
        if not 1 <= n <= 500:
            raise ParameterError(f"{key}.every_cycles must be in [1, 500], got {n}")
        kw["every_cycles"] = n
    if kind in NODE_KINDS:
        node = tab.get("node", "ecu")
        if node != "ecu":
            raise ParameterError(f"{key}.node: only the ECU can be paused or killed (the plant is the time "
                                 f"master), got {node!r}")
        kw["node"] = node
    elif "node" in tab:
        raise ParameterError(f"{key}.node only applies to {', '.join(NODE_KINDS)}")
    if scenario.mode == "lockstep" and kind in CLOCK_KINDS and kw.get("message") == "PLANT_AccelAxle":
        raise ParameterError(f"{key}: {kind} of PLANT_AccelAxle stops a lockstep run (the ECU steps on that "
                             "frame); give mode = \"realtime\" for it")
    if kind in NODE_KINDS and scenario.mode == "lockstep":
        raise ParameterError(f"{key}: {kind} needs mode = \"realtime\" (a lockstep plant waits for the ECU)")
    frame_kw = {k: kw.pop(k) for k in ("signal", "value", "bias", "sigma", "delay_ms") if k in kw}
    frame = None
    if carrier == "plant":  # the plant's own checks, now rather than in its process
        frame = FrameFault(kind=kind, message=kw["message"], signal=frame_kw.get("signal"),
                           value=frame_kw.get("value"), bias=frame_kw.get("bias", 0.0),
                           sigma=frame_kw.get("sigma", 0.0),
                           delay_cycles=int(round(frame_kw.get("delay_ms", 0.0) * 1e-3 / CYCLE_S)),
                           start_cycle=int(round(start / CYCLE_S)),
                           end_cycle=max(int(round((start + duration) / CYCLE_S)), int(round(start / CYCLE_S)) + 1),
                           seed=scenario.seed)
    return FaultSpec(index=i, kind=kind, carrier=carrier, start_s=round(start, 6), end_s=round(start + duration, 6),
                     at_m=at_m, frame=frame, **kw)


def _message_keys(key: str, kind: str, tab: Mapping[str, Any], kw: dict) -> None:
    if kind in FRAME_FAULT_KINDS or kind in MESSAGE_KINDS:
        msg = tab.get("message")
        if msg is None and kind in FRAME_FAULT_KINDS:
            raise ParameterError(f"{key}.message is missing (one of {', '.join(FAULTABLE_MESSAGES)})")
        if msg is not None and msg not in FAULTABLE_MESSAGES:
            raise ParameterError(f"{key}.message must be one of {', '.join(FAULTABLE_MESSAGES)}, got {msg!r}")
        kw["message"] = msg
    elif "message" in tab:
        raise ParameterError(f"{key}.message does not apply to {kind}")
    if kind in SIGNAL_KINDS:
        sig = tab.get("signal")
        if not isinstance(sig, str):
            raise ParameterError(f"{key}.signal is missing (a data signal of {kw['message']})")
        kw["signal"] = sig
    elif "signal" in tab:
        raise ParameterError(f"{key}.signal only applies to {', '.join(SIGNAL_KINDS)}")


def _value_keys(key: str, kind: str, tab: Mapping[str, Any], kw: dict) -> None:
    own = {"stick": ("value",), "bias": ("bias",), "noise": ("sigma",), "delay": ("delay_ms",)}.get(kind, ())
    for name in ("value", "bias", "sigma", "delay_ms"):
        if name in tab and name not in own:
            raise ParameterError(f"{key}.{name} does not apply to {kind}")
    if kind == "stick":
        kw["value"] = _number(key, tab, "value", -1e6, 1e6)
    elif kind == "bias":
        if "bias" not in tab:
            raise ParameterError(f"{key}.bias is missing (physical units of the signal)")
        kw["bias"] = _number(key, tab, "bias", -1e6, 1e6)
    elif kind == "noise":
        if "sigma" not in tab:
            raise ParameterError(f"{key}.sigma is missing (physical units of the signal)")
        kw["sigma"] = _number(key, tab, "sigma", 1e-9, 1e6)
    elif kind == "delay":
        if "delay_ms" not in tab:
            raise ParameterError(f"{key}.delay_ms is missing")
        kw["delay_ms"] = _number(key, tab, "delay_ms", 2.0, MAX_DELAY_CYCLES * CYCLE_S * 1e3)


def parse_faults(data: Any, scenario) -> tuple[FaultSpec, ...]:
    """Every ``[[fault]]`` of a scenario."""
    if not isinstance(data, list):
        raise ParameterError("fault must be an array of tables ([[fault]])")
    if len(data) > MAX_FAULTS:
        raise ParameterError(f"fault has {len(data)} entries, more than the {MAX_FAULTS} accepted")
    return tuple(parse_fault(i, f, scenario) for i, f in enumerate(data))
