"""The ECU node: an ECU app (``step(t_ns, frames) -> frames``) behind python-can.

The node collects received frames and steps the app once per plant cycle, triggered by the
cycle's PLANT_AccelAxle (the plant sends it last in its cycle group, so the speed and body
frames of that cycle are already in). Of the app's output, ECU_Status and ECU_FaultCounters
go out before ECU_DamperCmd, so on the hub the command is the last frame of a cycle and the
plant's next cycle is caused by it: the bus order is deterministic.

Time:

- lockstep: simulated. ``t_ns`` is the plant's cycle counter (unwrapped from uint16) times
  the cycle; a counter that jumps back or too far (a restarted plant) moves time on by one
  cycle, so time never runs backwards.
- realtime: ``time.monotonic_ns()`` since the node started.

Peer loss: after ``peer_timeout_s`` of wall time without a PLANT_AccelAxle (once one has been
seen) the plant counts as lost (reported). The node then steps the app every cycle by
itself with no frames, so the app's own deadline monitors take it into its failsafe and its
commands keep coming; when the plant returns, the node follows it again. A frame that does
not pass the E2E CRC, or has the wrong length, never triggers a step (it is still handed to
the app, which counts it).

Lifetime: the node runs until SIGINT/SIGTERM; a plant that stops (or dies) is first lost,
then stepped through failsafe, and its commands keep coming, because an ECU on a vehicle bus
outlives any one sender. Three options end it on its own: ``max_cycles`` steps,
``idle_exit_s`` without any frame, ``plant_gone_exit_s`` without a plant cycle (whatever
else the bus carries). SIGINT/SIGTERM stop the loop cleanly (bus shut down, stats written
by the caller).
"""

from __future__ import annotations

import logging
import time
from typing import Callable

from dbc import load_database
from dbc.frame import Frame
from dbc.link.node import NodeBase
from dbc.link.stop import StopFlag
from dbc.link.timings import Timings
from ecu.drive import CYCLE_NS, MAX_COUNTER_JUMP, CycleClock, EcuAppLike, LockstepDriver

log = logging.getLogger(__name__)

#: after a reconnect the node holds its sends this long, so the logger is back first [s]
RESUME_GRACE_S = 0.5

#: lockstep: wall time without a plant cycle before the plant counts as lost [s]
LOCKSTEP_PEER_TIMEOUT_S = 1.0
#: realtime: the same, much shorter (the plant sends every 2 ms) [s]
REALTIME_PEER_TIMEOUT_S = 0.05

__all__ = ["EcuNode", "CycleClock", "MAX_COUNTER_JUMP", "CYCLE_NS", "LOCKSTEP_PEER_TIMEOUT_S",
           "REALTIME_PEER_TIMEOUT_S"]


