"""Synthetic roads and a known linear "vehicle" for checking the classifier without the plant.

Not ECU code: a test-signal generator. The road is the exact discrete AR(1) road of docs/model.md#shaping-filter
(``q[k+1] = phi q[k] + rho sqrt(1 - phi^2) xi[k]``, phi = exp(-alpha v dt)); the
"sensor" is a fixed LTI filter of the road (a damped 1.2 Hz and 11 Hz resonance pair acting
on the road acceleration, roughly an axle's shape) plus white noise, quantised to the
sensor's raw LSB. Because the filter is linear, one calibrated H serves every level, and a
correct classifier must recover the class of any road generated here.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import bilinear, lfilter

from ecu.classifier.config import SENSOR_SIGNALS

ALPHA_PER_M = 0.111
GD_A_N0_M3 = 16e-6
N0_CPM = 0.1
RATE_HZ = 500


def rho_m(gd_n0_m3: float) -> float:
    """rho of the AR(1) road for a given Gd(n0) (docs/model.md#roughness-from-the-iso-class)."""
    return math.sqrt(gd_n0_m3 * (ALPHA_PER_M ** 2 + (2 * math.pi * N0_CPM) ** 2) / (4 * ALPHA_PER_M))


def road_ar1(gd_n0_m3: float, speed_mps: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """Road height under a wheel at 500 Hz for constant speed [m], stationary start."""
    dt = 1.0 / RATE_HZ
    phi = math.exp(-ALPHA_PER_M * speed_mps * dt)
    rho = rho_m(gd_n0_m3)
    xi = rng.standard_normal(n) * rho * math.sqrt(1 - phi * phi)
    xi[0] = rng.standard_normal() * rho
    return lfilter([1.0], [1.0, -phi], xi)


def _sensor_filter() -> tuple[np.ndarray, np.ndarray]:
    # road acceleration s^2 through an 11 Hz "wheel" low-pass (zeta 0.3), a 1.2 Hz "body"
    # peak (zeta 0.3 over 0.7) and a 60 Hz pole: ~ (2 pi f)^2 at low f, flat above 11 Hz
    w1, w2 = 2 * math.pi * 1.2, 2 * math.pi * 11.0
    num = np.polymul([w2 ** 2, 0.0, 0.0], [1.0, 2 * 0.7 * w1, w1 ** 2])
    den = np.polymul([1.0, 2 * 0.3 * w2, w2 ** 2], [1.0, 2 * 0.3 * w1, w1 ** 2])
    den = np.polymul(den, [1.0 / (2 * math.pi * 60.0), 1.0])  # keeps the filter proper
    return bilinear(num, den, fs=RATE_HZ)


def synthetic_run(gd_n0_m3: float, speed_mps: float, seconds: float, seed: int, lsb_exp: int | None = None,
                  noise_sigma_mps2: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """One run: (raw int sensor samples at 500 Hz, road input q [m]) for constant speed.

    ``lsb_exp``: raw LSB = 2^-lsb_exp m/s^2; default the axle signal's (Q9.6, 6).
    """
    if lsb_exp is None:
        lsb_exp = SENSOR_SIGNALS["axle"].frac_bits
    rng = np.random.default_rng(seed)
    n = int(round(seconds * RATE_HZ))
    q = road_ar1(gd_n0_m3, speed_mps, n, rng)
    b, a = _sensor_filter()
    acc = lfilter(b, a, q) + noise_sigma_mps2 * rng.standard_normal(n)
    raw = np.clip(np.floor(acc * (1 << lsb_exp) + 0.5), -32767, 32766).astype(np.int64)
    return raw, q
