"""Configuration of the road classifier and the speed bands it implies.

:class:`ClassifierConfig` holds every tunable of the classifier pipeline (docs/model.md#classifier).
From it, :func:`band_plan` derives the speed bands: each band has a centre speed (the
speed its transfer-function table was calibrated at), a decimation factor from the 500 Hz
sensor rate (the smallest classifier rate that keeps the whole ISO fit band below 0.8 of
Nyquist at the band's top speed, and never below ``min_rate_hz``), and the range of FFT bins
its table must cover. The integer rules the pipeline applies per cycle and per hop live in
:mod:`ecu.classifier.rules`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

from dbc import MSG_ACCEL_AXLE, MSG_ACCEL_BODY, MSG_VEHICLE_SPEED
from dbc.signals import SignalSpec, signal_spec
from dbc.validate import is_int, is_real, require
from ecu.errors import ConfigError

#: Sensor codes, as ECU_Status.SensorUsed: 0 front axle, 1 body (centre of mass).
SENSOR_CODES = {"axle": 0, "body": 1}
#: The CAN signal each sensor classifies, with its LSB (a power of two), Q format and range
#: from the DBC: axle AccAxleFront (Q9.6, +-512 m/s^2), body AccBodyCoM (Q5.10).
SENSOR_SIGNALS: dict[str, SignalSpec] = {"axle": signal_spec(MSG_ACCEL_AXLE, "AccAxleFront"),
                                         "body": signal_spec(MSG_ACCEL_BODY, "AccBodyCoM")}
#: Upper end of the fit band by sensor [cycles/m] (docs/model.md#fit-band: ISO 2.83; the
#: body sensor stops below the first wheelbase notch).
SENSOR_FIT_MAX_CPM = {"axle": 2.83, "body": 0.35}
#: The speed signal (VehicleSpeed, uq8_8 in the DBC: 2^-8 m/s).
SPEED_SIGNAL: SignalSpec = signal_spec(MSG_VEHICLE_SPEED, "VehicleSpeed")
#: Decimation factors the classifier may use from the 500 Hz cycle rate.
DECIMATIONS = (2, 3, 4, 5, 6, 8, 10)
KMH_PER_MPS = 3.6


#: Inclusive range of each plain-range field, with the unit its error message names.
_RANGES = {
    "window_m": (20, 2000, " m"),
    "k_max": (1, 64, ""),
    "band_hysteresis_kmh": (0, 10, " km/h"),
    "min_rate_hz": (50, 250, " Hz"),
    "fir_taps_per_decimation": (4, 40, ""),
    "fit_min_bin": (2, 16, ""),
    "fit_nyquist_fraction_pct": (10, 95, " %"),
    "fit_min_bins": (3, 64, ""),
    "confirm_hops": (1, 10, ""),
    "confirm_margin": (0, 100, ""),
    "confirm_hops_weak": (1, 20, ""),
    "change_drift": (0.0, 2.0, " decades"),
    "change_threshold": (0.0, 5.0, " decades"),
    "change_keep_segments": (0, 4, ""),
    "change_arm_segments": (1, 64, ""),
    "speed_unsteady_pct": (1, 100, " %"),
    "stall_cycles": (50, 50_000, ""),
    "hold_max_cycles": (0, 50, " cycles"),
    "held_max_pct": (0, 100, " %"),
}


#: ``_need(cond, name, what, value)``: the shared check with this package's error.
_need = functools.partial(require, error=ConfigError)


@dataclass(frozen=True, kw_only=True)
class ClassifierConfig:
    """Every tunable of the road classifier (docs/model.md#classifier).

    Attributes
    ----------
    sensor : str
        "axle" (front axle accelerometer, int16 LSB 2^-6 m/s^2, Q9.6, the default: lower
        error and half the window of the body sensor on A-D) or "body" (body centre-of-mass
        accelerometer, LSB 2^-10 m/s^2). The axle signal saturates at +-512 m/s^2: on ISO
        class F (the wheel acceleration there has 160-290 m/s^2 rms at 50-120 km/h, with
        heavy tails) ~0.6 % of the samples at 50 km/h, ~6 % at 90 and ~14 % at 120 km/h;
        the calibration sees the same clipping. (The former Q7.8 signal, +-128 m/s^2,
        clipped 35-65 % and read F as E above ~90 km/h.) The body sensor never saturates
        there. Saturated samples set FAULT_ACC_CLIPPED on the output.
    input_rate_hz : int
        Rate of ``push_sample`` calls [Hz] (the 2 ms control cycle).
    fft_len : int
        Welch segment length in decimated samples (power of two, 128..2048; CMSIS
        ``arm_rfft_q31`` sizes). Segments overlap by 50 %; a hop is ``fft_len/2`` samples.
    window_m : int
        Road length one classification averages over [m] (150-200 m for the axle sensor,
        about twice that for the body sensor). Sets the number of Welch segments per window
        at the current speed, clipped to ``[k_min, k_max]``.
    k_min, k_max : int
        Fewest Welch segments that make a valid window; most segments kept in RAM.
    band_centres_kmh : tuple of int
        Centre speeds of the transfer-function tables [km/h]; band edges are the midpoints.
    speed_min_kmh, speed_max_kmh : int
        Below/above this the classifier stops (level unknown, fault bit) [km/h].
    band_hysteresis_kmh : int
        A band is left only this far beyond its edge [km/h] (no band flapping).
    min_rate_hz : int
        Lowest classifier sample rate [Hz] (docs/model.md#speed-bands: >= 100 Hz at 50 km/h).
    fir_taps_per_decimation : int
        Anti-alias FIR length is ``fir_taps_per_decimation * D + 1`` taps (Kaiser window,
        60 dB, cut-off at half the decimated Nyquist band edge 0.5*fs_c).
    fit_n_min_cpm : float
        Low end of the fit band [cycles/m] (ISO 0.011).
    fit_n_max_cpm : float or None
        High end [cycles/m]; None takes 2.83 (axle) or 0.35 (body).
    fit_min_bin : int
        Lowest FFT bin in the fit (3 = the "3/L" rule with L the segment length: the Hann
        main lobe of DC and of the lowest components covers bins 0-2).
    fit_nyquist_fraction_pct : int
        The fit stops at this fraction of the spatial Nyquist frequency [%] (80).
    fit_min_bins : int
        A fit band with fewer bins is a fault (FAULT_FIT).
    first_pass_level : int
        Level whose table the first pass uses (2 = C); the second pass uses the table of the
        first pass's level (docs/model.md#two-passes: H depends on the level).
    confirm_hops : int
        Hops a new level must win in a row before it replaces the confirmed level.
    confirm_margin : float
        ... and by how much its cost must beat the confirmed level's cost each time
        (cost units; 6.0 is about 0.05 decades beyond the class boundary).
    confirm_hops_weak : int
        ... or this many hops in a row by any margin (persistence instead of distance: a
        road just inside a class, whose estimate seldom clears the margin, is still
        confirmed; docs/model.md#confirmation).
    change_detect : bool or None
        Run the road-change detector (:mod:`ecu.classifier.change`) on this classifier's
        segments; None takes True for the axle, False for the body (in the fused
        classifier the axle owns detection and the body's window follows it:
        docs/model.md#change-detection).
    change_drift, change_threshold : float
        The detector's CUSUM drift ``k`` and threshold ``h`` [decades of log10 Gd(n0)].
        0.2 and 0.3, with ``change_keep_segments = 1`` and ``confirm_hops_weak = 4``, were
        chosen on the tuning root seeds 1001 and 1002 only (tools/studies/seeds.py; 3 roads
        each of the built-in road and stationary B at 90 / C at 50 km/h, and on 1001 the B/C
        boundary road): no detection on the stationary roads, every built-in change seen,
        the fewest changes never confirmed on the boundary road (1 of 9; 5 of 9 without
        persistence). docs/model.md#change-detection.
    change_keep_segments : int
        Segments kept in the window when a change is detected (the newest ones; the
        window is then re-estimated on them and the segments that follow).
    change_arm_segments : int
        The detector compares a segment with the long window only when that window had at
        least this many segments (a reference worth comparing with).
    restart_half_segment : bool
        When the window restarts (power-on, a new decimation, a detected change with no
        segment kept), the first half segment already gives a spectrum: the even samples of
        the Hann taper over ``fft_len / 2`` samples, zero padded to ``fft_len`` (the same
        bins, twice as wide; half the taper energy, so the power is doubled), a provisional
        estimate ~30 m earlier than a full segment; the next full segment takes its slot.
    provisional_k_min : int
        After a detected change, windows of this many segments or more (fewer than
        ``k_min``) already give an estimate, marked provisional and confirmed after one
        hop by the margin, until the window holds ``k_min`` segments again.
    speed_unsteady_pct : int
        Spread (max - min) of the segment speeds in a window above this percentage of their
        mean sets FAULT_SPEED_UNSTEADY (the estimate is still made).
    stall_cycles : int
        While the pipeline is stopped (speed out of range, missing samples) an invalid
        output is emitted every this many cycles, so the ECU always hears from it.
    hold_max_cycles : int
        Gap tolerance: a missing sample (``acc_raw`` None) is replaced by the last valid one
        for up to this many consecutive cycles (5 = 10 ms) and counted; a longer gap
        restarts the window (FAULT_STALE). 0: every missing sample restarts the window.
        Realtime SIL on a loaded host misses single cycles often.
    held_max_pct : int
        A window with more than this percentage of its input cycles held is flagged
        FAULT_HELD (the estimate is still made; a consumer may distrust it).
    """

    sensor: str = "axle"
    input_rate_hz: int = 500
    fft_len: int = 512
    window_m: int = 180
    k_min: int = 3
    k_max: int = 10
    band_centres_kmh: tuple[int, ...] = (30, 40, 50, 60, 70, 80, 90, 100, 110, 120)
    speed_min_kmh: int = 20
    speed_max_kmh: int = 200
    band_hysteresis_kmh: int = 2
    min_rate_hz: int = 100
    fir_taps_per_decimation: int = 18
    fit_n_min_cpm: float = 0.011
    fit_n_max_cpm: float | None = None
    fit_min_bin: int = 3
    fit_nyquist_fraction_pct: int = 80
    fit_min_bins: int = 5
    first_pass_level: int = 2
    confirm_hops: int = 2
    confirm_margin: float = 6.0
    confirm_hops_weak: int = 4
    change_detect: bool | None = None
    change_drift: float = 0.2
    change_threshold: float = 0.3
    change_keep_segments: int = 1
    change_arm_segments: int = 2
    restart_half_segment: bool = True
    provisional_k_min: int = 1
    speed_unsteady_pct: int = 15
    stall_cycles: int = 500
    hold_max_cycles: int = 5
    held_max_pct: int = 5

    def __post_init__(self) -> None:
        _need(self.sensor in SENSOR_CODES, "sensor", "'axle' or 'body'", self.sensor)
        if self.fit_n_max_cpm is None:
            object.__setattr__(self, "fit_n_max_cpm", SENSOR_FIT_MAX_CPM[self.sensor])
        if self.change_detect is None:
            object.__setattr__(self, "change_detect", self.sensor == "axle")
        for name in ("input_rate_hz", "fft_len", "window_m", "k_min", "k_max", "speed_min_kmh",
                     "speed_max_kmh", "band_hysteresis_kmh", "min_rate_hz",
                     "fir_taps_per_decimation", "fit_min_bin", "fit_nyquist_fraction_pct",
                     "fit_min_bins", "first_pass_level", "confirm_hops", "speed_unsteady_pct",
                     "stall_cycles", "hold_max_cycles", "held_max_pct", "confirm_hops_weak",
                     "change_keep_segments", "change_arm_segments", "provisional_k_min"):
            _need(is_int(getattr(self, name)), name, "an integer", getattr(self, name))
        for name in ("change_detect", "restart_half_segment"):
            _need(isinstance(getattr(self, name), bool), name, "True or False", getattr(self, name))
        for name in ("fit_n_min_cpm", "fit_n_max_cpm", "confirm_margin", "change_drift", "change_threshold"):
            _need(is_real(getattr(self, name)), name, "a finite real number", getattr(self, name))
        _need(self.input_rate_hz == 500, "input_rate_hz", "500 (the 2 ms cycle of the matrix)",
              self.input_rate_hz)
        _need(self.fft_len in (128, 256, 512, 1024, 2048), "fft_len", "128, 256, 512, 1024 or 2048",
              self.fft_len)
        _need(1 <= self.k_min <= self.k_max <= 64, "k_min", f"in [1, k_max={self.k_max}]", self.k_min)
        c = self.band_centres_kmh
        _need(isinstance(c, tuple) and len(c) >= 1 and all(is_int(x) for x in c)
              and all(a < b for a, b in zip(c, c[1:])), "band_centres_kmh",
              "a strictly increasing tuple of integers", c)
        _need(5 <= self.speed_min_kmh < c[0], "speed_min_kmh", f"in [5, {c[0]}) km/h", self.speed_min_kmh)
        _need(c[-1] < self.speed_max_kmh <= 250, "speed_max_kmh", f"in ({c[-1]}, 250] km/h",
              self.speed_max_kmh)
        _need(0.0 < self.fit_n_min_cpm < self.fit_n_max_cpm <= 10.0, "fit_n_min_cpm",
              f"in (0, fit_n_max_cpm={self.fit_n_max_cpm}) cycles/m", self.fit_n_min_cpm)
        for name, (lo, hi, unit) in _RANGES.items():
            v = getattr(self, name)
            _need(lo <= v <= hi, name, f"in [{lo}, {hi}]{unit}", v)
        _need(1 <= self.provisional_k_min <= self.k_min, "provisional_k_min", f"in [1, k_min={self.k_min}]",
              self.provisional_k_min)
        _need(0 <= self.first_pass_level <= 7, "first_pass_level", "a level 0..7", self.first_pass_level)
        # a band must be able to hold its fit band: the decimation search must succeed
        band_plan(self)

    @property
    def sensor_code(self) -> int:
        """The sensor in the ECU_Status.SensorUsed encoding (0 axle, 1 body)."""
        return SENSOR_CODES[self.sensor]

    @property
    def acc_lsb_exp(self) -> int:
        """Raw acceleration LSB = 2**-acc_lsb_exp m/s^2 (the DBC signal's fractional bits)."""
        return SENSOR_SIGNALS[self.sensor].frac_bits

    @property
    def acc_lsb_mps2(self) -> float:
        """Raw acceleration LSB [m/s^2] (the DBC factor: axle 2^-6, body 2^-10)."""
        return SENSOR_SIGNALS[self.sensor].lsb

    @property
    def confirm_margin_q6(self) -> int:
        """``confirm_margin`` in the cost's integer unit (LSB 2^-6), rounded."""
        return int(round(self.confirm_margin * 64))

    @property
    def change_cusum_q10(self) -> tuple[int, int]:
        """``(change_drift, change_threshold)`` in the estimate's unit (LSB 2^-10 decades), rounded."""
        return int(round(self.change_drift * 1024)), int(round(self.change_threshold * 1024))

    @property
    def fit_n_max_mcpm(self) -> int:
        """High end of the fit band in milli-cycles per metre (integer form for the rules)."""
        return int(round(self.fit_n_max_cpm * 1000))

    @property
    def fit_n_min_mcpm(self) -> int:
        """Low end of the fit band in milli-cycles per metre (integer form for the rules)."""
        return int(round(self.fit_n_min_cpm * 1000))

    def as_dict(self) -> dict[str, Any]:
        """Plain dict of the fields (lists for tuples): the form stored with calibrations."""
        out = dataclasses.asdict(self)
        out["band_centres_kmh"] = list(self.band_centres_kmh)
        return out


@dataclass(frozen=True)
class Band:
    """One speed band: the table index, its speeds and its decimated sample rate.

    Speeds are in the raw speed unit (uq8_8, 2^-8 m/s) so the per-cycle comparisons are
    integer. ``lo_raw``/``hi_raw`` are the nominal edges; the band is entered inside them and
    left only beyond them by the hysteresis.
    """

    index: int
    centre_kmh: int
    lo_raw: int
    hi_raw: int
    decimation: int
    bin_lo: int
    bin_hi: int

    @property
    def rate_hz(self) -> float:
        """Decimated classifier sample rate [Hz] (500 / decimation)."""
        return 500.0 / self.decimation

    @property
    def centre_mps(self) -> float:
        """Centre speed [m/s], the calibration speed of the band's tables."""
        return self.centre_kmh / KMH_PER_MPS


def kmh_to_raw(kmh: float) -> int:
    """km/h -> uq8_8 speed raw (rounded half up)."""
    return int(math.floor(kmh / KMH_PER_MPS * (1 << SPEED_SIGNAL.frac_bits) + 0.5))


def band_plan(cfg: ClassifierConfig) -> tuple[Band, ...]:
    """The speed bands of a configuration (pure, deterministic).

    The decimation of a band is the largest D in :data:`DECIMATIONS` such that
    ``500/D >= min_rate_hz`` and the whole fit band up to ``fit_n_max`` still lies below
    ``fit_nyquist_fraction`` of Nyquist at the band's top speed plus hysteresis (the last
    band: its nominal top ``centre + half spacing``; faster speeds get a fit band clipped
    at the Nyquist fraction). ``bin_hi`` is the highest bin any window in the band can fit.
    """
    c = cfg.band_centres_kmh
    edges = [cfg.speed_min_kmh] + [(a + b) / 2 for a, b in zip(c, c[1:])] + [cfg.speed_max_kmh]
    # the last band's decimation is sized for one band spacing above its centre
    spacing = (c[-1] - c[0]) / (len(c) - 1) if len(c) > 1 else 20.0
    bands = []
    nyq_bin = cfg.fft_len // 2 * cfg.fit_nyquist_fraction_pct // 100
    for i, centre in enumerate(c):
        lo, hi = edges[i], edges[i + 1]
        top_kmh = (min(hi, centre + spacing / 2) if i == len(c) - 1 else hi) + cfg.band_hysteresis_kmh
        top_mps = top_kmh / KMH_PER_MPS
        need_hz = 2.0 * cfg.fit_n_max_cpm * top_mps * 100.0 / cfg.fit_nyquist_fraction_pct
        dec = None
        for d in sorted(DECIMATIONS, reverse=True):
            fs = 500.0 / d
            if fs >= cfg.min_rate_hz and fs >= need_hz:
                dec = d
                break
        if dec is None:
            dec = min(DECIMATIONS)
        # highest bin usable anywhere in the band (top speed incl. hysteresis)
        hi_mps = (hi + cfg.band_hysteresis_kmh) / KMH_PER_MPS
        bin_hi = min(nyq_bin, int(cfg.fit_n_max_cpm * cfg.fft_len * dec * hi_mps / 500.0))
        bin_hi = max(bin_hi, cfg.fit_min_bin + cfg.fit_min_bins)
        bands.append(Band(index=i, centre_kmh=centre, lo_raw=kmh_to_raw(lo), hi_raw=kmh_to_raw(hi),
                          decimation=dec, bin_lo=cfg.fit_min_bin, bin_hi=bin_hi))
    return tuple(bands)


def spectrum_bins(cfg: ClassifierConfig) -> tuple[int, int]:
    """First and last FFT bin (inclusive) a segment spectrum keeps: every band's fit bins.

    ``fit_min_bin`` up to the highest ``bin_hi`` of :func:`band_plan`; the ring of segment
    spectra, the log2 bin table and the H rows of both kernel sets span this range.
    """
    return cfg.fit_min_bin, max(b.bin_hi for b in band_plan(cfg))


def default_config(sensor: str = "axle") -> ClassifierConfig:
    """The shipped configuration of a sensor.

    Axle: the class defaults (180 m window, up to 10 segments). Body: a 360 m window and up
    to 16 segments, since the body sensor's narrow fit band (to 0.35 cycles/m) needs about
    twice the road for the same spread (docs/model.md#window).
    """
    if sensor == "body":
        return ClassifierConfig(sensor="body", window_m=360, k_max=16)
    return ClassifierConfig(sensor=sensor)
