"""PlantApp: the scenario's 2 ms cycles, tying the car, its inputs, sensors, frames and commands together."""

from __future__ import annotations

import math
from typing import Callable, Iterable, Sequence

from dbc import FRAME_IDS
from dbc.codec import RawCodec
from dbc.frame import Frame
from dbc.intake import Received
from plant.app.commands import CommandInput
from plant.app.frame_faults import FrameFaults
from plant.app.frames_out import FrameBuilder
from plant.app.inputs import CycleInputs
from plant.app.integration import CompiledIntegrator, PureIntegrator
from plant.app.rates import CHUNK_CYCLES, CYCLE_NS, SPEED_EVERY_CYCLES, STEP_NS, TRUTH_EVERY_CYCLES
from plant.app.records import Counters, CycleRecords, ModelRange
from plant.app.road_truth import RoadTruth
from plant.app.sensor_channels import SENSOR_ORDER, SensorChannels
from plant.app.sensor_frames import CompiledSensorFrames
from plant.app.valve import ValveLag
from plant.errors import ParameterError
from plant.kernels import resolve_kernels
from plant.params import VehicleParams
from plant.road import RoadSegment
from plant.scenario import Scenario
from plant.speed_profile import PiecewiseLinearSpeed


class PlantApp:
    """One SIL scenario as a pure app: sensor frames out, damper commands in.

    Parameters
    ----------
    scenario : Scenario
        Road, speed, noise, seed, duration, plant settings.
    params : VehicleParams
        The vehicle, already scaled for uncertainty (see
        :func:`plant.scenario.vehicle_params_for`).
    mode : str, optional
        ``"lockstep"``: only the command echoing the current cycle is applied (default:
        ``scenario.mode``). ``"realtime"``: the newest valid command is applied when it
        arrives, whatever cycle it echoes (up to
        :data:`plant.app.commands.REALTIME_MAX_ECHO_AGE` cycles old).
    cycle_ns : int
        Control cycle [ns], a whole number of 1 ms integrator steps.
    fixed_current_a : float, optional
        Ignore commands and hold this current (the passive reference run); no timeouts.
    emit_frames : bool
        False skips frame encoding (a fast reference run without a bus).
    db : cantools Database, optional
        The CAN matrix (default :func:`dbc.load_database`).
    secoc_key : bytes, optional
        16-byte AES-128 key: only authenticated commands apply (:mod:`dbc.secoc`).
    frame_faults : iterable of FrameFault, optional
        Transmitter faults of the plant's sensor frames (:mod:`plant.app.frame_faults`).
    kernels : str
        The per-cycle numeric work: ``"pure"`` Python (the reference), ``"compiled"`` (numba,
        the ``fast`` extra; :class:`plant.errors.KernelError` without it) or ``"auto"``
        (compiled iff numba imports). Both give the same bits; :attr:`kernels` says which runs.
    """

    def __init__(self, scenario: Scenario, params: VehicleParams, *, mode: str | None = None,
                 cycle_ns: int = CYCLE_NS, fixed_current_a: float | None = None,
                 emit_frames: bool = True, db=None, secoc_key: bytes | None = None,
                 frame_faults=(), kernels: str = "auto") -> None:
        if not isinstance(scenario, Scenario):
            raise ParameterError(f"scenario must be a Scenario, got {type(scenario).__name__}")
        if not isinstance(params, VehicleParams):
            raise ParameterError(f"params must be a VehicleParams, got {type(params).__name__}")
        mode = scenario.mode if mode is None else mode
        if mode not in ("lockstep", "realtime"):
            raise ParameterError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
        if isinstance(cycle_ns, bool) or not isinstance(cycle_ns, int) or cycle_ns <= 0 \
                or cycle_ns % STEP_NS:
            raise ParameterError(f"cycle_ns must be a positive multiple of {STEP_NS} ns, got {cycle_ns!r}")
        self.scenario = scenario
        self.params = params
        self.mode = mode
        self.cycle_ns = cycle_ns
        self.steps_per_cycle = cycle_ns // STEP_NS
        self.dt_s = STEP_NS * 1e-9
        self.n_cycles = int(round(scenario.duration_s * 1e9)) // cycle_ns
        self.fixed_current_a = None if fixed_current_a is None else self._clip_current(float(fixed_current_a))
        self.emit_frames = bool(emit_frames)
        settings = scenario.plant
        self.default_current_a = self._clip_current(settings.default_current_a)
        self.timeout_cycles = max(1, int(math.ceil(settings.command_timeout_s * 1e9 / cycle_ns - 1e-9)))
        lag = ValveLag.design(settings.valve_tau_s, self.dt_s)
        #: ``"pure"`` or ``"compiled"``: the path the cycles run on
        self.kernels = resolve_kernels(kernels)
        integrator = CompiledIntegrator if self.kernels == "compiled" else PureIntegrator
        self._integrator = integrator(params, self.dt_s, self.steps_per_cycle, lag)

        codec = RawCodec(db)
        self._frames = FrameBuilder(codec)
        faults = tuple(frame_faults)
        self.frame_faults = FrameFaults(faults, codec) if faults else None
        d = params.damper
        self._commands = CommandInput(codec, mode=mode, cycle_ns=cycle_ns,
                                      current_range_ma=(round(d.i_min_a * 1000), round(d.i_max_a * 1000)),
                                      secoc_key=secoc_key)
        #: The receive front end: a frame -> :class:`dbc.intake.Received` (kind, E2E length
        #: and CRC check, named fields), stateless. The node calls it once per frame, asks
        #: :meth:`answers_cycle` and hands the records to :meth:`end_cycle_received`.
        self.receive: Callable[[Frame], Received] = self._commands.receive
        segments = tuple(RoadSegment(length_m=s.length_m, level=s.level, gd_n0_m3=s.gd_n0_m3)
                         for s in scenario.road)
        self._road = RoadTruth(segments)
        self._inputs = CycleInputs(segments, PiecewiseLinearSpeed(points=scenario.speed_points),
                                   seed=scenario.seed, wheelbase_m=params.wheelbase_m, n_cycles=self.n_cycles,
                                   steps_per_cycle=self.steps_per_cycle, dt_s=self.dt_s,
                                   n_channels=len(SENSOR_ORDER), chunk_cycles=CHUNK_CYCLES)
        self._sensors = SensorChannels(scenario.sensors)
        self._fast_frames = CompiledSensorFrames(codec, self._sensors, self._integrator.out) \
            if self.kernels == "compiled" and self.emit_frames else None
        self.reset()

    # -- set-up ------------------------------------------------------------------------
    def _clip_current(self, i_a: float) -> float:
        d = self.params.damper
        return min(max(i_a, d.i_min_a), d.i_max_a)

    def reset(self) -> None:
        """Back to t = 0: same road, same noise, same frames as the first time."""
        self._k = 0
        self._i_front = self._i_rear = self.default_current_a  # valve current state [A]
        self._target_front = self._target_rear = (
            self.fixed_current_a if self.fixed_current_a is not None else self.default_current_a)
        self._last_cmd_cycle = -1
        self._in_timeout = False
        self._started = False  # step() has begun cycle 0
        self._road.reset()
        self._frames.reset()
        if self._fast_frames is not None:
            self._fast_frames.reset()
        self._commands.reset()
        self.counters = Counters()
        self.events: list[dict] = []
        self._records = CycleRecords(self.n_cycles, len(self._road.segments))
        self.model_range = ModelRange(self.params)
        inputs = self._inputs
        inputs.reset()
        self._profile = inputs.profile
        # at rest the damper carries no force, so the reset's current does not matter here
        self._sample = self._integrator.reset(inputs.q_front_m[0], inputs.q_rear_m[0])
        self._next_frames = self._build_frames(0, self._sample)

    # -- properties ----------------------------------------------------------------------
    @property
    def cycle(self) -> int:
        """Index of the current cycle (the one :meth:`begin_cycle` returns frames for)."""
        return self._k

    @property
    def t_ns(self) -> int:
        """Simulated time of the current cycle's start [ns]."""
        return self._k * self.cycle_ns

    @property
    def done(self) -> bool:
        """True once every cycle of the scenario has been integrated."""
        return self._k >= self.n_cycles

    @property
    def currents_a(self) -> tuple[float, float]:
        """Valve currents (front, rear) at the current cycle's start [A]."""
        return self._i_front, self._i_rear

    @property
    def targets_a(self) -> tuple[float, float]:
        """Valve targets (front, rear) for the current cycle [A]."""
        return self._target_front, self._target_rear

    @property
    def status_log(self) -> list[tuple[float, int, int, float, float, int]]:
        """ECU_Status as received: ``(t_s, RoadLevel, SensorUsed, ClassifierError, LogGdEstimate, FaultBits)``."""
        return self._commands.status_log

    # -- the cycle -----------------------------------------------------------------------
    def begin_cycle(self) -> list[Frame]:
        """Frames to send at the start of the current cycle (empty once :attr:`done`)."""
        if self._k >= self.n_cycles:  # done (the property's test, without its call: once per cycle)
            return []
        frames = self._next_frames
        sent = self.counters.sent
        for f in frames:
            cid = f.can_id
            sent[cid] = sent.get(cid, 0) + 1
        return frames

    def integrate(self) -> None:
        """Advance the current cycle (1 ms RK4 steps) with the held target; prepare the next frames."""
        k = self._k
        if k >= self.n_cycles:  # done
            return
        s = self._sample
        self._record(k, s)
        inputs = self._inputs
        self._i_front, self._i_rear, self._sample = self._integrator.cycle(
            inputs, k, self._target_front, self._target_rear, self._i_front, self._i_rear)
        nk = k + 1
        if nk < self.n_cycles:
            if nk - inputs.start >= inputs.chunk_cycles:
                inputs.load(nk)
            self._next_frames = self._build_frames(nk, self._sample)
        else:
            self._next_frames = []

    def end_cycle(self, frames: Iterable[Frame] = ()) -> None:
        """Take the frames received during the current cycle and move to the next one."""
        receive = self.receive
        self.end_cycle_received([receive(f) for f in frames])

    def end_cycle_received(self, received: Iterable[Received] = ()) -> None:
        """:meth:`end_cycle` for frames already through :attr:`receive` (the node's call)."""
        k = self._k
        if k >= self.n_cycles:  # done
            return
        cmd = None
        c = self.counters
        commands = self._commands
        take = commands.take
        payload = fv = None
        for rx in received:
            got = take(k, rx, c)
            if got is not None and payload is None:
                cmd, payload, fv = got
        if commands.conflicted(k):
            # two valid commands for this cycle with other data: a second sender; which one
            # is the ECU's cannot be known, so neither applies (counted by the intake)
            cmd = None
        if cmd is not None:
            commands.applied(k, payload, fv)
            c.commands_applied += 1
        if self.fixed_current_a is None:
            if cmd is not None:
                self._target_front, self._target_rear = cmd
                self._last_cmd_cycle = k
                if self._in_timeout:
                    self._in_timeout = False
                    self._event(k, "commands_resumed", "valid commands again: the ECU's current applies")
            else:
                c.deadline_misses += 1
                if self._last_cmd_cycle >= 0:
                    c.missing_after_first += 1
                if not self._in_timeout and k - self._last_cmd_cycle >= self.timeout_cycles:
                    self._in_timeout = True
                    self._target_front = self._target_rear = self.default_current_a
                    self._event(k, "command_timeout",
                                f"no valid ECU_DamperCmd for {self.scenario.plant.command_timeout_s:g} s: "
                                f"default current {self.default_current_a:g} A")
            if self._in_timeout:
                c.timeout_cycles += 1
        self._k = k + 1

    @property
    def next_frames(self) -> list[Frame]:
        """The frames :meth:`begin_cycle` will return for the next cycle, once :meth:`integrate`
        has run: they depend on the state at the next cycle's start only, never on the
        command still awaited, so a node may send them before :meth:`end_cycle`."""
        return self._next_frames

    @property
    def command_can_id(self) -> int:
        """Arbitration ID of ECU_DamperCmd."""
        return self._commands.cmd_id

    def answers_cycle(self, rx: Received) -> bool:
        """True if ``rx`` (from :attr:`receive`) is an ECU_DamperCmd of the right length echoing
        the current cycle: the lockstep node stops waiting on it, whatever its CRC says
        (:meth:`end_cycle_received` applies it only if its E2E check passes)."""
        return self._commands.answers(rx, self._k)

    def step(self, t_ns: int, received_frames: Sequence[Frame] = ()) -> list[Frame]:
        """One whole cycle for replay tests: finish the previous cycle, start and integrate this one.

        ``t_ns`` must be the next cycle's start (``cycle * cycle_ns``); ``received_frames`` are
        the frames that arrived during the previous cycle (ignored at t = 0).
        """
        expect = (self._k + 1) * self.cycle_ns if self._started else self._k * self.cycle_ns
        if t_ns != expect:
            raise ParameterError(f"t_ns must be the next cycle's start {expect}, got {t_ns!r}")
        if self._started:
            self.end_cycle(received_frames)
        self._started = True
        out = self.begin_cycle()
        self.integrate()
        return out

    # -- frames out ------------------------------------------------------------------------
    def _build_frames(self, k: int, s) -> list[Frame]:
        if not self.emit_frames:
            return []
        inputs = self._inputs
        rel = k - inputs.start
        speed = inputs.v_mps[rel] if k % SPEED_EVERY_CYCLES == 0 else None
        truth = None
        if k % TRUTH_EVERY_CYCLES == 0:
            x = inputs.x_m[rel]
            seg = self._road.segment_index(x)
            truth = (self._road.levels[seg], self._road.log_gd[seg], x)
        counters = self.counters if truth is not None else None
        if self._fast_frames is None:
            frames = self._frames.cycle(k, self._sensors.raw(s, inputs.xi[rel]), speed, truth, counters)
        else:  # the same bytes, compiled (plant.app.sensor_frames)
            frames = self._frames.slow_frames(speed, truth, counters)
            frames += self._fast_frames.frames(k, s, inputs.xi_array, inputs.xi, rel)
        return frames if self.frame_faults is None else self.frame_faults.apply(k, frames)

    def _event(self, k: int, kind: str, detail: str) -> None:
        self.events.append({"t_s": round(k * self.cycle_ns * 1e-9, 6), "event": kind, "detail": detail})

    # -- records ---------------------------------------------------------------------------
    def _record(self, k: int, s) -> None:
        inputs = self._inputs
        rel = k - inputs.start
        x = inputs.x_m[rel]
        self._records.record(k, self._road.segment_index(x), x, inputs.v_mps[rel], s, self._i_front,
                             self._i_rear, self._target_front, self._target_rear)
        self.model_range.record(s)

    def comfort(self) -> dict[str, float]:
        """Jacc = rms(th'') + rms(y3''), Jhand = rms(d1) + rms(d2) over the cycles run (docs/model.md)."""
        return self._records.comfort(self._k)

    def comfort_by_segment(self) -> list[dict[str, float]]:
        """Jacc and Jhand per road segment (cycles with the front axle on the segment)."""
        return self._records.comfort_by_segment()

    def window_truth(self, x_end_m: float, window_m: float) -> int | None:
        """True level of the road window ``[x_end - window, x_end]``; None if it spans two levels."""
        return self._road.window_truth(x_end_m, window_m)

    def level_at(self, x_m: float) -> int:
        """True level of the road at ``x_m`` (the segment under the front axle)."""
        return self._road.level_at(x_m)

    def trace(self) -> dict:
        """Per-cycle records of the cycles run (float32): t, x, v, y3'', th'', d1, d2, currents,
        and the true velocity states y3', th', y1', y2' (:attr:`CycleRecords.FIELDS`)."""
        return self._records.arrays(self._k, self.cycle_ns)

    def stream_trace(self, path) -> None:
        """Write the trace to ``path`` (.npz) a chunk of cycles at a time as the run goes, so
        that only one chunk is in memory (:mod:`plant.app.trace_file`); :meth:`close_trace`
        finishes the file. :meth:`trace` is then refused."""
        self._records.stream_to(path, self.cycle_ns)

    def close_trace(self):
        """The streamed trace's ``.npz`` of the cycles run, written; its path."""
        return self._records.close(self._k)

    def results(self) -> dict:
        """Counters, events and comfort figures (JSON-serialisable)."""
        c = self.counters
        names = {fid: n for n, fid in FRAME_IDS.items()}
        return {
            "cycles": self._k,
            "sim_time_s": self._k * self.cycle_ns * 1e-9,
            "frames_sent": {names.get(i, hex(i)): n for i, n in sorted(c.sent.items())},
            "frames_received": {names.get(i, hex(i)): n for i, n in sorted(c.received.items())},
            "deadline_misses": c.deadline_misses,
            "missing_commands_after_first": c.missing_after_first,
            "commands_applied": c.commands_applied,
            "stale_commands": c.stale_commands,
            "late_commands": c.late_commands,
            "out_of_range_commands": c.out_of_range_commands,
            "own_id_frames": c.own_id_frames,
            "second_sender_commands": c.second_sender_commands,
            "ecu_failsafe_cycles": c.ecu_failsafe_cycles,
            "command_timeout_cycles": c.timeout_cycles,
            "lift_off_cycles": self.model_range.lift_off_cycles,
            # time on the stops, largest deflections, lift-off share (docs/model.md)
            "model_range": self.model_range.results(self.cycle_ns * 1e-9),
            "faults": {"e2e": dict(sorted(c.e2e.items())), "unknown_ids": c.unknown_ids,
                       "error_frames": c.error_frames,
                       "security": {"own_id_frames": c.own_id_frames,
                                    "second_sender_commands": c.second_sender_commands,
                                    "out_of_range_commands": c.out_of_range_commands,
                                    "secoc_mac_failures": c.secoc_mac_failures,
                                    "secoc_not_fresh": c.secoc_not_fresh,
                                    "secoc_unauthenticated": c.secoc_unauthenticated}},
            "events": list(self.events),
            "comfort": self.comfort(),
            "comfort_by_segment": self.comfort_by_segment(),
            # ECU_Status as received: [t_s, RoadLevel, SensorUsed, ClassifierError, LogGdEstimate, FaultBits]
            "ecu_status": [list(s) for s in self.status_log],
        }
