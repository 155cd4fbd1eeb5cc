"""What the plant app keeps of a run: counters, the per-cycle trace, the comfort sums and how
far the run went towards the model's limits (stops, deflection, lift-off)."""

from __future__ import annotations

import math
from array import array

import numpy as np

#: cycles of the trace kept in memory at a time (a chunk: 14 signals, 8 s of 2 ms cycles)
CHUNK_CYCLES = 4096


class Counters:
    """Frame and command counts of one run (the app's own, reported beside the bus log's)."""

    def __init__(self) -> None:
        self.sent: dict[int, int] = {}
        self.received: dict[int, int] = {}
        self.e2e: dict[str, int] = {}
        self.deadline_misses = 0
        self.missing_after_first = 0
        self.commands_applied = 0
        self.stale_commands = 0
        self.late_commands = 0
        self.out_of_range_commands = 0  # refused (outside the configured or the DBC's range)
        self.own_id_frames = 0  # frames with an ID only the plant sends: another sender
        self.second_sender_commands = 0  # a second valid command, other data, for one cycle
        self.secoc_mac_failures = 0  # SecOC on: the MAC did not verify (forged or corrupt)
        self.secoc_not_fresh = 0  # SecOC on: the MAC verified for a used or too old freshness (replay)
        self.secoc_unauthenticated = 0  # SecOC on: a plain ECU_DamperCmd (no MAC), refused
        self.ecu_failsafe_cycles = 0
        self.timeout_cycles = 0
        self.unknown_ids = 0
        self.error_frames = 0


