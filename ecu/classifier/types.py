"""What the road classifiers return: :class:`ClassifierOutput` and the fault bits.

Shared by both kernel sets of the pipeline (:mod:`ecu.classifier.pipeline`) and by the
fused classifier, so back-to-back tests compare like with like. :class:`ClassifierOutputF`
adds the float reference's unquantised figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: ISO 8608 road levels the classifier tells apart: A..H (0..7).
N_LEVELS = 8
#: Points of the paper's ISO cost grid over the fit band.
COST_GRID_POINTS = 101
#: ``level`` when no level is known (ECU_Status.RoadLevel "unknown").
LEVEL_UNKNOWN = 15
#: ``error_q6`` when there is no estimate, and its saturation value (uint16).
ERROR_Q6_NONE = 65535
#: ``log_gd_q10`` when there is no estimate (int16 minimum; -32 decades, never physical).
LOG_GD_Q10_NONE = -32768

#: Speed zero, below ``speed_min_kmh``, above ``speed_max_kmh`` or not an integer.
FAULT_SPEED_RANGE = 0x01
#: An acceleration sample outside int16 or not an integer (the window restarts).
FAULT_ACC_RANGE = 0x02
#: Stale input: the speed is None, or ``acc_raw`` was None for longer than
#: ``hold_max_cycles`` consecutive cycles (or with nothing to hold): the window restarted.
FAULT_STALE = 0x04
#: Fewer than ``k_min`` Welch segments since the last (re)start: no estimate yet (status).
FAULT_FILLING = 0x08
#: The segment speeds of the window spread more than ``speed_unsteady_pct`` (estimate made).
FAULT_SPEED_UNSTEADY = 0x10
#: The fit band has too few bins, or a bin had zero power: no estimate.
FAULT_FIT = 0x20

#: Status: a sample at the int16 rails (+-32767, a saturated sensor) in the window. Not a
#: fault: class F roads reach the +-512 m/s^2 rails of the Q9.6 axle sensor (~0.6 % of the
#: samples at 50 km/h, ~14 % at 120 km/h), the calibration saw the same saturation, and the
#: estimate is still made.
FAULT_ACC_CLIPPED = 0x40

#: Status: more than ``held_max_pct`` of the window's input cycles were missing samples
#: bridged by holding the last valid one (gap tolerance); the estimate is still made.
FAULT_HELD = 0x80


@dataclass(frozen=True)
class ClassifierOutput:
    """One classifier decision, produced when a hop completes (or the pipeline is stalled).

    Attributes
    ----------
    level : int
        Confirmed ISO level 0..7 (A..H) after the anti-chatter rule, or 15 (unknown).
    error_q6 : int
        Classifier cost (min over levels of the 101-point ISO cost, docs/model.md#iso-costs) of
        the second pass, LSB 2^-6, saturated at 65535 (also the value when no estimate).
    log_gd_q10 : int
        Estimated log10 Gd(n0) [decades of m^3], LSB 2^-10, int16: the ISO-slope line that
        best matches the fitted line over the fit band, read at n0 = 0.1 cycles/m (the
        quantity the cost compares with the classes, so level and estimate agree).
        ``LOG_GD_Q10_NONE`` when there is no estimate.
    first_pass_level : int
        Level of the first pass (table of ``ClassifierConfig.first_pass_level``), 15 if none.
    sensor : int
        0 front axle, 1 body (ECU_Status.SensorUsed).
    valid : bool
        True when this window produced an estimate.
    fault_bits : int
        OR of the FAULT_* bits seen since the previous output.
    raw_level : int
        Second-pass argmin before the confirmation rule (15 if none).
    n_segments : int
        Welch segments averaged (0 if none).
    band : int
        Speed band index whose table was used (-1 if none).
    held_permille, clipped_permille : int
        Share of the window's input cycles (segments counted with their overlap) that were
        held samples (gap tolerance) or at the int16 rails, in 1/1000 rounded (0 if no estimate).
    road_change : bool
        The change detector fired in this hop: the window restarted on the new road
        (docs/model.md#change-detection).
    provisional : bool
        The estimate comes from a window still refilling after a change (fewer than
        ``k_min`` segments); the confirmation rule takes it after one hop by the margin.
    """

    level: int
    error_q6: int
    log_gd_q10: int
    first_pass_level: int
    sensor: int
    valid: bool
    fault_bits: int
    raw_level: int = LEVEL_UNKNOWN
    n_segments: int = 0
    band: int = -1
    held_permille: int = 0
    clipped_permille: int = 0
    road_change: bool = False
    provisional: bool = False

    @property
    def log_gd(self) -> float:
        """``log_gd_q10`` in decades (NaN when there is no estimate); for logs and tests."""
        return float("nan") if self.log_gd_q10 == LOG_GD_Q10_NONE else self.log_gd_q10 / 1024.0

    @property
    def error(self) -> float:
        """``error_q6`` as a cost (NaN when there is no estimate); for logs and tests."""
        return float("nan") if not self.valid else self.error_q6 / 64.0


@dataclass(frozen=True)
class ClassifierOutputF(ClassifierOutput):
    """:class:`ClassifierOutput` plus the unquantised float figures of the reference."""

    error_f: float = float("nan")
    log_gd_f: float = float("nan")
    slope_f: float = float("nan")
    costs_f: tuple[float, ...] = ()


@dataclass(frozen=True)
class WindowDetail:
    """The last evaluated window's spectrum and line, for plots (paper Figures 11-14).

    A read-only debug/study view: the integer classifier keeps references to the integer
    arrays of its last successful evaluation (no work per cycle, no copy per hop) and
    dequantises them only when :meth:`last_window` is asked; the float reference keeps its
    float arrays. Values are the second pass's (the table of the first pass's level).

    Attributes
    ----------
    n_cpm : numpy.ndarray
        Spatial frequency of each fitted bin [cycles/m] (``j * fs_c / N / v``).
    log10_road_psd : numpy.ndarray
        Estimated road PSD per bin, log10 G(n) [log10 m^3]: Welch average of the window's
        segments, Welch log bias corrected, minus log10 H of ``table_level``, spatial
        (``G = v G_t``).
    slope, intercept : float
        The fitted least-squares line ``log10 G = slope * log10 n + intercept``.
    table_level : int
        Level 0..7 whose transfer table H the second pass used.
    costs : tuple of 8 float
        ISO costs of levels A..H (docs/model.md#iso-costs; the integer path's costs_q6 / 64).
    log_gd : float
        log10 Gd(n0) of the best ISO-slope line [log10 m^3] (as ``ClassifierOutput.log_gd``).
    speed_mps : float
        Mean segment speed of the window [m/s].
    n_segments : int
        Welch segments averaged.
    """

    n_cpm: np.ndarray
    log10_road_psd: np.ndarray
    slope: float
    intercept: float
    table_level: int
    costs: tuple[float, ...]
    log_gd: float
    speed_mps: float
    n_segments: int
