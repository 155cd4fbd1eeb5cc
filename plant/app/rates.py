"""The plant app's clock: the control cycle, the integrator step and the frame rates."""

from __future__ import annotations

#: default control cycle [ns] (docs/design.md, "Time and modes")
CYCLE_NS = 2_000_000
#: integrator step [ns]: 1 kHz RK4 (docs/model.md)
STEP_NS = 1_000_000
#: PLANT_VehicleSpeed every 20 ms, PLANT_Truth every 100 ms (in 2 ms cycles)
SPEED_EVERY_CYCLES = 10
TRUTH_EVERY_CYCLES = 50
#: road inputs and sensor noise are prepared this many cycles at a time (bounded memory)
CHUNK_CYCLES = 5000
