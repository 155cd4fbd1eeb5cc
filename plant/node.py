"""The plant node: :class:`plant.app.PlantApp` behind python-can, lockstep or realtime.

Lockstep (docs/design.md#lockstep): the plant is the time master. A cycle is

    send frames(k)  ->  integrate(k) and build frames(k+1)  ->  wait for the command echoing k
                    ->  send frames(k+1)  ->  end_cycle(k) ...

so the hub round trip and the ECU's computation overlap the integration, and the frames of
the next cycle (which the command of cycle k cannot change, it applies from t_k+1 on) go out
the moment the command arrives, before the command is even checked: the critical path per
cycle is one round trip plus the ECU step. A command missing after ``lockstep_timeout_s`` of wall time is a deadline miss (the
app holds the last current); after ``lost_after_misses`` misses in a row the ECU counts as
lost (reported), the plant then waits only ``lost_wait_s`` per cycle so a restarted ECU can
rejoin, and its own command timeout takes the valves to the default current.

Realtime: cycles start on a drift-free wall-clock schedule ``t0 + k*cycle``; the plant never
waits for commands, it takes whatever arrived during the previous cycle. Lateness of each
cycle start (jitter) is recorded; a start later than half a cycle is a deadline miss. The
ECU counts as lost after ``realtime_lost_s`` without a command.

Both end on SIGINT/SIGTERM (clean: bus shut down, stats written) or at the scenario's end.
"""

from __future__ import annotations

import math
import time
from typing import Callable

from dbc.intake import RxKind
from dbc.link.node import NodeBase
from dbc.link.stop import StopFlag
from dbc.link.timings import Timings
from plant.app import PlantApp

#: after a reconnect the node holds its sends this long, so the logger is back first [s]
RESUME_GRACE_S = 0.5

#: wall-clock wait for the command of a cycle in lockstep before it counts as missed [s]
LOCKSTEP_TIMEOUT_S = 1.0
#: the first cycle may wait longer (the ECU's first step warms its caches) [s]
FIRST_CYCLE_TIMEOUT_S = 5.0
#: misses in a row after which the ECU counts as lost
LOST_AFTER_MISSES = 3
#: wait per cycle while the ECU is lost (about real time, so a restarted ECU can rejoin) [s]
LOST_WAIT_S = 0.002
#: realtime: no command for this long counts as ECU lost [s]
REALTIME_LOST_S = 0.1
#: realtime: a cycle later than this many cycles restarts the schedule instead of catching up
REALTIME_REBASE_CYCLES = 25
#: realtime: poll instead of sleeping for the last part of each cycle wait [s]
REALTIME_SPIN_S = 0.0002


