"""The accelerometers as the plant app samples them: one raw CAN integer per channel and cycle.

The same measurement model as :func:`plant.sensors.measure` (bias, white noise, rounding
half away from zero to the LSB, symmetric saturation: the project's quantiser
:func:`dbc.signals.quantise`), on plain floats for the 2 ms loop, the noise drawn ahead in
chunks (:class:`plant.app.inputs.CycleInputs`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbc.signals import quantise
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
            top = int(round(cfg.effective_saturation_mps2 / cfg.lsb_mps2))
            channels.append((cfg.bias_mps2, cfg.sigma_mps2, cfg.lsb_mps2, -top, top))
        #: (bias, sigma, lsb, min count, max count) in SensorName order, the order of the noise draws
        self.channels: tuple[tuple[float, float, float, int, int], ...] = tuple(channels)
        self._channels = self.channels

    def raw(self, s, xi: list[float]) -> list[int]:
        """Raw counts of one cycle, in :data:`SENSOR_ORDER`.

        Parameters
        ----------
        s : HalfCarSample
            The true state at the cycle start (accelerations of the five sensing points).
        xi : list of float
            One standard normal per channel.
        """
        return [quantise(a + bias + sigma * n, lsb, lo, hi)
                for (bias, sigma, lsb, lo, hi), a, n in zip(self._channels,
                                                            (s.acc_y1_mps2, s.acc_y2_mps2, s.acc_body_front_mps2,
                                                             s.acc_body_rear_mps2, s.acc_y3_mps2), xi)]