class CycleRecords:
    """Per-cycle trace (float32) and the squared sums behind the comfort figures.

    Comfort (docs/model.md): Jacc = rms(th'') + rms(y3''), Jhand = rms(d1) + rms(d2), over
    the whole run and per road segment (the cycles with the front axle on it).

    The trace is kept a chunk of ``chunk_cycles`` cycles at a time (a flat buffer of float64,
    the cheapest per-cycle store from Python): each full chunk becomes one float32 array of
    ``(len(FIELDS), chunk_cycles)``, kept in memory, or, after :meth:`stream_to`, appended to
    the trace's file (:class:`plant.app.trace_file.TraceWriter`) so that only the current
    chunk is in memory whatever the run's length. Cycles never recorded are zero.

    Parameters
    ----------
    n_cycles : int
        Cycles of the scenario (a shorter run takes one chunk of its length).
    n_segments : int
        Road segments.
    chunk_cycles : int
        Cycles per chunk (default :data:`CHUNK_CYCLES`).
    """

    #: The true velocity states (:data:`plant.model.STATE_NAMES` 4..7) are in the trace so a
    #: test or a plot can hold the ECU's velocity estimates against them.
    FIELDS = ("x_m", "v_mps", "acc_y3_mps2", "acc_th_radps2", "d1_m", "d2_m",
              "i_front_a", "i_rear_a", "target_front_a", "target_rear_a",
              "y3_mps", "th_radps", "y1_mps", "y2_mps")

    def __init__(self, n_cycles: int, n_segments: int, chunk_cycles: int = CHUNK_CYCLES) -> None:
        self.chunk_cycles = max(1, min(int(chunk_cycles), int(n_cycles)))
        self._chunk_len = self.chunk_cycles * len(self.FIELDS)
        self._buf = array("d")  # the current chunk, cycle after cycle, FIELDS in order
        self._k0 = 0  # the current chunk's first cycle
        self._next = 0  # the cycle record() expects next (the fast path)
        self._done: list[np.ndarray] = []  # full chunks, when not streamed
        self._writer = None  # TraceWriter after stream_to()
        # plain floats (the cheapest per-cycle sums from Python; the same double additions)
        self._acc_sums = [0.0] * 4  # y3'', th'', d1, d2 squared sums over cycles
        self._seg_sums = [[0.0] * 5 for _ in range(n_segments)]  # per segment: n, y3'', th'', d1, d2

    @property
    def chunks_done(self) -> int:
        """Full chunks handed on (kept or written)."""
        return self._k0 // self.chunk_cycles

    @property
    def buffered_cycles(self) -> int:
        """Cycles in the current chunk's buffer (at most :attr:`chunk_cycles`)."""
        return len(self._buf) // len(self.FIELDS)

    def stream_to(self, path, cycle_ns: int) -> None:
        """From now on write the full chunks to ``path`` (.npz, finished by :meth:`close`)."""
        from plant.app.trace_file import TraceWriter

        if self._writer is not None:
            raise ValueError(f"the trace already streams to {self._writer.path}")
        self._writer = TraceWriter(path, self.FIELDS, self.chunk_cycles, cycle_ns)
        for chunk in self._done:
            self._writer.append(chunk)
        self._done = []

    def close(self, n_cycles: int):
        """The streamed trace's file of the first ``n_cycles`` cycles, written (its path)."""
        if self._writer is None:
            raise ValueError("the trace does not stream to a file (stream_to)")
        self._writer.append(self._padded_chunk())
        writer, self._writer = self._writer, None
        return writer.close(n_cycles)

    def record(self, k: int, seg: int, x_m: float, v_mps: float, s, i_front_a: float, i_rear_a: float,
               target_front_a: float, target_rear_a: float) -> None:
        """Cycle ``k``'s state ``s`` (a HalfCarSample) at position ``x_m`` on segment ``seg``."""
        x = s.state
        a3, ath, d1, d2 = s.acc_y3_mps2, s.acc_th_radps2, s.d1_m, s.d2_m
        values = (x_m, v_mps, a3, ath, d1, d2, i_front_a, i_rear_a, target_front_a, target_rear_a,
                  x[4], x[5], x[6], x[7])
        if k == self._next:
            buf = self._buf
            buf.extend(values)
            self._next = k + 1
            if len(buf) >= self._chunk_len:
                self._chunk_full()
        else:
            self._record_at(k, values)
        q3, qth, q1, q2 = a3 * a3, ath * ath, d1 * d1, d2 * d2
        sums = self._acc_sums
        sums[0] += q3
        sums[1] += qth
        sums[2] += q1
        sums[3] += q2
        row = self._seg_sums[seg]
        row[0] += 1.0
        row[1] += q3
        row[2] += qth
        row[3] += q1
        row[4] += q2

    def _record_at(self, k: int, values: tuple) -> None:
        """Cycle ``k`` out of turn: again (its values replaced) or after a gap (zeros between)."""
        nf = len(self.FIELDS)
        if k < self._k0:
            raise ValueError(f"cycle {k} is in a chunk already handed on (the current one starts at {self._k0})")
        while k >= self._k0 + self.chunk_cycles:  # a gap past the current chunk
            self._buf.extend([0.0] * (self._chunk_len - len(self._buf)))
            self._chunk_full()
        j = (k - self._k0) * nf
        if j >= len(self._buf):
            self._buf.extend([0.0] * (j - len(self._buf)))
            self._buf.extend(values)
        else:
            self._buf[j:j + nf] = array("d", values)
        self._next = max(self._next, k + 1)
        if len(self._buf) >= self._chunk_len:
            self._chunk_full()

    def _as_chunk(self, flat: np.ndarray) -> np.ndarray:
        return np.array(flat.reshape(-1, len(self.FIELDS)).T, dtype=np.float32, order="C")

    def _padded_chunk(self) -> np.ndarray:
        out = np.zeros((len(self.FIELDS), self.chunk_cycles), dtype=np.float32)
        part = self._as_chunk(np.frombuffer(self._buf, dtype=np.float64))
        out[:, :part.shape[1]] = part
        return out

    def _chunk_full(self) -> None:
        chunk = self._as_chunk(np.frombuffer(self._buf, dtype=np.float64))
        self._buf = array("d")
        self._k0 += self.chunk_cycles
        self._next = max(self._next, self._k0)
        if self._writer is not None:
            self._writer.append(chunk)
        else:
            self._done.append(chunk)

    def comfort(self, n_cycles: int) -> dict[str, float]:
        """Jacc, Jhand and their rms terms over the first ``n_cycles`` cycles."""
        n = max(n_cycles, 1)
        rms = np.sqrt(np.array(self._acc_sums) / n)
        return {"jacc": float(rms[1] + rms[0]), "jhand": float(rms[2] + rms[3]),
                "rms_y3_mps2": float(rms[0]), "rms_th_radps2": float(rms[1]),
                "rms_d1_m": float(rms[2]), "rms_d2_m": float(rms[3])}

    def comfort_by_segment(self) -> list[dict[str, float]]:
        """Jacc and Jhand per road segment (cycles with the front axle on the segment)."""
        out = []
        for i, row in enumerate(self._seg_sums):
            n = row[0]
            if n == 0:
                out.append({"segment": i, "cycles": 0})
                continue
            r = np.sqrt(np.array(row[1:]) / n)
            out.append({"segment": i, "cycles": int(n), "jacc": float(r[1] + r[0]),
                        "jhand": float(r[2] + r[3])})
        return out

    def arrays(self, n: int, cycle_ns: int) -> dict[str, np.ndarray]:
        """The first ``n`` cycles' trace, with ``t_s`` (in memory: not once it streams to a file)."""
        from plant.app.trace_file import time_block

        if self._writer is not None:
            raise ValueError(f"the trace streams to {self._writer.path}: read it there (plant.app.trace_file)")
        whole = np.concatenate(self._done + [self._padded_chunk()], axis=1)
        n = max(0, min(int(n), whole.shape[1]))
        out = {"t_s": time_block(0, n, cycle_ns)}
        for name, row in zip(self.FIELDS, whole):
            out[name] = row[:n].copy()
        return out


