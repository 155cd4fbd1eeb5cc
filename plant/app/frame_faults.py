"""Transmitter faults of the plant's own sensor frames: what a broken sensor or gateway does.

A fault injector on the bus can only *add* frames; dropping, delaying or altering the frames a
node really sends has to happen in that node. This module is that hook for the plant, pure (no
clock: everything is in plant cycles): :class:`FrameFaults` takes the frames of cycle ``k``
(:meth:`plant.app.frames_out.FrameBuilder.cycle`) and returns them as the faulty transmitter
sends them. The test bench (``tools/testbench``) writes the episodes from a scenario's
``[[fault]]`` tables; ``python -m plant --frame-faults FILE`` reads them (JSON, a list of
:class:`FrameFault` fields).

Kinds (:data:`FRAME_FAULT_KINDS`), on one ECU input message (:data:`FAULTABLE_MESSAGES`):

================  ==========================================================================
drop              the message is not sent
delay             each frame is sent ``delay_cycles`` cycles late (held back, in order)
freeze_counter    the E2E alive counter stays at its value of the episode's first frame
                  (CRC recomputed: a valid but repeated frame)
corrupt_crc       the E2E CRC byte is wrong (XOR 0x5A)
stick             ``signal`` keeps its raw value of the episode's first frame, or ``value``
                  (physical) when given; counter and CRC as usual
bias              ``signal`` + ``bias`` (physical units), saturated to the DBC's range
noise             ``signal`` + Gaussian noise of ``sigma`` (physical units), seeded
================  ==========================================================================

Signal faults re-protect the frame with its own alive counter, so the ECU sees E2E-valid
frames with wrong data, which is what a stuck or drifting sensor gives.
"""

from __future__ import annotations

import random
from dataclasses import asdict, dataclass

from dbc import FRAME_IDS, MSG_ACCEL_AXLE, MSG_ACCEL_BODY, MSG_VEHICLE_SPEED, e2e
from dbc.codec import RawCodec
from dbc.frame import Frame
from dbc.signals import signal_spec
from plant.errors import ParameterError

FRAME_FAULT_KINDS = ("drop", "delay", "freeze_counter", "corrupt_crc", "stick", "bias", "noise")
SIGNAL_KINDS = ("stick", "bias", "noise")
FAULTABLE_MESSAGES = (MSG_ACCEL_AXLE, MSG_ACCEL_BODY, MSG_VEHICLE_SPEED)
#: signals a fault may not touch: the E2E fields and the plant's cycle counter (time base)
PROTECTED_SIGNALS = ("E2E_CRC", "E2E_Counter", "CycleCounter")
#: longest delay accepted [cycles] (1 s)
MAX_DELAY_CYCLES = 500
CRC_FLIP = 0x5A


@dataclass(frozen=True, kw_only=True)
class FrameFault:
    """One transmitter-fault episode on the plant's cycles ``[start_cycle, end_cycle)``."""

    kind: str
    message: str
    start_cycle: int
    end_cycle: int
    signal: str | None = None
    value: float | None = None
    bias: float = 0.0
    sigma: float = 0.0
    delay_cycles: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        where = f"frame fault {self.kind} on {self.message}"
        if self.kind not in FRAME_FAULT_KINDS:
            raise ParameterError(f"frame fault kind must be one of {', '.join(FRAME_FAULT_KINDS)}, got {self.kind!r}")
        if self.message not in FAULTABLE_MESSAGES:
            raise ParameterError(f"{where}: message must be one of {', '.join(FAULTABLE_MESSAGES)}")
        if not 0 <= self.start_cycle < self.end_cycle:
            raise ParameterError(f"{where}: need 0 <= start_cycle < end_cycle, got {self.start_cycle}, {self.end_cycle}")
        if self.kind in SIGNAL_KINDS:
            if self.signal is None or self.signal in PROTECTED_SIGNALS:
                raise ParameterError(f"{where}: needs a data signal of the message (not {', '.join(PROTECTED_SIGNALS)})")
            if self.signal not in RawCodec()[self.message].signal_names:
                raise ParameterError(f"{where}: {self.message} has no signal {self.signal!r}")
        elif self.signal is not None:
            raise ParameterError(f"{where}: signal only applies to {', '.join(SIGNAL_KINDS)}")
        if self.kind == "delay" and not 1 <= self.delay_cycles <= MAX_DELAY_CYCLES:
            raise ParameterError(f"{where}: delay_cycles must be 1..{MAX_DELAY_CYCLES}, got {self.delay_cycles}")
        if self.kind == "noise" and not self.sigma > 0:
            raise ParameterError(f"{where}: sigma must be > 0, got {self.sigma}")

    def to_dict(self) -> dict:
        return asdict(self)


