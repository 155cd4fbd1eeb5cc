"""Bus fault injection: pure frame generators by fault kind, and the schedule of a fuzz run.

Every generator is a pure function of a seeded ``random.Random`` and of the plant's latest
frames (``last``: message name -> payload bytes of the newest PLANT_AccelAxle,
PLANT_AccelBody, PLANT_VehicleSpeed seen on the bus); none reads a clock or touches a bus.
The injector process (:mod:`tools.faults.injector`) calls them once per plant cycle while
an episode of their kind is active, so faults land in step with the simulated time.

Kinds (:data:`KINDS`) and what the ECU must make of them (:data:`EXPECTED_COUNTER`):

=================  ====================================================================
random_id          11-bit IDs outside the matrix (and 29-bit IDs), random DLC and data
wrong_length       each ECU input message at every DLC 0..8 except its own, from a copy
                   of the plant's latest frame (CRC left as it was); one per injection
bad_crc            a copy of the latest frame with a corrupted CRC byte (one input, rotating)
repeated_counter   an exact copy of the latest frame (valid CRC, same alive counter)
skipped_counter    the latest payload re-protected with the alive counter advanced by more
                   than the ECU tolerates (valid CRC): WRONGSEQUENCE, then the plant's next
                   frame is out of sequence too
out_of_range       valid CRC and an alive counter 3 ahead (OKSOMELOST), but signals outside their
                   DBC ranges (an acceleration at -32768, speed beyond 90 m/s): E2E-fresh, illegal
error_frame        python-can error frames (``Message(is_error_frame=True)``)
crc_storm          every input frame of every cycle shadowed by corrupted copies: the sensor
                   data are unusable (E2E state INVALID) -> the ECU must go to failsafe
burst              8-byte frames of an unknown ID at the bus limit (~3700 frames/s at 500
                   kbit/s, worst-case stuffing) for a wall-clock time
=================  ====================================================================

Nothing here copies the plant's cycle counter forwards: an injected PLANT_AccelAxle always
carries the CycleCounter of the plant's latest one, so a reader of the log can still take
the plant's simulated time from the largest CycleCounter seen.
"""

from __future__ import annotations

import functools
import random
from dataclasses import asdict, dataclass
from typing import Iterable

import dbc
from dbc import e2e
from dbc.busload import worst_case_frame_bits
from dbc.frame import Frame

#: every fault kind, in the order of the default schedule
KINDS = ("random_id", "wrong_length", "bad_crc", "repeated_counter", "skipped_counter",
         "out_of_range", "error_frame", "crc_storm", "burst")
#: ECU inputs (name -> DLC from the DBC is read at run time)
ECU_INPUTS = (dbc.MSG_ACCEL_AXLE, dbc.MSG_ACCEL_BODY, dbc.MSG_VEHICLE_SPEED)
#: ECU_FaultCounters signal that must count each kind (None: only FaultBits or app level)
EXPECTED_COUNTER = {
    "random_id": "UnknownIds", "wrong_length": "LengthErrors", "bad_crc": "CrcErrors",
    "repeated_counter": "CounterErrors", "skipped_counter": "CounterErrors",
    "out_of_range": "OutOfRange", "error_frame": "UnknownIds", "crc_storm": "CrcErrors",
    "burst": "UnknownIds",
}
#: kinds an episode can aim at one ECU input (``Episode.message``)
MESSAGE_KINDS = ("repeated_counter", "skipped_counter", "out_of_range")
#: ID of the burst frames: outside the matrix (diagnostic IDs included), low priority
BURST_ID = 0x7F0
#: ID python-can's socketcand client gives an error frame it sends as a data frame
ERROR_FRAME_ID = 0x000
#: alive-counter step of skipped_counter (the ECU tolerates max_counter_jump = 3)
SKIP_STEP = 6
#: alive-counter step of out_of_range: the largest the ECU still takes as fresh (max_counter_jump)
OOR_STEP = 3


