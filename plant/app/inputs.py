"""What drives each cycle from outside the car: road heights, position, speed, sensor noise.

Prepared :data:`plant.app.rates.CHUNK_CYCLES` cycles at a time, so memory stays bounded on
long scenarios and the per-cycle work is list indexing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from plant.road import RoadSegment, generate_road_profile
from plant.speed_profile import PiecewiseLinearSpeed


class CycleInputs:
    """Road inputs at every integrator step and position, speed and noise per cycle, in chunks.

    Parameters
    ----------
    segments : sequence of RoadSegment
    speed : PiecewiseLinearSpeed
        Speed over time.
    seed : int
        Scenario seed: the road uses ``PCG64(seed)`` itself, the noise an independent stream.
    wheelbase_m : float
        The rear axle meets the road this far behind the front [m].
    n_cycles, steps_per_cycle : int
        Length of the scenario; integrator steps per control cycle.
    dt_s : float
        Integrator step [s].
    n_channels : int
        Sensor channels: one standard normal per channel and cycle.
    chunk_cycles : int
        Cycles per chunk.

    Attributes
    ----------
    start : int
        First cycle of the loaded chunk (-1 before the first load).
    q_front_m, q_rear_m : list of float
        Road height under the front / rear axle at every integrator step of the chunk
        (one more than the steps, so a cycle's last step has its end point) [m].
    q_front_m_array, q_rear_m_array : numpy.ndarray
        The same as float64 arrays (the compiled integrator's input).
    x_m, v_mps : list of float
        Front axle position and speed at each cycle start [m, m/s].
    xi : list of list of float
        The noise draws per cycle, one per channel.
    xi_array : numpy.ndarray
        The same as a float64 array ``(cycles, channels)`` (the compiled sensor frames' input).
    profile : RoadProfile
        The road of this run (after :meth:`reset`).
    """

    def __init__(self, segments: Sequence[RoadSegment], speed: PiecewiseLinearSpeed, *, seed: int,
                 wheelbase_m: float, n_cycles: int, steps_per_cycle: int, dt_s: float,
                 n_channels: int, chunk_cycles: int) -> None:
        self._segments = tuple(segments)
        self._speed = speed
        self._seed = seed
        self._wheelbase_m = wheelbase_m
        self._n_cycles = n_cycles
        self._spc = steps_per_cycle
        self._dt_s = dt_s
        self._n_channels = n_channels
        self.chunk_cycles = chunk_cycles
        self.start = -1

    def reset(self) -> None:
        """The same road and the same noise as the first time; chunk 0 loaded."""
        self.profile = generate_road_profile(self._segments, self._seed)
        # an independent stream for sensor noise (the road uses PCG64(seed) itself)
        self._rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self._seed, 0x5E4])))
        self.start = -1
        self.load(0)

    def load(self, k0: int) -> None:
        """Road inputs at every step and sensor noise for cycles k0 .. k0+chunk_cycles."""
        n_cyc = min(self.chunk_cycles, self._n_cycles - k0) if self._n_cycles > k0 else 0
        spc = self._spc
        n_steps = n_cyc * spc + 1
        t = (k0 * spc + np.arange(n_steps)) * self._dt_s
        x = np.asarray(self._speed.positions_m(t), dtype=float)
        x = np.minimum(x, self.profile.x_end_m)
        self.q_front_m_array = np.ascontiguousarray(self.profile.q_at(x), dtype=np.float64)
        self.q_rear_m_array = np.ascontiguousarray(self.profile.q_at(x - self._wheelbase_m), dtype=np.float64)
        self.q_front_m = self.q_front_m_array.tolist()
        self.q_rear_m = self.q_rear_m_array.tolist()
        self.x_m = x[::spc].tolist()
        self.v_mps = np.asarray(self._speed.speed_mps(t[::spc]), dtype=float).tolist()
        # One normal per channel and cycle, drawn cycle by cycle in SensorName order (the
        # same stream as plant.sensors.measure_all called once per cycle); chunking does
        # not change the stream.
        self.xi_array = self._rng.standard_normal((n_cyc, self._n_channels))
        self.xi = self.xi_array.tolist()
        self.start = k0
