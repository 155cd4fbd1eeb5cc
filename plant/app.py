"""The plant as a pure frames-in / frames-out application (DESIGN.md layer 2).

:class:`PlantApp` runs one scenario in 2 ms control cycles. Cycle ``k`` (simulated time
``t_k = k * cycle_ns``) is split in three so that the node can overlap the bus round trip
with the integration:

1. :meth:`begin_cycle` returns the frames to send at ``t_k``: PLANT_VehicleSpeed (every
   10th cycle), PLANT_Truth (every 50th), PLANT_AccelBody and, last, PLANT_AccelAxle with
   the cycle counter. AccelAxle closes the cycle's group, so a receiver that acts on it has
   everything of that cycle (one TCP stream keeps the order).
2. :meth:`integrate` advances the half-car over ``[t_k, t_k+1]`` (two RK4 steps of 1 ms) with
   the command accepted in the previous cycle, through the first-order valve lag, and builds
   the sensor frames of cycle ``k+1`` at once: they depend on the state at ``t_k+1`` and on the
   valve current there, neither of which the command of cycle ``k`` can change (it applies
   from ``t_k+1`` on). The node therefore sends them the moment the command arrives.
3. :meth:`end_cycle` takes what was received during the cycle: the ECU_DamperCmd echoing
   cycle ``k`` (E2E-checked) becomes the valve target from ``t_k+1`` on - one cycle of
   transport delay, as on a real bus. No valid command: the last target is held (a deadline
   miss); after ``command_timeout_s`` without one the target goes to the plant's own
   ``default_current_a`` (DESIGN.md "Failsafe") until commands return.

:meth:`step` chains the three for replay tests (``step(t_k, frames of cycle k-1)``).

Valve lag: the current ``i`` follows the target ``c`` as ``tau*i' = c - i``. Over a 1 ms step
the half-car is fed the exact mean of that response, ``c + (i0 - c)*(tau/dt)*(1 - e^(-dt/tau))``
(the true average force input of a zero-order-hold target), and ``i`` moves to
``c + (i0 - c)*e^(-dt/tau)``. ``tau = 0`` is an ideal valve.

Nothing here reads a clock or touches a bus; time is the cycle count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

from dbc import (CMD_STATUS_FAILSAFE, FRAME_IDS, MSG_ACCEL_AXLE, MSG_ACCEL_BODY, MSG_DAMPER_CMD,
                 MSG_ECU_STATUS, MSG_FAULT_COUNTERS, MSG_TRUTH, MSG_VEHICLE_SPEED, ROAD_LEVEL_UNKNOWN)
from dbc.codec import RawCodec
from dbc.e2e import E2EStatus
from dbc.frame import Frame
from dbc.intake import FrameIntake, Received, RxKind
from plant.errors import ParameterError
from plant.params import VehicleParams
from plant.road import RoadSegment, generate_road_profile, level_of_gd
from plant.scenario import Scenario
from plant.sensors import AXLE_LSB_MPS2, BODY_LSB_MPS2, SensorName, axle_config, body_config
from plant.simulate import HalfCarPlant
from plant.speed_profile import PiecewiseLinearSpeed

#: default control cycle [ns] (DESIGN.md "Rates")
CYCLE_NS = 2_000_000
#: integrator step [ns]: 1 kHz RK4 (PHYSICS.md section 1)
STEP_NS = 1_000_000
#: PLANT_VehicleSpeed every 20 ms, PLANT_Truth every 100 ms (in 2 ms cycles)
SPEED_EVERY_CYCLES = 10
TRUTH_EVERY_CYCLES = 50
#: road inputs and sensor noise are prepared this many cycles at a time (bounded memory)
CHUNK_CYCLES = 5000
#: LSB of the speed signal [m/s] and of log10 Gd [decades] and distance [m] on the bus
SPEED_LSB_MPS = 2.0**-8
LOG_GD_LSB = 2.0**-10
DISTANCE_LSB_M = 2.0**-4
_INT16_MAX = 2**15 - 1
#: a realtime command older than this many cycles is not applied (it is stale, not late)
REALTIME_MAX_ECHO_AGE = 50

_SENSOR_ORDER = tuple(SensorName)  # noise is drawn per cycle in this order


def _round_half_away(x: float) -> int:
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


@dataclass(frozen=True)
class _ChannelModel:
    bias_mps2: float
    sigma_mps2: float
    inv_lsb: float
    max_count: int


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
        arrives, whatever cycle it echoes (up to :data:`REALTIME_MAX_ECHO_AGE` cycles old).
    cycle_ns : int
        Control cycle [ns], a whole number of 1 ms integrator steps.
    fixed_current_a : float, optional
        Ignore commands and hold this current (the passive reference run); no timeouts.
    emit_frames : bool
        False skips frame encoding (a fast reference run without a bus).
    db : cantools Database, optional
        The CAN matrix (default :func:`dbc.load_database`).
    """

    def __init__(self, scenario: Scenario, params: VehicleParams, *, mode: str | None = None,
                 cycle_ns: int = CYCLE_NS, fixed_current_a: float | None = None,
                 emit_frames: bool = True, db=None) -> None:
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
        tau = settings.valve_tau_s
        if tau > 0.0:
            self._lag_keep = math.exp(-self.dt_s / tau)
            self._lag_mean_keep = tau / self.dt_s * (1.0 - self._lag_keep)
        else:
            self._lag_keep = 0.0
            self._lag_mean_keep = 0.0

        self._codec = RawCodec(db)
        self._enc = {name: self._codec[name] for name in FRAME_IDS}
        self._e2e = _E2E(self._codec)
        self._cmd_codec = self._codec[MSG_DAMPER_CMD]
        self._cmd_id = self._cmd_codec.frame_id
        #: The receive front end: a frame -> :class:`dbc.intake.Received` (kind, E2E length
        #: and CRC check, named fields), stateless. The node calls it once per frame, asks
        #: :meth:`answers_cycle` and hands the records to :meth:`end_cycle_received`.
        self.receive: Callable[[Frame], Received] = FrameIntake(self._codec, (MSG_DAMPER_CMD, MSG_ECU_STATUS))
        self._segments = tuple(
            RoadSegment(length_m=s.length_m, level=s.level, gd_n0_m3=s.gd_n0_m3) for s in scenario.road)
        self._seg_starts = np.concatenate(([0.0], np.cumsum([s.length_m for s in self._segments])[:-1]))
        self._seg_level = [s.true_level for s in self._segments]
        self._seg_starts_list = self._seg_starts.tolist()
        self._seg_i = 0
        self._seg_log_gd = [math.log10(s.effective_gd_n0_m3) for s in self._segments]
        self._speed = PiecewiseLinearSpeed(points=scenario.speed_points)
        self._channels = self._channel_models()
        # (bias, sigma, 1/lsb, max count) in SensorName order, the order of the noise draws
        self._channel_list = [(m.bias_mps2, m.sigma_mps2, m.inv_lsb, m.max_count)
                              for m in (self._channels[n] for n in _SENSOR_ORDER)]
        self._plant = HalfCarPlant(params, dt_s=self.dt_s)
        self.reset()

    # -- set-up ------------------------------------------------------------------------
    def _clip_current(self, i_a: float) -> float:
        d = self.params.damper
        return min(max(i_a, d.i_min_a), d.i_max_a)

    def _channel_models(self) -> dict[SensorName, _ChannelModel]:
        out = {}
        for name in SensorName:
            noise = self.scenario.sensors.channel(name.value)
            cfg = (axle_config if name in (SensorName.FRONT_AXLE, SensorName.REAR_AXLE) else body_config)(
                noise.sigma_mps2, noise.bias_mps2)
            out[name] = _ChannelModel(cfg.bias_mps2, cfg.sigma_mps2, 1.0 / cfg.lsb_mps2,
                                      int(round(cfg.effective_saturation_mps2 / cfg.lsb_mps2)))
        return out

    def reset(self) -> None:
        """Back to t = 0: same road, same noise, same frames as the first time."""
        sc = self.scenario
        self._profile = generate_road_profile(self._segments, sc.seed)
        # an independent stream for sensor noise (the road uses PCG64(seed) itself)
        self._rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([sc.seed, 0x5E4])))
        self._chunk_start = -1
        self._k = 0
        self._i_front = self._i_rear = self.default_current_a  # valve current state [A]
        self._held_front = self._held_rear = self.default_current_a  # current of the last step [A]
        self._target_front = self._target_rear = (
            self.fixed_current_a if self.fixed_current_a is not None else self.default_current_a)
        self._last_cmd_cycle = -1
        self._in_timeout = False
        self._started = False  # step() has begun cycle 0
        self._seg_i = 0
        self._e2e.reset()
        self.counters = _Counters()
        self.events: list[dict] = []
        self.status_log: list[tuple[float, int, int, float, float, int]] = []
        self._records = _Records(self.n_cycles)
        self._acc_sums = np.zeros(4)  # y3'', th'', d1, d2 squared sums over cycles
        self._seg_sums = np.zeros((len(self._segments), 5))  # per segment: n, y3'', th'', d1, d2
        self._load_chunk(0)
        q1, q2 = self._q1[0], self._q2[0]
        # at rest the damper carries no force, so the reset's current does not matter here
        self._plant.reset(q1, q2)
        self._sample = self._plant.sample()
        self._next_frames = self._build_frames(0, self._sample)

    def _load_chunk(self, k0: int) -> None:
        """Road inputs at every 1 ms step and sensor noise for cycles k0 .. k0+CHUNK_CYCLES."""
        n_cyc = min(CHUNK_CYCLES, self.n_cycles - k0) if self.n_cycles > k0 else 0
        spc = self.steps_per_cycle
        n_steps = n_cyc * spc + 1
        t = (k0 * spc + np.arange(n_steps)) * self.dt_s
        x = np.asarray(self._speed.positions_m(t), dtype=float)
        x = np.minimum(x, self._profile.x_end_m)
        wb = self.params.wheelbase_m
        self._q1 = self._profile.q_at(x).tolist()
        self._q2 = self._profile.q_at(x - wb).tolist()
        self._x = x[::spc].tolist()
        self._v = np.asarray(self._speed.speed_mps(t[::spc]), dtype=float).tolist()
        # One normal per channel and cycle, drawn cycle by cycle in SensorName order (the
        # same stream as plant.sensors.measure_all called once per cycle); chunking does
        # not change the stream.
        self._xi = self._rng.standard_normal((n_cyc, len(_SENSOR_ORDER))).tolist()
        self._chunk_start = k0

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

    # -- the cycle -----------------------------------------------------------------------
    def begin_cycle(self) -> list[Frame]:
        """Frames to send at the start of the current cycle (empty once :attr:`done`)."""
        if self.done:
            return []
        frames = self._next_frames
        for f in frames:
            self.counters.sent[f.can_id] = self.counters.sent.get(f.can_id, 0) + 1
        return frames

    def integrate(self) -> None:
        """Advance the current cycle (1 ms RK4 steps) with the held target; prepare the next frames."""
        if self.done:
            return
        k = self._k
        s = self._sample
        self._record(k, s)
        rel = k - self._chunk_start
        spc = self.steps_per_cycle
        q1, q2 = self._q1, self._q2
        j = rel * spc
        keep, mkeep = self._lag_keep, self._lag_mean_keep
        cf, cr = self._target_front, self._target_rear
        i_f, i_r = self._i_front, self._i_rear
        plant = self._plant
        for n in range(spc):
            hf = cf + (i_f - cf) * mkeep
            hr = cr + (i_r - cr) * mkeep
            plant.advance(hf, hr, q1[j + n], q1[j + n + 1], q2[j + n], q2[j + n + 1])
            i_f = cf + (i_f - cf) * keep
            i_r = cr + (i_r - cr) * keep
        self._i_front, self._i_rear = i_f, i_r
        self._held_front, self._held_rear = hf, hr
        self._sample = plant.sample()
        nk = k + 1
        if nk < self.n_cycles:
            if nk - self._chunk_start >= CHUNK_CYCLES:
                self._load_chunk(nk)
            self._next_frames = self._build_frames(nk, self._sample)
        else:
            self._next_frames = []

    def end_cycle(self, frames: Iterable[Frame] = ()) -> None:
        """Take the frames received during the current cycle and move to the next one."""
        receive = self.receive
        self.end_cycle_received([receive(f) for f in frames])

    def end_cycle_received(self, received: Iterable[Received] = ()) -> None:
        """:meth:`end_cycle` for frames already through :attr:`receive` (the node's call)."""
        if self.done:
            return
        k = self._k
        cmd = None
        for rx in received:
            got = self._receive(k, rx)
            if got is not None:
                cmd = got  # the last valid command of the cycle wins
        c = self.counters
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
        return self._cmd_id

    def answers_cycle(self, rx: Received) -> bool:
        """True if ``rx`` (from :attr:`receive`) is an ECU_DamperCmd of the right length echoing
        the current cycle: the lockstep node stops waiting on it, whatever its CRC says
        (:meth:`end_cycle_received` applies it only if its E2E check passes)."""
        fields = rx.fields
        return fields is not None and rx.can_id == self._cmd_id and fields.CycleEcho == (self._k & 0xFFFF)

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
        rel = k - self._chunk_start
        xi = self._xi[rel]
        raw = []
        floor = math.floor
        for (bias, sigma, inv_lsb, top), a, n in zip(self._channel_list,
                                                     (s.acc_y1_mps2, s.acc_y2_mps2, s.acc_body_front_mps2,
                                                      s.acc_body_rear_mps2, s.acc_y3_mps2), xi):
            # round half away from zero to the LSB, saturate symmetrically (plant.sensors.measure)
            y = (a + bias + sigma * n) * inv_lsb
            c = int(floor(y + 0.5)) if y >= 0.0 else -int(floor(0.5 - y))
            raw.append(top if c > top else (-top if c < -top else c))
        frames = []
        e2e = self._e2e
        if k % SPEED_EVERY_CYCLES == 0:
            v = self._v[rel]
            frames.append(e2e.frame(MSG_VEHICLE_SPEED, self._enc[MSG_VEHICLE_SPEED].encode_raw(
                (0, 0, _round_half_away(v / SPEED_LSB_MPS)))))
        if k % TRUTH_EVERY_CYCLES == 0:
            x = self._x[rel]
            seg = self._segment_index(x)
            frames.append(e2e.frame(MSG_TRUTH, self._enc[MSG_TRUTH].encode_raw(
                (0, 0, self._seg_level[seg], _round_half_away(self._seg_log_gd[seg] / LOG_GD_LSB),
                 _round_half_away(max(x, 0.0) / DISTANCE_LSB_M)))))
        frames.append(e2e.frame(MSG_ACCEL_BODY, self._enc[MSG_ACCEL_BODY].encode_raw(
            (0, 0, raw[2], raw[3], raw[4]))))
        frames.append(e2e.frame(MSG_ACCEL_AXLE, self._enc[MSG_ACCEL_AXLE].encode_raw(
            (0, 0, k & 0xFFFF, raw[0], raw[1]))))
        return frames

    # -- frames in -------------------------------------------------------------------------
    def _receive(self, k: int, rx: Received) -> tuple[float, float] | None:
        c = self.counters
        kind = rx.kind
        if kind is RxKind.ERROR_FRAME:
            c.error_frames += 1
            return None
        if kind is RxKind.UNKNOWN_ID:
            c.unknown_ids += 1
            return None
        if kind is not RxKind.CONSUMED and kind is not RxKind.IGNORED:
            return None  # not a bus frame at all (a caller's bug): nothing to count it as
        c.received[rx.can_id] = c.received.get(rx.can_id, 0) + 1
        if kind is RxKind.IGNORED:
            return None  # logger-only or our own IDs from another sender: counted, not used
        name = rx.codec.name
        values = rx.fields
        status = self._e2e.check(name, k * self.cycle_ns, rx.integrity,
                                 values.E2E_Counter if values is not None else 0)
        c.e2e[status] = c.e2e.get(status, 0) + 1
        if status not in _E2E.ACCEPT:
            return None
        if name == MSG_ECU_STATUS:
            self.status_log.append((round(k * self.cycle_ns * 1e-9, 6), values.RoadLevel, values.SensorUsed,
                                    values.ClassifierError * 2.0**-6, values.LogGdEstimate * LOG_GD_LSB,
                                    values.FaultBits))
            return None
        cmd_status, echo = values.CmdStatus, values.CycleEcho
        i_front_ma, i_rear_ma = values.I_Front_mA, values.I_Rear_mA
        if cmd_status & CMD_STATUS_FAILSAFE:
            c.ecu_failsafe_cycles += 1
        if self.mode == "lockstep":
            if echo != (k & 0xFFFF):
                c.stale_commands += 1
                return None
        else:
            age = (k - echo) & 0xFFFF
            if age > REALTIME_MAX_ECHO_AGE:
                c.stale_commands += 1
                return None
            if age > 0:
                c.late_commands += 1
        i_f, i_r = i_front_ma * 1e-3, i_rear_ma * 1e-3
        cf, cr = self._clip_current(i_f), self._clip_current(i_r)
        if cf != i_f or cr != i_r:
            c.out_of_range_commands += 1
        c.commands_applied += 1
        return cf, cr

    def _segment_index(self, x_m: float) -> int:
        """Segment under the front axle; the position only moves forward, so walk from the last."""
        i = self._seg_i
        starts = self._seg_starts_list
        if x_m < starts[i]:  # after reset() or a position behind (lead-in): search again
            i = 0
        n = len(starts)
        while i + 1 < n and x_m >= starts[i + 1]:
            i += 1
        self._seg_i = i
        return i

    def _event(self, k: int, kind: str, detail: str) -> None:
        self.events.append({"t_s": round(k * self.cycle_ns * 1e-9, 6), "event": kind, "detail": detail})

    # -- records ---------------------------------------------------------------------------
    def _record(self, k: int, s) -> None:
        rel = k - self._chunk_start
        x = self._x[rel]
        r = self._records
        r.put(k, x, self._v[rel], s.acc_y3_mps2, s.acc_th_radps2, s.d1_m, s.d2_m,
              self._i_front, self._i_rear, self._target_front, self._target_rear)
        a3, ath, d1, d2 = s.acc_y3_mps2, s.acc_th_radps2, s.d1_m, s.d2_m
        sums = self._acc_sums
        sums[0] += a3 * a3
        sums[1] += ath * ath
        sums[2] += d1 * d1
        sums[3] += d2 * d2
        row = self._seg_sums[self._segment_index(x)]
        row[0] += 1.0
        row[1] += a3 * a3
        row[2] += ath * ath
        row[3] += d1 * d1
        row[4] += d2 * d2
        if s.lift_off_front or s.lift_off_rear:
            self.counters.lift_off_cycles += 1

    def comfort(self) -> dict[str, float]:
        """Jacc = rms(th'') + rms(y3''), Jhand = rms(d1) + rms(d2) over the cycles run (PHYSICS.md 5)."""
        n = max(self._k, 1)
        rms = np.sqrt(self._acc_sums / n)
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
            r = np.sqrt(row[1:] / n)
            out.append({"segment": i, "cycles": int(n), "jacc": float(r[1] + r[0]),
                        "jhand": float(r[2] + r[3])})
        return out

    def window_truth(self, x_end_m: float, window_m: float) -> int | None:
        """True level of the road window ``[x_end - window, x_end]``; None if it spans two levels."""
        lo = max(x_end_m - window_m, 0.0)
        i0 = int(np.searchsorted(self._seg_starts, lo, side="right") - 1)
        i1 = int(np.searchsorted(self._seg_starts, x_end_m, side="left") - 1)
        i0, i1 = max(i0, 0), max(i1, 0)
        levels = set(self._seg_level[i0:i1 + 1])
        return levels.pop() if len(levels) == 1 else None

    def level_at(self, x_m: float) -> int:
        """True level of the road at ``x_m`` (the segment under the front axle)."""
        seg = int(np.searchsorted(self._seg_starts, x_m, side="right") - 1)
        return self._seg_level[min(max(seg, 0), len(self._segments) - 1)]

    def trace(self) -> dict[str, np.ndarray]:
        """Per-cycle records of the cycles run (float32): t, x, v, y3'', th'', d1, d2, currents."""
        return self._records.arrays(self._k, self.cycle_ns)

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
            "ecu_failsafe_cycles": c.ecu_failsafe_cycles,
            "command_timeout_cycles": c.timeout_cycles,
            "lift_off_cycles": c.lift_off_cycles,
            "faults": {"e2e": dict(sorted(c.e2e.items())), "unknown_ids": c.unknown_ids,
                       "error_frames": c.error_frames},
            "events": list(self.events),
            "comfort": self.comfort(),
            "comfort_by_segment": self.comfort_by_segment(),
            # ECU_Status as received: [t_s, RoadLevel, SensorUsed, ClassifierError, LogGdEstimate, FaultBits]
            "ecu_status": [list(s) for s in self.status_log],
        }


