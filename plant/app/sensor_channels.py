"""The accelerometers as the plant app samples them: one raw CAN integer per channel and cycle.

The same measurement model as :func:`plant.sensors.measure` (bias, white noise, rounding
half away from zero to the LSB, symmetric saturation), unrolled for the 2 ms loop: one call
per cycle on plain floats, the noise drawn ahead in chunks (:class:`plant.app.inputs.CycleInputs`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from plant.sensors import AXLE_SENSORS, SensorName, axle_config, body_config

#: noise is drawn per cycle in this order (the order of :class:`plant.sensors.SensorName`)
SENSOR_ORDER = tuple(SensorName)

if TYPE_CHECKING:
    from plant.scenario import SensorNoiseSpec


class SensorChannels:
    """The five channels' measurement models, from the scenario's noise settings.

    Parameters
    ----------
    noise : SensorNoiseSpec
        The scenario's per-channel bias and sigma.
    """

    def __init__(self, noise: "SensorNoiseSpec") -> None:
        channels = []
        for name in SENSOR_ORDER:
            n = noise.channel(name.value)
            cfg = (axle_config if name in AXLE_SENSORS else body_config)(n.sigma_mps2, n.bias_mps2)
            channels.append((cfg.bias_mps2, cfg.sigma_mps2, 1.0 / cfg.lsb_mps2,
                             int(round(cfg.effective_saturation_mps2 / cfg.lsb_mps2))))
        # (bias, sigma, 1/lsb, max count) in SensorName order, the order of the noise draws
        self._channels = channels

    def raw(self, s, xi: list[float]) -> list[int]:
        """Raw counts of one cycle, in :data:`SENSOR_ORDER`.

        Parameters
        ----------
        s : HalfCarSample
            The true state at the cycle start (accelerations of the five sensing points).
        xi : list of float
            One standard normal per channel.
        """
        raw = []
        floor = math.floor
        for (bias, sigma, inv_lsb, top), a, n in zip(self._channels,
                                                     (s.acc_y1_mps2, s.acc_y2_mps2, s.acc_body_front_mps2,
                                                      s.acc_body_rear_mps2, s.acc_y3_mps2), xi):
            # round half away from zero to the LSB, saturate symmetrically (plant.sensors.measure)
            y = (a + bias + sigma * n) * inv_lsb
            c = int(floor(y + 0.5)) if y >= 0.0 else -int(floor(0.5 - y))
            raw.append(top if c > top else (-top if c < -top else c))
        return raw