def bus_limit_frames_per_s(bitrate_bps: int = dbc.BITRATE_BPS, dlc: int = 8) -> float:
    """Most frames per second of ``dlc`` bytes a classic CAN bus carries (worst-case stuffing)."""
    return bitrate_bps / worst_case_frame_bits(dlc)


def _matrix_ids() -> frozenset[int]:
    return frozenset(dbc.FRAME_IDS.values()) | frozenset(dbc.DIAG_IDS.values())


@functools.lru_cache(maxsize=1)
def _raw_codec():
    """One codec for the generators (building one takes milliseconds: an injector that made
    one per frame fell behind the plant and its frames arrived stale)."""
    from dbc.codec import RawCodec

    return RawCodec()


def _lengths() -> dict[str, int]:
    db = dbc.load_database()
    return {n: db.get_message_by_name(n).length for n in ECU_INPUTS}


# ----------------------------------------------------------------------------- generators
def gen_random_id(rng: random.Random, n: int) -> list[Frame]:
    """``n`` frames with IDs outside the matrix (1 in 8 with a 29-bit ID), random DLC and data."""
    used = _matrix_ids()
    out = []
    while len(out) < n:
        ext = rng.random() < 0.125
        cid = rng.getrandbits(29) if ext else rng.getrandbits(11)
        if not ext and (cid in used or cid == BURST_ID):
            continue
        out.append(Frame(cid, rng.randbytes(rng.randint(0, 8)), ext))
    return out


def gen_wrong_length(last: dict[str, bytes]) -> list[Frame]:
    """Each ECU input at every DLC 0..8 but its own (payload: the latest frame cut or padded)."""
    out = []
    for name, length in _lengths().items():
        base = last.get(name)
        if base is None:
            continue
        for dlc in range(9):
            if dlc != length:
                out.append(Frame(dbc.FRAME_IDS[name], (bytes(base) + bytes(8))[:dlc]))
    return out


def gen_bad_crc(last: dict[str, bytes], names: Iterable[str] = ECU_INPUTS, flip: int = 0x5A) -> list[Frame]:
    """Copies of the latest frames with the CRC byte XOR ``flip`` (non-zero: always wrong)."""
    if not flip & 0xFF:
        raise ValueError("flip must change the CRC byte")
    out = []
    for name in names:
        base = last.get(name)
        if base:
            out.append(Frame(dbc.FRAME_IDS[name], bytes([base[0] ^ (flip & 0xFF)]) + bytes(base[1:])))
    return out


def gen_repeated_counter(last: dict[str, bytes], names: Iterable[str] = ECU_INPUTS) -> list[Frame]:
    """Exact copies of the latest frames (valid CRC, repeated alive counter)."""
    return [Frame(dbc.FRAME_IDS[n], bytes(last[n])) for n in names if last.get(n)]


def _reprotect(name: str, payload: bytes, counter: int) -> bytes:
    return e2e.protected(e2e.DATA_IDS[name], bytes(payload), counter % (e2e.COUNTER_MAX + 1))


def gen_skipped_counter(last: dict[str, bytes], names: Iterable[str] = ECU_INPUTS,
                        step: int = SKIP_STEP) -> list[Frame]:
    """The latest payloads with the alive counter advanced by ``step`` and a valid CRC."""
    out = []
    for n in names:
        base = last.get(n)
        if base:
            out.append(Frame(dbc.FRAME_IDS[n], _reprotect(n, base, (base[1] & 0x0F) + step)))
    return out


def pack_unchecked(name: str, values: dict[str, int]) -> bytes:
    """The payload of raw ``values`` as a hostile sender writes it: the bits, not saturated.

    The project's encoders saturate to the DBC's ranges (a legal frame always), so a frame
    outside them has to be packed by cantools without its range check.
    """
    msg = dbc.load_database().get_message_by_name(name)
    return bytes(msg.encode(dict(values), scaling=False, strict=False, padding=False))