class _Counters:
    def __init__(self) -> None:
        self.sent: dict[int, int] = {}
        self.received: dict[int, int] = {}
        self.e2e: dict[str, int] = {}
        self.deadline_misses = 0
        self.missing_after_first = 0
        self.commands_applied = 0
        self.stale_commands = 0
        self.late_commands = 0
        self.out_of_range_commands = 0
        self.ecu_failsafe_cycles = 0
        self.timeout_cycles = 0
        self.lift_off_cycles = 0
        self.unknown_ids = 0
        self.error_frames = 0


class _Records:
    FIELDS = ("x_m", "v_mps", "acc_y3_mps2", "acc_th_radps2", "d1_m", "d2_m",
              "i_front_a", "i_rear_a", "target_front_a", "target_rear_a")

    def __init__(self, n: int) -> None:
        self._a = np.zeros((len(self.FIELDS), max(n, 1)), dtype=np.float32)
        # Python-level writes into one numpy row are the cheapest per-cycle store
        self._rows = [self._a[i] for i in range(len(self.FIELDS))]

    def put(self, k: int, *values: float) -> None:
        for row, v in zip(self._rows, values):
            row[k] = v

    def arrays(self, n: int, cycle_ns: int) -> dict[str, np.ndarray]:
        out = {"t_s": (np.arange(n) * (cycle_ns * 1e-9)).astype(np.float64)}
        for name, row in zip(self.FIELDS, self._rows):
            out[name] = row[:n].copy()
        return out


