"""Accelerometers of the half-car: the five sensing points and a measurement model.

The sensing points (docs/model.md#sensors, y positive up, small pitch angles):

========== =========================== ==============================
name       acceleration                 CAN signal (LSB, int16)
========== =========================== ==============================
FRONT_AXLE ``y1''``                     AccAxleFront (2^-6 m/s^2)
REAR_AXLE  ``y2''``                     AccAxleRear (2^-6 m/s^2)
BODY_FRONT ``y3'' + L1*th''``           AccBodyFront (2^-10 m/s^2)
BODY_REAR  ``y3'' - L2*th''``           AccBodyRear (2^-10 m/s^2)
BODY_COM   ``y3''``                     AccBodyCoM (2^-10 m/s^2)
========== =========================== ==============================

The LSBs and ranges are the DBC's (:mod:`dbc.signals`), read from the matrix, never
restated here. The true accelerations come from the equations of motion (never from
differencing); a measurement adds a constant bias and white Gaussian noise, rounds to the
LSB of the CAN signal (half away from zero, the project's quantiser
:func:`dbc.signals.round_half_away_array`) and saturates symmetrically at the int16 range,
so that ``value / lsb`` is exactly the raw integer the ECU receives.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from numbers import Real

import numpy as np

from dbc import MSG_ACCEL_AXLE, MSG_ACCEL_BODY
from dbc.signals import SignalSpec, round_half_away_array, signal_spec
from plant.errors import ParameterError

#: The axle accelerations on CAN (AccAxleFront/Rear, q9_6 in the DBC). Q9.6 rather than
#: Q7.8: rough roads (ISO class F) drive the wheels beyond +-128 m/s^2.
AXLE_SIGNAL: SignalSpec = signal_spec(MSG_ACCEL_AXLE, "AccAxleFront")
#: The body accelerations on CAN (AccBodyFront/Rear/CoM, q5_10 in the DBC).
BODY_SIGNAL: SignalSpec = signal_spec(MSG_ACCEL_BODY, "AccBodyCoM")
#: Axle saturation: +-32767 LSB = +-511.984 m/s^2 (the "+-512" of the int16 signal, +-52 g);
#: symmetric so that -32768 never appears and a sign flip of any sample still fits.
AXLE_SATURATION_MPS2 = AXLE_SIGNAL.raw_symmetric_max * AXLE_SIGNAL.lsb
#: Body saturation: +-32767 LSB = +-31.999 m/s^2 (the "+-32" of the int16 signal).
BODY_SATURATION_MPS2 = BODY_SIGNAL.raw_symmetric_max * BODY_SIGNAL.lsb


class SensorName(enum.Enum):
    """The five accelerometer positions, in a fixed order (also the order of noise draws)."""

    FRONT_AXLE = "front_axle"
    REAR_AXLE = "rear_axle"
    BODY_FRONT = "body_front"
    BODY_REAR = "body_rear"
    BODY_COM = "body_com"


#: CAN message and signal of each sensor (dbc/suspension.dbc), for the plant's encoder.
CAN_SIGNALS: dict[SensorName, tuple[str, str]] = {
    SensorName.FRONT_AXLE: ("PLANT_AccelAxle", "AccAxleFront"),
    SensorName.REAR_AXLE: ("PLANT_AccelAxle", "AccAxleRear"),
    SensorName.BODY_FRONT: ("PLANT_AccelBody", "AccBodyFront"),
    SensorName.BODY_REAR: ("PLANT_AccelBody", "AccBodyRear"),
    SensorName.BODY_COM: ("PLANT_AccelBody", "AccBodyCoM"),
}

#: Axle sensors (unsprung masses).
AXLE_SENSORS = (SensorName.FRONT_AXLE, SensorName.REAR_AXLE)


def _finite(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(float(value)):
        raise ParameterError(f"{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """Measurement model of one accelerometer channel.

    Parameters
    ----------
    sigma_mps2 : float
        Standard deviation of white Gaussian noise, m/s^2, >= 0.
    bias_mps2 : float
        Constant offset added to the true value, m/s^2.
    lsb_mps2 : float or None
        Quantisation step, m/s^2, > 0; None leaves the value continuous.
    saturation_mps2 : float or None
        Symmetric clipping limit, m/s^2, > 0; None does not clip. With an LSB, the limit
        used is the largest multiple of the LSB not above it.
    """

    sigma_mps2: float = 0.0
    bias_mps2: float = 0.0
    lsb_mps2: float | None = None
    saturation_mps2: float | None = None

    def __post_init__(self) -> None:
        sigma = _finite(self.sigma_mps2, "sigma_mps2")
        if sigma < 0.0:
            raise ParameterError(f"sigma_mps2 must be finite and >= 0, got {self.sigma_mps2!r}")
        object.__setattr__(self, "sigma_mps2", sigma)
        object.__setattr__(self, "bias_mps2", _finite(self.bias_mps2, "bias_mps2"))
        for name in ("lsb_mps2", "saturation_mps2"):
            value = getattr(self, name)
            if value is None:
                continue
            v = _finite(value, name)
            if v <= 0.0:
                raise ParameterError(f"{name} must be finite and > 0 (or None), got {value!r}")
            object.__setattr__(self, name, v)
        if self.lsb_mps2 is not None and self.saturation_mps2 is not None \
                and self.saturation_mps2 < self.lsb_mps2:
            raise ParameterError(
                f"saturation_mps2 must be >= lsb_mps2 = {self.lsb_mps2!r}, got {self.saturation_mps2!r}")

    @property
    def effective_saturation_mps2(self) -> float | None:
        """The clipping limit actually applied (a whole number of LSBs when quantised), m/s^2."""
        if self.saturation_mps2 is None:
            return None
        if self.lsb_mps2 is None:
            return self.saturation_mps2
        return math.floor(self.saturation_mps2 / self.lsb_mps2 + 1e-9) * self.lsb_mps2


def axle_config(sigma_mps2: float = 0.0, bias_mps2: float = 0.0) -> SensorConfig:
    """Axle accelerometer with the CAN signal's LSB (2^-6 m/s^2) and symmetric int16 saturation."""
    return SensorConfig(sigma_mps2=sigma_mps2, bias_mps2=bias_mps2, lsb_mps2=AXLE_SIGNAL.lsb,
                        saturation_mps2=AXLE_SATURATION_MPS2)