def gen_out_of_range(rng: random.Random, last: dict[str, bytes], names: Iterable[str] = ECU_INPUTS) -> list[Frame]:
    """E2E-fresh frames (next alive counter, valid CRC) with signals outside their DBC ranges.

    The accelerations' ranges are symmetric (+-32767 raw: the sensors' rails are legal), so
    the one illegal int16 value, -32768, goes on one signal and extremes on the others; the
    speed goes beyond its 90 m/s. PLANT_AccelAxle keeps the plant's CycleCounter (see the
    module doc).
    """
    codec = _raw_codec()
    out = []
    for n in names:
        base = last.get(n)
        if not base:
            continue
        c = codec[n]
        values = c.decode_raw(bytes(base))._asdict()
        accs = [sig for sig in values if sig.startswith("Acc")]
        for sig in accs:
            values[sig] = rng.choice((32767, -32767, 32000, -32000))
        if accs:
            values[rng.choice(accs)] = -32768
        if "VehicleSpeed" in values:
            values["VehicleSpeed"] = rng.choice((0xFFFF, 0xF000))
        payload = pack_unchecked(n, values)
        # counter + OOR_STEP (OKSOMELOST, tolerated): still fresh when it reaches the ECU up
        # to OOR_STEP - 1 plant frames late, so the ECU's range check sees it
        out.append(Frame(c.frame_id, _reprotect(n, payload, (base[1] & 0x0F) + OOR_STEP)))
    return out


def gen_burst(n: int, can_id: int = BURST_ID) -> list[Frame]:
    """``n`` 8-byte frames of an unknown ID with a running byte pattern."""
    return [Frame(can_id, bytes(((k + j) & 0xFF) for j in range(8))) for k in range(n)]


def gen_crc_storm(last: dict[str, bytes], copies: int = 2) -> list[Frame]:
    """``copies`` corrupted copies of the latest axle and body frames (two distinct flips)."""
    out = []
    for j in range(copies):
        out += gen_bad_crc(last, (dbc.MSG_ACCEL_AXLE, dbc.MSG_ACCEL_BODY), flip=0x5A + 0x11 * j)
    return out


