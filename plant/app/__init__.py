"""The plant as a pure frames-in / frames-out application (docs/design.md, the app layer).

:class:`PlantApp` runs one scenario in 2 ms control cycles. Cycle ``k`` (simulated time
``t_k = k * cycle_ns``) is split in three so that the node can overlap the bus round trip
with the integration:

1. :meth:`PlantApp.begin_cycle` returns the frames to send at ``t_k``: PLANT_VehicleSpeed
   (every 10th cycle), PLANT_Truth (every 50th), PLANT_AccelBody and, last,
   PLANT_AccelAxle with the cycle counter. AccelAxle closes the cycle's group, so a
   receiver that acts on it has everything of that cycle (one TCP stream keeps the order).
2. :meth:`PlantApp.integrate` advances the half-car over ``[t_k, t_k+1]`` (two RK4 steps of
   1 ms) with the command accepted in the previous cycle, through the first-order valve lag
   (:mod:`plant.app.valve`), and builds the sensor frames of cycle ``k+1`` at once: they
   depend on the state at ``t_k+1`` and on the valve current there, neither of which the
   command of cycle ``k`` can change (it applies from ``t_k+1`` on). The node therefore
   sends them the moment the command arrives.
3. :meth:`PlantApp.end_cycle` takes what was received during the cycle: the ECU_DamperCmd
   echoing cycle ``k`` (E2E-checked) becomes the valve target from ``t_k+1`` on - one cycle
   of transport delay, as on a real bus. No valid command: the last target is held (a
   deadline miss); after ``command_timeout_s`` without one the target goes to the plant's
   own ``default_current_a`` (docs/design.md, "Failsafe") until commands return.

:meth:`PlantApp.step` chains the three for replay tests (``step(t_k, frames of cycle k-1)``).
Nothing here reads a clock or touches a bus; time is the cycle count.

One module per concept:

- :mod:`plant.app.rates` - the cycle, the integrator step and the frame rates;
- :mod:`plant.app.inputs` - road heights, position, speed and sensor noise, in chunks;
- :mod:`plant.app.sensor_channels` - the accelerometers' raw counts of a cycle;
- :mod:`plant.app.integration` - a cycle of the car (RK4 substeps with the valve lag, the
  sample at its end), pure or compiled (:mod:`plant.kernels`, the ``kernels`` option);
- :mod:`plant.app.frames_out` - encoding and E2E protection of the plant's frames;
- :mod:`plant.app.sensor_frames` - the compiled form of a cycle's two sensor frames;
- :mod:`plant.app.commands` - the receive front end and which commands apply;
- :mod:`plant.app.valve` - the valve's current lag;
- :mod:`plant.app.road_truth` - the true level under the front axle;
- :mod:`plant.app.records` - counters, trace and comfort sums;
- :mod:`plant.app.cycle` - :class:`PlantApp`, the cycle that ties them together.
"""

from plant.app.commands import REALTIME_MAX_ECHO_AGE
from plant.app.cycle import PlantApp
from plant.app.rates import CHUNK_CYCLES, CYCLE_NS, SPEED_EVERY_CYCLES, STEP_NS, TRUTH_EVERY_CYCLES

__all__ = ["PlantApp", "CYCLE_NS", "STEP_NS", "SPEED_EVERY_CYCLES", "TRUTH_EVERY_CYCLES", "CHUNK_CYCLES",
           "REALTIME_MAX_ECHO_AGE"]