class EcuNode(NodeBase):
    """Runs an ECU app on a python-can bus.

    Parameters
    ----------
    bus : can.BusABC
    app : object with ``step(t_ns, frames) -> frames``
    mode : str
        ``"lockstep"`` or ``"realtime"``.
    cycle_ns : int
        Control cycle [ns].
    stop : StopFlag, optional
    max_cycles : int, optional
        Stop after this many app steps (tests).
    idle_exit_s : float, optional
        Stop when no frame at all arrived for this long after the plant was seen (the end of
        a run); None runs until stopped.
    after_step : callable, optional
        Called after every step whose frames were sent (the ECU's NVM writer).
    plant_gone_exit_s : float, optional
        Stop when no plant cycle (PLANT_AccelAxle) arrived for this long after one was seen,
        whatever else the bus carries; until then a lost plant is stepped through failsafe
        as usual. None runs until stopped.
    """

    name = "ecu"

    def __init__(self, bus, app: EcuAppLike, *, mode: str = "lockstep", cycle_ns: int = CYCLE_NS,
                 stop: StopFlag | None = None, peer_timeout_s: float | None = None,
                 max_cycles: int | None = None, idle_exit_s: float | None = None,
                 plant_gone_exit_s: float | None = None, progress: Callable[[dict], None] | None = None, db=None,
                 reopen: Callable[[], object] | None = None,
                 on_event: Callable[[dict], None] | None = None,
                 after_step: Callable[[], None] | None = None) -> None:
        super().__init__(bus, mode=mode, stop=stop, reopen=reopen, on_event=on_event,
                         resume_grace_s=RESUME_GRACE_S)
        self.app = app
        self.cycle_ns = int(cycle_ns)
        if peer_timeout_s is None:
            peer_timeout_s = LOCKSTEP_PEER_TIMEOUT_S if mode == "lockstep" else REALTIME_PEER_TIMEOUT_S
        self.peer_timeout_s = float(peer_timeout_s)
        self.max_cycles = max_cycles
        self.idle_exit_s = idle_exit_s
        self.plant_gone_exit_s = plant_gone_exit_s
        #: why the loop ended on its own ("max_cycles", "idle", "plant_gone"), None if stopped
        self.exit_reason: str | None = None
        self.progress = progress
        #: called after each step's frames went out (the NVM writer: never before the command)
        self.after_step = after_step
        # the stepping rule (pending frames, trigger, cycle clock, increasing t_ns, send order)
        # is ecu.drive's LockstepDriver, the one cdc-sil replay runs: the two cannot drift
        self.driver = LockstepDriver(app, cycle_ns=self.cycle_ns, db=db)
        self._rule = self.driver.rule
        self.clock = self.driver.clock
        self.self_steps = 0
        self.t_step = Timings()
        self.t_send = Timings()
        self.t_react = Timings()  # trigger frame received -> command sent
        self.app_stats_errors = 0
        self.plant_seen = False
        self.plant_lost = False
        #: IDs the CAN matrix gives the plant as sender
        self._plant_ids = frozenset(m.frame_id for m in load_database().messages if "PLANT" in m.senders)
        self._t0_ns = time.monotonic_ns()

    @property
    def steps(self) -> int:
        """App steps so far (the driver's count)."""
        return self.driver.steps

    @property
    def _last_t_ns(self) -> int:
        return self.driver.last_t_ns

    # -- helpers ---------------------------------------------------------------------------
    def _is_trigger(self, rx) -> bool:
        # lockstep: a plant cycle only if the clock takes its counter (a replayed or forged
        # counter keeps neither the plant "alive" nor the time moving: ecu.cycle_rule)
        return self.driver.accepts(rx) if self.mode == "lockstep" else self._rule.is_trigger(rx)

    def _now_ns(self) -> int:
        return time.monotonic_ns() - self._t0_ns

    def _event(self, kind: str, detail: str) -> None:
        self._peer_event(max(self._last_t_ns, 0), kind, detail)

    def _step(self, step: Callable[[], list[Frame] | None], t_trigger: float | None) -> None:
        """Run one driver call (push, free_run or step_at) and send what it returns."""
        perf = time.perf_counter
        ta = perf()
        # the driver orders status and fault counters before the command (it closes the cycle)
        out = step()
        tb = perf()
        if out is None:
            return
        self.sender.send(out)
        tc = perf()
        self.t_step.add_s(tb - ta)
        self.t_send.add_s(tc - tb)
        if t_trigger is not None:
            self.t_react.add_s(tc - t_trigger)
        if self.after_step is not None:
            self.after_step()

    # -- run (NodeBase.run times it) --------------------------------------------------------
    def _loop(self) -> None:
        perf = time.perf_counter
        stop = self.stop
        driver = self.driver
        pending: list = []  # realtime only (received records); lockstep frames wait in the driver
        last_plant = perf()
        last_any = perf()
        next_self_step = 0.0
        next_progress = perf() + 1.0
        cycle_s = self.cycle_ns * 1e-9
        lockstep = self.mode == "lockstep"
        gone_s = self.plant_gone_exit_s
        n_bus_events = len(self.link.events)
        while not stop:
            if self.max_cycles is not None and self.steps >= self.max_cycles:
                self.exit_reason = "max_cycles"
                return
            now = perf()
            if gone_s is not None and self.plant_seen and now - last_plant >= gone_s:
                # checked before receiving: other senders on the bus must not keep it alive
                self.exit_reason = "plant_gone"
                self._event("plant_gone", f"no PLANT_AccelAxle for {gone_s:g} s: the ECU stops")
                return
            if self.plant_lost or (not lockstep and self.plant_seen):
                # free-running: step at least once per cycle of wall time
                timeout = max(next_self_step - now, 0.0) if self.plant_lost else \
                    max(last_plant + 1.5 * cycle_s - now, 0.0)
            else:
                timeout = 0.05
            msg = self._recv(timeout)
            now = perf()
            if len(self.link.events) != n_bus_events:
                new, n_bus_events = self.link.events[n_bus_events:], len(self.link.events)
                if lockstep and any(e["event"] == "bus_back" for e in new):
                    driver.bus_gap()  # the plant's cycles of the gap were missed: a silence
            if msg is not None:
                f = self._count(msg)
                last_any = now
                rx = driver.receive(f)  # checked and decoded once, here
                trigger = self._is_trigger(rx)
                if trigger:
                    if self.plant_lost:
                        self.plant_lost = False
                        self._event("plant_back", "plant cycles arrive again")
                    self.plant_seen = True
                    last_plant = now
                if lockstep:
                    self._step(lambda: driver.push_received(rx), now if trigger else None)
                else:
                    pending.append(rx)
                    if trigger:
                        self._step(lambda: driver.step_at(self._now_ns(), pending), now)
                        pending = []
                if trigger or not self.plant_seen or f.can_id in self._plant_ids:
                    continue
                # a frame of another sender (a tester, a flooder): it must not hold back the
                # time checks below (plant lost, self steps into failsafe, late cycles). The
                # plant's own frames do: in lockstep its next cycle group may come right
                # after it waited a full timeout for a command, and is no loss.
            # no plant cycle arrived within the timeout
            if not self.plant_seen:
                continue
            if self.idle_exit_s is not None and now - last_any >= self.idle_exit_s:
                self.exit_reason = "idle"
                return
            if not self.plant_lost and now - last_plant >= self.peer_timeout_s:
                self.plant_lost = True
                self._event("plant_lost", f"no PLANT_AccelAxle for {self.peer_timeout_s:g} s: stepping "
                                          "alone so the ECU's deadlines take it to failsafe")
                next_self_step = now
            if self.plant_lost and now >= next_self_step:
                if lockstep:
                    self._step(driver.free_run, None)
                else:
                    self._step(lambda: driver.step_at(self._now_ns(), pending), None)
                    pending = []
                self.self_steps += 1
                next_self_step += cycle_s
                if next_self_step < now:  # fell behind: do not burst to catch up
                    next_self_step = now + cycle_s
            elif not lockstep and not self.plant_lost and now - last_plant >= 1.5 * cycle_s:
                # realtime: a late plant cycle; step on time so the deadlines run on wall time
                self._step(lambda: driver.step_at(self._now_ns(), pending), None)
                pending = []
                self.self_steps += 1
                last_plant = now - 0.5 * cycle_s
            if self.progress is not None and now >= next_progress:
                next_progress = now + 1.0
                self.progress(self.stats())

    def stats(self) -> dict:
        out = {
            **self.node_stats(),
            "steps": self.steps,
            "self_steps": self.self_steps,
            "sim_time_s": round(max(self._last_t_ns, 0) * 1e-9, 6),
            "plant_restarts_seen": self.clock.restarts,
            "pending_dropped": self.driver.pending_dropped,
            "exit_reason": self.exit_reason,
            "timing_us": {"app_step": self.t_step.summary(), "send": self.t_send.summary(),
                          "trigger_to_command_sent": self.t_react.summary()},
        }
        kernels = getattr(self.app, "kernels", None)
        if isinstance(kernels, str):  # which implementation ran: "pure" or "compiled" (ecu.kernels)
            out["kernels"] = kernels
        faults = getattr(self.app, "faults", None)
        if isinstance(faults, dict):
            out["app_faults"] = dict(faults)
        app_stats = getattr(self.app, "stats", None)
        if callable(app_stats):
            try:
                out["app"] = app_stats()
            except Exception as exc:  # stats are a report, never a crash
                self.app_stats_errors += 1
                log.warning("ECU app stats failed: %s: %s", type(exc).__name__, exc)
                out["app"] = {"error": f"{type(exc).__name__}: {exc}", "failures": self.app_stats_errors}
        return out
