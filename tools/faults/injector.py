"""The fault injector process: a bus client that injects the episodes of a schedule.

``python -m tools.faults.injector --schedule FILE.json [--seed N] [--stats-file F] [bus options]``

It follows the plant's simulated time from the PLANT_AccelAxle frames it receives (their
CycleCounter, unwrapped; the hub never echoes its own frames, so every axle frame it sees is
the plant's) and, on each new plant cycle, sends what :func:`tools.faults.inject.frames_for_cycle`
gives for every active episode. The frames react to the plant's latest frames, so a fault
lands in the cycle it was scheduled for. A ``burst`` episode is paced on wall time at its
rate (the bus limit) for its duration, reading the bus in between so the hub never sees a
deaf client.

Error frames: python-can's socketcand client has no wire form for sending one (it writes
``< send ID DLC ... >`` and drops the error flag; only a server can emit ``< error ... >``),
so on the SIL hub an injected error frame arrives as an empty data frame with ID 0x000.
The injector sends them anyway (that path must not hurt either) and reports the fact; the
ECU's error-frame handling is exercised at app level by ``cdc-sil fuzz``.

Ends on SIGINT/SIGTERM, or after ``--idle-exit-s`` without frames once the plant was seen;
then writes its stats (frames by kind and by ID, episodes with their first and last
simulated cycle) to ``--stats-file``.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time

CYCLE_S = 0.002


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dbc.link.options import add_bus_arguments

    parser.add_argument("--schedule", required=True, metavar="FILE", help="episodes as JSON (list of Episode fields)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random generators (default 0)")
    parser.add_argument("--stats-file", metavar="FILE", help="write the stats as JSON here")
    parser.add_argument("--idle-exit-s", type=float, default=3.0, metavar="S",
                        help="end after this long without frames once the plant was seen (default 3)")
    add_bus_arguments(parser)


def load_schedule(path: str) -> list:
    from tools.errors import UsageError
    from tools.faults.inject import Episode

    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        return [Episode(**e) for e in data]
    except (OSError, ValueError, TypeError) as exc:
        raise UsageError(f"bad schedule {path}: {exc}") from None


class Injector:
    """The injection loop on an open python-can bus (see the module doc)."""

    def __init__(self, bus, episodes, *, seed: int = 0, stop=None, idle_exit_s: float = 3.0) -> None:
        import can

        from dbc import FRAME_IDS, MSG_ACCEL_AXLE
        from dbc.codec import RawCodec
        from dbc.e2e import DATA_IDS, check_crc
        from dbc.link.sender import FrameSender
        from dbc.link.stop import StopFlag
        from tools.faults.inject import ECU_INPUTS

        self._can = can
        self.bus = bus
        self.episodes = list(episodes)
        self.rng = random.Random(seed)
        self.stop = stop if stop is not None else StopFlag()
        self.idle_exit_s = idle_exit_s
        self.sender = FrameSender(bus)
        self._inputs = {FRAME_IDS[n]: n for n in ECU_INPUTS}
        self._crc = {FRAME_IDS[n]: (DATA_IDS[n], check_crc) for n in ECU_INPUTS}
        self._axle_id = FRAME_IDS[MSG_ACCEL_AXLE]
        self._axle = RawCodec()[MSG_ACCEL_AXLE]
        self.last: dict[str, bytes] = {}
        self.cycle = -1
        self._counter: int | None = None
        self.by_kind = {e.kind: 0 for e in self.episodes}
        self.error_frames_sent = 0
        self.send_errors = 0
        self.received = 0
        self.ep_stats = [dict(e.to_dict(), frames=0, first_cycle=None, last_cycle=None) for e in self.episodes]
        self._burst_done = [False] * len(self.episodes)
        self._next_k = [0] * len(self.episodes)  # next cycle (in the episode) an injection is due
        self._done = [0] * len(self.episodes)    # injections made

    # -- time ------------------------------------------------------------------------------
    def _advance(self, counter: int) -> bool:
        """Unwrap the plant's CycleCounter; True on a new cycle."""
        if self._counter is None:
            self.cycle = max(self.cycle + 1, counter)
        else:
            delta = (counter - self._counter) & 0xFFFF
            if delta == 0 or delta > 0x8000:  # the same or an older cycle: nothing new
                return False
            self.cycle += delta
        self._counter = counter
        return True

    def _take(self, msg) -> bool:
        """Record one received message; True if it starts a new plant cycle."""
        self.received += 1
        cid = msg.arbitration_id
        if msg.is_extended_id or msg.is_error_frame or cid not in self._inputs:
            return False
        data = bytes(msg.data)
        data_id, check = self._crc[cid]
        if not data or not check(data_id, data):
            return False
        self.last[self._inputs[cid]] = data
        if cid == self._axle_id and len(data) == self._axle.length:
            return self._advance(self._axle.decode_raw(data).CycleCounter)
        return False

    # -- sending ---------------------------------------------------------------------------
    def _send(self, i: int, frames) -> None:
        if not frames:
            return
        ep = self.ep_stats[i]
        data = [f for f in frames if not f.is_error_frame]
        errors = [f for f in frames if f.is_error_frame]
        if data:
            before = self.sender.errors
            self.sender.send(data)
            self.send_errors += self.sender.errors - before
        for f in errors:
            try:
                self.bus.send(self._can.Message(arbitration_id=f.can_id, is_extended_id=False,
                                                is_error_frame=True, dlc=0))
                self.error_frames_sent += 1
            except (self._can.CanError, OSError, ValueError):
                self.send_errors += 1
        n = len(frames)
        ep["frames"] += n
        self.by_kind[ep["kind"]] += n
        if ep["first_cycle"] is None:
            ep["first_cycle"] = self.cycle
        ep["last_cycle"] = self.cycle

    def _on_cycle(self) -> None:
        """Inject what is due at the newest plant cycle (see :meth:`run`: the bus is drained
        first, so the frames copy the plant's latest state; a slow injector skips injections
        rather than sending stale copies late)."""
        from tools.faults.inject import frames_for_cycle

        t_s = self.cycle * CYCLE_S
        for i, ep in enumerate(self.episodes):
            if ep.kind == "burst":
                if not self._burst_done[i] and t_s >= ep.start_s:
                    self._burst(i, ep)
                continue
            if ep.start_s <= t_s < ep.end_s:
                k = self.cycle - int(round(ep.start_s / CYCLE_S))
                due = self._next_k[i]
                if k < due:
                    continue
                # the injection index (rotation over inputs, lengths) counts injections made
                self._send(i, frames_for_cycle(ep, self._done[i] * ep.every_cycles, self.rng, self.last))
                self._done[i] += 1
                # the next one every_cycles after this one: a late injection moves the grid
                # rather than leaving the next one a few cycles behind it (two spoofed body
                # frames 12 ms apart kept a test bench ECU from trusting its body sensor for
                # longer than its failsafe hold, which one sparse fault must never do)
                self._next_k[i] = k + ep.every_cycles
                if k > due:
                    self.ep_stats[i]["late_cycles"] = self.ep_stats[i].get("late_cycles", 0) + (k - due)

    def _burst(self, i: int, ep) -> None:
        from tools.faults.inject import gen_burst

        self._burst_done[i] = True
        slot_s = 0.005
        t0 = time.perf_counter()
        sent = 0
        self.ep_stats[i]["sim_start_cycle"] = self.cycle
        while not self.stop:
            now = time.perf_counter()
            if now - t0 >= ep.burst_wall_s:
                break
            # what the rate owes by now (a late slot catches up, capped at 4 slots' worth)
            n = min(int(ep.burst_rate_fps * (now - t0)) - sent, int(4 * slot_s * ep.burst_rate_fps))
            if n > 0:
                self._send(i, gen_burst(n))
                sent += n
            # keep reading: the hub must not see a deaf client, and the plant's time goes on
            t_next = t0 + (int((now - t0) / slot_s) + 1) * slot_s
            while True:
                rest = t_next - time.perf_counter()
                msg = self._recv(max(rest, 0.0)) if rest > 0 else None
                if msg is None:
                    break
                self._take(msg)
        wall = time.perf_counter() - t0
        self.ep_stats[i].update(wall_s=round(wall, 4), achieved_fps=round(sent / wall, 1) if wall > 0 else 0.0,
                                sim_end_cycle=self.cycle)

    def _recv(self, timeout_s: float):
        try:
            return self.bus.recv(timeout=timeout_s)
        except Exception:  # a bus fault must not kill the injector
            time.sleep(min(timeout_s, 0.01))
            return None

    # -- run -------------------------------------------------------------------------------
    def run(self) -> dict:
        seen = False
        last_rx = time.monotonic()
        t0 = time.monotonic()
        while not self.stop:
            msg = self._recv(0.05)
            now = time.monotonic()
            if msg is None:
                if seen and now - last_rx >= self.idle_exit_s:
                    break
                continue
            seen = True
            last_rx = now
            new_cycle = self._take(msg)
            # drain what is already buffered, so an injection copies the plant's newest frames
            for _ in range(1000):
                more = self._recv(0.0)
                if more is None:
                    break
                new_cycle |= self._take(more)
            if new_cycle:
                self._on_cycle()
        return self.stats(time.monotonic() - t0)

    def stats(self, wall_s: float = 0.0) -> dict:
        from dbc.link.stats import named_counts

        return {"node": "injector", "frames_by_kind": dict(self.by_kind),
                "frames_total": sum(self.by_kind.values()),
                "frames_sent_bus": named_counts(self.sender.sent),
                "error_frames_sent": self.error_frames_sent, "send_errors": self.send_errors,
                "received": self.received, "last_cycle": self.cycle, "episodes": self.ep_stats,
                "wall_time_s": round(wall_s, 3), "stopped_by": self.stop.name}


def run(args: argparse.Namespace) -> int:
    from dbc.link.options import open_bus
    from dbc.link.stats import emit_stats
    from dbc.link.stop import StopFlag

    episodes = load_schedule(args.schedule)
    stop = StopFlag().install()
    bus = open_bus(args)
    print("injector: ready", file=sys.stderr, flush=True)
    inj = Injector(bus, episodes, seed=args.seed, stop=stop, idle_exit_s=args.idle_exit_s)
    try:
        stats = inj.run()
    finally:
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001 - the stats matter more than a clean socket close
            pass
        stop.restore()
    emit_stats(stats, args.stats_file)
    print(f"injector: {stats['frames_total']} frames injected {stats['frames_by_kind']}", file=sys.stderr, flush=True)
    return 0


def main(argv=None) -> int:
    from tools.errors import module_main

    return module_main(argv, prog="python -m tools.faults.injector",
                       description="inject bus faults in step with the plant's cycles",
                       add_arguments=add_arguments, run=run, name="injector")


if __name__ == "__main__":
    sys.exit(main())