# ----------------------------------------------------------------------------- schedule
@dataclass(frozen=True, kw_only=True)
class Episode:
    """One fault episode of a fuzz run.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    start_s, end_s : float
        Simulated time window [s] (plant time: CycleCounter x 2 ms) of a per-cycle kind; for
        ``burst``: the simulated time at which it starts (``end_s`` unused).
    every_cycles : int
        Per-cycle kinds: inject on every ``every_cycles``-th plant cycle of the window.
    per_cycle : int
        Frames per injection for ``random_id`` and ``error_frame``.
    burst_wall_s : float
        ``burst``: wall-clock duration [s] at ``burst_rate_fps``.
    burst_rate_fps : float
        ``burst``: frames per wall second (default: the bus limit).
    message : str or None
        ``repeated_counter``, ``skipped_counter``, ``out_of_range``: only this ECU input
        (default: every input in turn).
    """

    kind: str
    start_s: float
    end_s: float
    every_cycles: int = 1
    per_cycle: int = 1
    burst_wall_s: float = 0.0
    burst_rate_fps: float = 0.0
    message: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if not (0.0 <= self.start_s <= self.end_s):
            raise ValueError(f"episode {self.kind}: need 0 <= start_s <= end_s, got {self.start_s}, {self.end_s}")
        if self.every_cycles < 1 or self.per_cycle < 1:
            raise ValueError(f"episode {self.kind}: every_cycles and per_cycle must be >= 1")
        if self.kind == "burst" and not (self.burst_wall_s > 0 and self.burst_rate_fps > 0):
            raise ValueError("episode burst: burst_wall_s and burst_rate_fps must be > 0")
        if self.message is not None and (self.message not in ECU_INPUTS or self.kind not in MESSAGE_KINDS):
            raise ValueError(f"episode {self.kind}: message applies to {', '.join(MESSAGE_KINDS)} only, "
                             f"one of {', '.join(ECU_INPUTS)}; got {self.message!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def default_schedule(quick: bool = False) -> list[Episode]:
    """The fuzz run's episodes in simulated time, one kind at a time with quiet gaps.

    Gaps of at least 0.4 s (0.3 s quick) let the ECU recover (E2E window of 8 frames, 50
    valid cycles) before the next kind. Rates keep the saturating uint8 counters of
    ECU_FaultCounters below 255 up to ``crc_storm`` and ``burst``, which come last. The whole
    schedule ends at :func:`schedule_end_s` (the run must last a little longer).
    """
    d, gap = (0.2, 0.3) if quick else (0.4, 0.4)
    t = 0.6  # after the start: receivers VALID, controller out of its start-up failsafe
    plan = [("random_id", dict(every_cycles=4, per_cycle=1)),
            ("wrong_length", dict(every_cycles=4)),
            ("bad_crc", dict(every_cycles=10)),
            ("repeated_counter", dict(every_cycles=8)),
            ("skipped_counter", dict(every_cycles=12)),
            ("out_of_range", dict(every_cycles=10)),
            ("error_frame", dict(every_cycles=10, per_cycle=1)),
            ("crc_storm", dict(every_cycles=1))]
    eps = []
    for kind, kw in plan:
        dur = 0.3 if kind == "crc_storm" and quick else (0.5 if kind == "crc_storm" else d)
        eps.append(Episode(kind=kind, start_s=round(t, 3), end_s=round(t + dur, 3), **kw))
        t += dur + gap
    eps.append(Episode(kind="burst", start_s=round(t, 3), end_s=round(t, 3),
                       burst_wall_s=0.5 if quick else 1.0, burst_rate_fps=bus_limit_frames_per_s()))
    return eps


def schedule_end_s(episodes: Iterable[Episode]) -> float:
    """Simulated time [s] after which nothing is scheduled to start or run."""
    return max(e.end_s for e in episodes)


def frames_for_cycle(ep: Episode, cycle_in_episode: int, rng: random.Random,
                     last: dict[str, bytes]) -> list[Frame]:
    """What episode ``ep`` injects in its ``cycle_in_episode``-th plant cycle (0-based).

    Per-cycle kinds only (``burst`` is paced on wall time by the node, ``error_frame`` needs
    python-can messages: the node converts the :class:`Frame` with ``is_error_frame``).
    """
    if cycle_in_episode % ep.every_cycles:
        return []
    k = cycle_in_episode // ep.every_cycles
    one = (ep.message,) if ep.message else (ECU_INPUTS[k % len(ECU_INPUTS)],)  # or rotate over the inputs
    kind = ep.kind
    if kind == "random_id":
        return gen_random_id(rng, ep.per_cycle)
    if kind == "wrong_length":
        # one frame per injection, the inputs taking turns: each input sees one length error
        # per three injections, which its E2E window tolerates, and an episode of 24
        # injections covers every wrong DLC of every input
        frames = gen_wrong_length(last)
        per_id: dict[int, list[Frame]] = {}
        for f in frames:
            per_id.setdefault(f.can_id, []).append(f)
        turns = [f for group in zip(*per_id.values()) for f in group]
        return [turns[k % len(turns)]] if turns else []
    if kind == "bad_crc":
        return gen_bad_crc(last, one)
    if kind == "repeated_counter":
        return gen_repeated_counter(last, one)
    if kind == "skipped_counter":
        return gen_skipped_counter(last, one)
    if kind == "out_of_range":
        return gen_out_of_range(rng, last, one)
    if kind == "error_frame":
        return [Frame(ERROR_FRAME_ID, b"", False, True) for _ in range(ep.per_cycle)]
    if kind == "crc_storm":
        return gen_crc_storm(last)
    return []