class PlantNode(NodeBase):
    """Runs a :class:`PlantApp` on a python-can bus.

    Parameters
    ----------
    bus : can.BusABC
        Any python-can bus (the SIL hub via socketcand, virtual, socketcan ...).
    app : PlantApp
    mode : str
        ``"lockstep"`` or ``"realtime"`` (default: the app's mode).
    stop : StopFlag, optional
        Polled every cycle; the node stops cleanly when it is set.
    progress : callable, optional
        Called with ``(cycle, n_cycles, stats_so_far)`` about twice per wall second.
    """

    name = "plant"

    def __init__(self, bus, app: PlantApp, *, mode: str | None = None, stop: StopFlag | None = None,
                 lockstep_timeout_s: float = LOCKSTEP_TIMEOUT_S,
                 first_cycle_timeout_s: float = FIRST_CYCLE_TIMEOUT_S,
                 lost_after_misses: int = LOST_AFTER_MISSES, lost_wait_s: float = LOST_WAIT_S,
                 realtime_lost_s: float = REALTIME_LOST_S, realtime_spin_s: float = REALTIME_SPIN_S,
                 progress: Callable[[int, int, dict], None] | None = None,
                 reopen: Callable[[], object] | None = None,
                 on_event: Callable[[dict], None] | None = None) -> None:
        super().__init__(bus, mode=app.mode if mode is None else mode, stop=stop, reopen=reopen,
                         on_event=on_event, resume_grace_s=RESUME_GRACE_S)
        self.app = app
        self.lockstep_timeout_s = float(lockstep_timeout_s)
        self.first_cycle_timeout_s = float(first_cycle_timeout_s)
        self.lost_after_misses = int(lost_after_misses)
        self.lost_wait_s = float(lost_wait_s)
        self.realtime_lost_s = float(realtime_lost_s)
        self.realtime_spin_s = float(realtime_spin_s)
        self.progress = progress
        self._next_progress = 0.0
        self.t_integrate = Timings()   # integrate(k) + building frames(k+1)
        self.t_wait = Timings()        # after integrate until the command arrived
        self.t_round_trip = Timings()  # frames(k) sent -> command(k) received
        self.t_end = Timings()         # end_cycle(k)
        self.t_send = Timings()        # sending frames(k+1)
        self.t_cycle = Timings()       # one whole cycle
        self.jitter = Timings()        # realtime: lateness of each cycle start
        self.realtime_misses = 0
        self._ecu_lost = False
        self._misses_in_row = 0

    # -- bus -----------------------------------------------------------------------------
    def _take(self, msg, pending: list) -> object:
        f = self.app.receive(self._count(msg))  # checked and decoded once, here
        pending.append(f)
        return f

    def _peer(self, kind: str, detail: str) -> None:
        self._peer_event(self.app.t_ns, kind, detail)

    # -- run (NodeBase.run times it: to the scenario's end or until stopped) -------------
    def _loop(self) -> None:
        self._next_progress = self._t_start + 0.5
        if self.mode == "lockstep":
            self._run_lockstep()
        else:
            self._run_realtime()

    def _tick_progress(self) -> None:
        if self.progress is not None:
            now = time.perf_counter()
            if now >= self._next_progress:
                self._next_progress = now + 0.5
                self.progress(self.app.cycle, self.app.n_cycles, self._live())

    def _live(self) -> dict:
        el = time.perf_counter() - self._t_start
        sim = self.app.t_ns * 1e-9
        return {"sim_time_s": sim, "wall_time_s": el, "real_time_factor": sim / el if el > 0 else 0.0,
                "deadline_misses": self.app.counters.deadline_misses}

    def _run_lockstep(self) -> None:
        app, sender, stop = self.app, self.sender, self.stop
        perf = time.perf_counter
        pending: list = []
        if app.done:
            return
        t_sent = perf()
        sender.send(app.begin_cycle())
        first = True
        while not stop:
            t0 = perf()
            app.integrate()
            t1 = perf()
            if self._ecu_lost:
                timeout = self.lost_wait_s
            else:
                timeout = self.first_cycle_timeout_s if first else self.lockstep_timeout_s
            deadline = t_sent + timeout
            got = False
            while True:
                msg = self._recv(deadline - perf())
                if msg is not None:
                    if app.answers_cycle(self._take(msg, pending)):
                        got = True
                        break
                    continue
                if perf() >= deadline or stop:
                    break
            t2 = perf()
            t_prev_sent = t_sent
            last = app.cycle + 1 >= app.n_cycles
            if not last and not stop:
                # the next cycle's frames do not depend on this cycle's command: send them
                # first, so end_cycle() is off the critical path
                t_sent = perf()
                sender.send(app.next_frames)
            t3 = perf()
            app.end_cycle_received(pending)
            pending = []
            if not app.done:
                app.begin_cycle()  # the frames just sent; counts them
            t4 = perf()
            self._account(got, t_prev_sent, t2)
            first = False
            self.t_integrate.add_s(t1 - t0)
            self.t_end.add_s(t4 - t3)
            if last or stop:
                break
            self.t_wait.add_s(t2 - t1)
            self.t_send.add_s(t3 - t2)
            self.t_cycle.add_s(t4 - t0)
            self._tick_progress()

    def _account(self, got: bool, t_sent: float, t_got: float) -> None:
        if got:
            self.t_round_trip.add_s(t_got - t_sent)
            if self._ecu_lost:
                self._ecu_lost = False
                self._peer("ecu_back", "commands echo the cycle again")
            self._misses_in_row = 0
        else:
            self._misses_in_row += 1
            if not self._ecu_lost and self._misses_in_row >= self.lost_after_misses:
                self._ecu_lost = True
                self._peer("ecu_lost", f"{self._misses_in_row} cycles without a command; the plant's "
                                       "own timeout takes over")

    def _run_realtime(self) -> None:
        app, sender, stop = self.app, self.sender, self.stop
        mono = time.monotonic_ns
        cycle_ns = app.cycle_ns
        cmd_id = app.command_can_id
        spin_ns = int(self.realtime_spin_s * 1e9)
        pending: list = []
        t0_ns = mono() + 2 * cycle_ns
        last_cmd_ns = t0_ns
        k = 0
        while not app.done and not stop:
            sched = t0_ns + k * cycle_ns
            while True:
                now = mono()
                if now >= sched:
                    break
                # sleep in select() until spin_ns before the tick, then poll: select's wake-up
                # is ~0.1 ms late, a poll loop for the last 0.2 ms is not
                left = sched - now
                msg = self._recv((left - spin_ns) * 1e-9 if left > spin_ns else 0.0)
                if msg is not None:
                    f = self._take(msg, pending)
                    # an 11-bit command frame only (the record's kind says so): a 29-bit frame
                    # or an error frame with the command's ID is not a command
                    if f.kind is RxKind.CONSUMED and f.can_id == cmd_id:
                        last_cmd_ns = mono()
                if stop:
                    return
            late_ns = now - sched
            self.jitter.add_s(late_ns * 1e-9)
            if late_ns > cycle_ns // 2:
                self.realtime_misses += 1
            if late_ns > REALTIME_REBASE_CYCLES * cycle_ns:
                # a stall (bus reconnect, machine frozen): do not burst through the missed
                # cycles, restart the schedule from now; simulated time pauses for the stall
                t0_ns += late_ns
                self._peer("schedule_rebased", f"stalled {late_ns * 1e-6:.0f} ms: schedule restarted")
            if k > 0:
                app.end_cycle_received(pending)
                pending = []
            ts = time.perf_counter()
            sender.send(app.begin_cycle())
            ti = time.perf_counter()
            app.integrate()
            te = time.perf_counter()
            self.t_send.add_s(ti - ts)
            self.t_integrate.add_s(te - ti)
            silent_ns = mono() - last_cmd_ns
            if not self._ecu_lost and silent_ns > self.realtime_lost_s * 1e9:
                self._ecu_lost = True
                self._peer("ecu_lost", f"no command for {silent_ns * 1e-6:.0f} ms")
            elif self._ecu_lost and silent_ns < cycle_ns * 5:
                self._ecu_lost = False
                self._peer("ecu_back", "commands arrive again")
            k += 1
            self._tick_progress()
        if not stop and k > 0:
            app.end_cycle_received(pending)

    # -- report --------------------------------------------------------------------------
    def stats(self) -> dict:
        """Everything the node measured plus the app's results (JSON-serialisable)."""
        app = self.app
        res = app.results()
        sim = res["sim_time_s"]
        wall = self.wall_time_s
        out = {
            **self.node_stats(),
            "scenario": app.scenario.name,
            "seed": app.scenario.seed,
            "complete": app.done,
            "kernels": app.kernels,
            "sim_time_s": sim,
            "real_time_factor": round(sim / wall, 3) if wall > 0 else None,
            "timing_us": {
                "integrate_and_next_frames": self.t_integrate.summary(),
                "wait_for_command": self.t_wait.summary(),
                "round_trip": self.t_round_trip.summary(),
                "end_cycle": self.t_end.summary(),
                "send": self.t_send.summary(),
                "cycle": self.t_cycle.summary(),
            },
            "app": res,
        }
        if self.mode == "realtime":
            out["jitter_us"] = self.jitter.summary()
            out["realtime_deadline_misses"] = self.realtime_misses
        return out


def cycle_breakdown(stats: dict) -> str:
    """One line: where the wall time of a lockstep cycle goes (means in us)."""
    t = stats.get("timing_us", {})

    def m(key: str) -> float:
        return t.get(key, {}).get("mean_us", math.nan)

    return (f"cycle {m('cycle'):.0f} us = integrate+next frames {m('integrate_and_next_frames'):.0f} "
            f"+ wait for command {m('wait_for_command'):.0f} + end_cycle {m('end_cycle'):.0f} "
            f"+ send {m('send'):.0f}; round trip (send -> command) {m('round_trip'):.0f} us")