def body_config(sigma_mps2: float = 0.0, bias_mps2: float = 0.0) -> SensorConfig:
    """Body accelerometer with the CAN signal's LSB (2^-10 m/s^2) and symmetric int16 saturation."""
    return SensorConfig(sigma_mps2=sigma_mps2, bias_mps2=bias_mps2, lsb_mps2=BODY_SIGNAL.lsb,
                        saturation_mps2=BODY_SATURATION_MPS2)


def default_sensor_configs(sigma_mps2: float = 0.0,
                           bias_mps2: float = 0.0) -> dict[SensorName, SensorConfig]:
    """Per-channel configs matching the CAN matrix, with the same noise on every channel.

    Parameters
    ----------
    sigma_mps2 : float
        Noise standard deviation of every channel, m/s^2 (the paper's nominal is 0.05).
    bias_mps2 : float
        Bias of every channel, m/s^2.
    """
    return {name: (axle_config if name in AXLE_SENSORS else body_config)(sigma_mps2, bias_mps2)
            for name in SensorName}


def sensing_point_accelerations_mps2(y3_mps2: float | np.ndarray, th_radps2: float | np.ndarray,
                                     y1_mps2: float | np.ndarray, y2_mps2: float | np.ndarray,
                                     *, l1_m: float, l2_m: float) -> dict[SensorName, np.ndarray]:
    """True accelerations at the five sensing points.

    Parameters
    ----------
    y3_mps2, th_radps2, y1_mps2, y2_mps2 : float or ndarray
        Body heave (m/s^2), body pitch (rad/s^2), front and rear wheel (m/s^2)
        accelerations, broadcastable to one shape.
    l1_m, l2_m : float
        Distances from the centre of mass to the front and rear axle, m, > 0.

    Returns
    -------
    dict of SensorName to ndarray
        Accelerations, m/s^2, in :class:`SensorName` order.
    """
    l1 = _finite(l1_m, "l1_m")
    l2 = _finite(l2_m, "l2_m")
    if l1 <= 0.0 or l2 <= 0.0:
        raise ParameterError(f"l1_m and l2_m must be > 0, got l1_m={l1_m!r}, l2_m={l2_m!r}")
    y3, th, y1, y2 = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                           for a in (y3_mps2, th_radps2, y1_mps2, y2_mps2)))
    return {
        SensorName.FRONT_AXLE: y1.copy(),
        SensorName.REAR_AXLE: y2.copy(),
        SensorName.BODY_FRONT: y3 + l1 * th,
        SensorName.BODY_REAR: y3 - l2 * th,
        SensorName.BODY_COM: y3.copy(),
    }