class _E2E:
    """E2E protection of the plant's frames and checks of the frames it acts on.

    A received frame is used when its own check is fresh and intact (profile 11 status OK
    or OKSOMELOST), whatever the state machine's state: the plant's valve driver has its
    own timeout and the first command must apply at once (one cycle of transport delay).
    The state machine still runs and its statuses are counted.
    """

    ACCEPT = frozenset({"ok", "oksomelost"})

    def __init__(self, codec: RawCodec) -> None:
        from dbc import e2e

        self._mod = e2e
        self._db = codec.db
        self._ids = dict(e2e.DATA_IDS)
        self.reset()

    def reset(self) -> None:
        e2e = self._mod
        self._counter = {name: 0 for name in self._ids}
        self._rx = {name: e2e.receiver_for(name, db=self._db) for name in (MSG_DAMPER_CMD, MSG_ECU_STATUS)}

    def frame(self, name: str, payload: bytes) -> Frame:
        c = self._counter[name]
        self._counter[name] = self._mod.next_counter(c)
        return Frame(self._ids[name], self._mod.protected(self._ids[name], payload, c))

    def check(self, name: str, t_ns: int, integrity: E2EStatus, counter: int) -> str:
        """The profile 11 status name (``"ok"``, ``"wrongcrc"`` ...) of a received payload whose
        length and CRC the front end checked (``integrity``, ``counter``: its E2E_Counter)."""
        return self._rx[name].check_verified(t_ns, integrity, counter).status.name.lower()