class ModelRange:
    """Where a run took the car: time on the stops, the largest deflections, tyre lift-off.

    Sampled once per control cycle, like the trace. The classifier's transfer functions are
    calibrated on the stop-free model with the tyre on the road
    (docs/model.md#bump-and-rebound-stops), so any of these is a sign that the run left the
    range the ECU was calibrated for.

    Parameters
    ----------
    params : VehicleParams
        The plant's vehicle (its travels and tyre model are reported with the figures).
    """

    def __init__(self, params) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        self.cycles = 0
        self.stop_cycles = 0         # either corner beyond its travel
        self.bump_stop_cycles = 0    # either corner beyond its bump travel
        self.rebound_stop_cycles = 0
        self.lift_off_cycles = 0     # either wheel off the road
        self.max_compression_m = 0.0  # largest -d of either corner
        self.max_extension_m = 0.0    # largest +d

    def record(self, s) -> None:
        """One cycle's sample ``s`` (a :class:`plant.simulate.PlantSample`)."""
        self.cycles += 1
        d_lo, d_hi = (s.d1_m, s.d2_m) if s.d1_m <= s.d2_m else (s.d2_m, s.d1_m)
        if -d_lo > self.max_compression_m:
            self.max_compression_m = -d_lo
        if d_hi > self.max_extension_m:
            self.max_extension_m = d_hi
        if s.on_stop_front or s.on_stop_rear:
            self.stop_cycles += 1
            if d_lo < -self.params.bump_travel_m:
                self.bump_stop_cycles += 1
            if d_hi > self.params.rebound_travel_m:
                self.rebound_stop_cycles += 1
        if s.lift_off_front or s.lift_off_rear:
            self.lift_off_cycles += 1

    def results(self, cycle_s: float) -> dict:
        """The figures as JSON values (an infinite travel, no stop, is ``None``)."""
        p = self.params
        n = max(self.cycles, 1)

        def travel(x: float) -> float | None:
            return None if math.isinf(x) else x

        return {
            "vehicle_stops": p.describe_stops(),
            "bump_travel_m": travel(p.bump_travel_m),
            "rebound_travel_m": travel(p.rebound_travel_m),
            "unilateral_tyre": p.unilateral_tyre,
            "cycles": self.cycles,
            "time_at_stops_s": round(self.stop_cycles * cycle_s, 6),
            "time_at_stops_share": self.stop_cycles / n,
            "time_at_bump_stop_s": round(self.bump_stop_cycles * cycle_s, 6),
            "time_at_rebound_stop_s": round(self.rebound_stop_cycles * cycle_s, 6),
            "max_compression_m": self.max_compression_m,
            "max_extension_m": self.max_extension_m,
            "max_deflection_m": max(self.max_compression_m, self.max_extension_m),
            "lift_off_cycles": self.lift_off_cycles,
            "lift_off_share": self.lift_off_cycles / n,
        }