class FrameFaults:
    """Applies :class:`FrameFault` episodes to the plant's frames, cycle by cycle.

    Parameters
    ----------
    faults : iterable of FrameFault
    codec : RawCodec, optional
    """

    def __init__(self, faults, codec: RawCodec | None = None) -> None:
        self.faults = tuple(faults)
        self._codec = codec if codec is not None else RawCodec()
        self._ids = {FRAME_IDS[m]: m for m in FAULTABLE_MESSAGES}
        self._held: list[tuple[int, Frame]] = []  # (due cycle, frame) of delayed frames
        self._first: dict[int, tuple[int, int]] = {}  # fault index -> (counter, stuck raw value)
        self._rng = [random.Random(f.seed * 1_000_003 + i) for i, f in enumerate(self.faults)]
        self.altered = [0] * len(self.faults)

    def apply(self, k: int, frames: list[Frame]) -> list[Frame]:
        """The frames of cycle ``k`` as the faulty transmitter sends them (delayed ones first)."""
        out = [f for due, f in self._held if due <= k]
        self._held = [(due, f) for due, f in self._held if due > k]
        for frame in frames:
            frame = self._one(k, frame)
            if frame is not None:
                out.append(frame)
        return out

    def _one(self, k: int, frame: Frame) -> Frame | None:
        name = self._ids.get(frame.can_id)
        if name is None:
            return frame
        for i, fault in enumerate(self.faults):
            if fault.message != name or not fault.start_cycle <= k < fault.end_cycle:
                continue
            self.altered[i] += 1
            if fault.kind == "drop":
                return None
            if fault.kind == "delay":
                self._held.append((k + fault.delay_cycles, frame))
                return None
            frame = Frame(frame.can_id, self._altered(i, fault, name, bytes(frame.data)))
        return frame

    def _altered(self, i: int, fault: FrameFault, name: str, data: bytes) -> bytes:
        if fault.kind == "corrupt_crc":
            return bytes([data[0] ^ CRC_FLIP]) + data[1:]
        codec = self._codec[name]
        values = codec.decode_raw(data)._asdict()
        counter = values["E2E_Counter"]
        if i not in self._first:
            self._first[i] = (counter, values.get(fault.signal, 0) if fault.signal else 0)
        first_counter, first_raw = self._first[i]
        if fault.kind == "freeze_counter":
            counter = first_counter
        else:
            spec = signal_spec(name, fault.signal, self._codec.db)
            raw = values[fault.signal]
            if fault.kind == "stick":
                raw = first_raw if fault.value is None else spec.to_raw(fault.value)
            elif fault.kind == "bias":
                raw = spec.to_raw(spec.to_phys(raw) + fault.bias)
            else:
                raw = spec.to_raw(spec.to_phys(raw) + self._rng[i].gauss(0.0, fault.sigma))
            values[fault.signal] = raw
        payload = codec.encode(**{n: v for n, v in values.items() if n not in ("E2E_CRC", "E2E_Counter")})
        return e2e.protected(e2e.DATA_IDS[name], payload, counter)


def load_frame_faults(data) -> tuple[FrameFault, ...]:
    """Episodes from a parsed JSON list of :class:`FrameFault` fields."""
    if not isinstance(data, list):
        raise ParameterError("frame faults must be a JSON list of episodes")
    out = []
    for n, item in enumerate(data):
        if not isinstance(item, dict):
            raise ParameterError(f"frame fault [{n}] must be an object")
        try:
            out.append(FrameFault(**item))
        except TypeError as exc:
            raise ParameterError(f"frame fault [{n}]: {exc}") from None
    return tuple(out)