def sensing_point_accelerations_from_xdot(xdot: np.ndarray, *, l1_m: float,
                                          l2_m: float) -> dict[SensorName, np.ndarray]:
    """Sensing-point accelerations from state derivatives.

    Parameters
    ----------
    xdot : ndarray, shape (..., 8)
        Derivatives of the state ``[y3, th, y1, y2, y3', th', y1', y2']``; entries 4..7 are
        the accelerations ``[y3'', th'', y1'', y2'']`` (m/s^2, rad/s^2).
    l1_m, l2_m : float
        Centre of mass to front and rear axle, m.
    """
    xd = np.asarray(xdot, dtype=float)
    if xd.ndim == 0 or xd.shape[-1] != 8:
        raise ParameterError(f"xdot must have a last axis of length 8, got shape {xd.shape}")
    return sensing_point_accelerations_mps2(xd[..., 4], xd[..., 5], xd[..., 6], xd[..., 7],
                                            l1_m=l1_m, l2_m=l2_m)


def measure(true_accel_mps2: float | np.ndarray, config: SensorConfig,
            rng: np.random.Generator | None) -> np.ndarray:
    """Measured accelerations: true value + bias + noise, quantised, saturated.

    ``m = clip(round((a + bias + sigma*xi)/lsb)*lsb, -sat, +sat)`` with ``xi ~ N(0, 1)``
    drawn for every sample (also when ``sigma = 0``, so that runs differing only in sigma
    share their random numbers), rounding half away from zero, and ``sat`` the
    :attr:`SensorConfig.effective_saturation_mps2`.

    Parameters
    ----------
    true_accel_mps2 : float or ndarray
        True accelerations, m/s^2, finite.
    config : SensorConfig
    rng : numpy.random.Generator or None
        Noise source; None is allowed only when ``config.sigma_mps2 == 0`` (no draws).

    Returns
    -------
    ndarray
        Measured accelerations, m/s^2, same shape; with an LSB an exact multiple of it.
    """
    if not isinstance(config, SensorConfig):
        raise ParameterError(f"config must be a SensorConfig, got {type(config).__name__}")
    a = np.asarray(true_accel_mps2, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ParameterError("true_accel_mps2 must be finite")
    y = a + config.bias_mps2
    if rng is not None:
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(f"rng must be a numpy.random.Generator or None, got {type(rng).__name__}")
        y = y + config.sigma_mps2 * rng.standard_normal(a.shape)
    elif config.sigma_mps2 > 0.0:
        raise ParameterError(f"rng is required when sigma_mps2 > 0 (sigma_mps2={config.sigma_mps2!r})")
    if config.lsb_mps2 is not None:
        # to whole LSBs, halves away from zero (as a C ECU's lround), then back to m/s^2:
        # an exact multiple of a power-of-two LSB
        y = round_half_away_array(y / config.lsb_mps2) * config.lsb_mps2
    sat = config.effective_saturation_mps2
    if sat is not None:
        y = np.clip(y, -sat, sat)
    return y


def measure_all(true_accels_mps2: Mapping[SensorName, np.ndarray],
                configs: Mapping[SensorName, SensorConfig],
                rng: np.random.Generator | None) -> dict[SensorName, np.ndarray]:
    """Measure several channels, each with its own config.

    Channels are measured in :class:`SensorName` order whatever the mapping order, so a
    seed gives the same noise on the same channel. Every channel present in
    ``true_accels_mps2`` needs a config.
    """
    unknown = [k for k in true_accels_mps2 if not isinstance(k, SensorName)]
    if unknown:
        raise ParameterError(f"true_accels_mps2 keys must be SensorName, got {unknown[0]!r}")
    out: dict[SensorName, np.ndarray] = {}
    for name in SensorName:
        if name not in true_accels_mps2:
            continue
        if name not in configs:
            raise ParameterError(f"configs has no entry for sensor {name.name}")
        out[name] = measure(true_accels_mps2[name], configs[name], rng)
    return out


def raw_counts(measured_mps2: np.ndarray, config: SensorConfig) -> np.ndarray:
    """Raw integer counts ``measured / lsb`` (int32) of quantised values, for CAN encoding."""
    if config.lsb_mps2 is None:
        raise ParameterError("lsb_mps2 must be set to convert to raw counts, got None")
    return np.rint(np.asarray(measured_mps2, dtype=float) / config.lsb_mps2).astype(np.int32)
