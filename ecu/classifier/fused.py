"""Sensor fusion of the road classifier: axle and body estimates combined.

The front-axle estimate of log10 Gd(n0) moves with the tyre stiffness (-20 % tyre: -0.10
decades), the body (centre-of-mass) estimate with the body mass (+30 %: -0.10..-0.15
decades), nearly independently, so their mean cancels much of both
(``cdc-sil study accuracy``: nominal 97.4 % axle / 99.4 % body / 100 % mean; reasonable
uncertainty 92.1 / 95.5 / 97.7 %). :class:`FusedClassifier` runs both classifiers (axle
window 180 m, body 360 m, each with its own calibrated tables) and fuses their latest
outputs whenever either produces one.

Fusion rule (the classifiers' kernel set does the arithmetic: integer on the ECU,
:meth:`ecu.classifier.kernels_q.IntegerKernels.fuse`; the float reference the same in
float64 on the unquantised estimates, :meth:`ecu.classifier.kernels_float.FloatKernels.fuse`):

1. a sensor counts when its latest output is valid (it is replaced at each of its hops;
   a halted or filling window makes it invalid); a provisional body estimate does not count;
2. both valid, and the axle window has at most ``clip_max_permille`` of its input cycles at
   the int16 rails, and the two estimates differ by at most ``disagree_max_q10``: the fused
   estimate is the mean of the two log10 Gd(n0) estimates, ``(lg_axle + lg_body) / 2``
   (Q10, rounded half away from zero);
3. both valid but the axle window saturated beyond that (ISO class F at high speed): the
   body estimate alone (the body sensor never saturates there);
3b. both valid but further apart than ``disagree_max_q10`` (0.4 decades; the vehicle
   uncertainty moves them 0.1-0.25 decades each): the road changed and the body's 360 m
   window still holds the old road, so the axle estimate alone (its 180 m window is the
   fresher one) until the body window has caught up;
4. one valid: that one; none: an invalid output (level kept while a window fills, unknown
   when both classifiers are stopped);
4b. road changes: the axle classifier owns change detection (its 180 m window and ~60 m
   segments see a change first; a body detector of its own false-alarmed on a class-centre
   A road, and a second vote would only add its false alarms). When an axle output says
   ``road_change``, the body's window keeps its newest ``change_keep_segments`` segments
   too (:meth:`ecu.classifier.pipeline.ClassifierPipeline.forget_segments`), so until it
   has refilled to ``k_min`` segments the fused estimate is the axle's alone (rule 4), and
   a provisional axle estimate is confirmed after one hop by the margin;
5. the fused line is the ISO-slope line through the fused log10 Gd(n0); its cost against
   class K is the paper's 101-point cost of that line, ``101 * (lg - lg_K)^2`` (an
   ISO-slope line has no slope term), ``lg_K = log10(16e-6 * 4^K)``; level = argmin
   (lowest index on ties) and the same confirmation rule as one classifier
   (:func:`ecu.classifier.rules.confirm_level`, margin and hops of the axle configuration;
   one hop while the estimate is provisional).

Work per cycle stays bounded: the body classifier defers a hop that completes in a cycle in
which the axle classifier ran one (``push_sample(..., defer_hop=True)``), so at most one
segment spectrum and one window evaluation run per cycle, and the two classifiers share one
FFT (one CMSIS instance per FFT length, :func:`ecu.classifier.psd_q.rfft_q31`) and its
scratch buffer (``cdc-sil budget`` counts it once). Integers only in this module (a test
scans it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ecu.classifier.classifiers import KERNEL_SETS
from ecu.classifier.config import ClassifierConfig, default_config
from ecu.classifier.kernel import Fit
from ecu.classifier.rules import NO_CONFIRM, confirm_fit
from ecu.classifier.types import ERROR_Q6_NONE, FAULT_FILLING, LEVEL_UNKNOWN, LOG_GD_Q10_NONE, ClassifierOutput
from ecu.errors import ConfigError

#: ECU_Status.SensorUsed codes: the estimate came from the axle only, the body only, both.
USED_AXLE, USED_BODY, USED_BOTH = 0, 1, 2
_USED_CODES = {"both": USED_BOTH, "body": USED_BODY, "axle": USED_AXLE}


@dataclass(frozen=True, kw_only=True)
class FusionConfig:
    """The two classifiers' configurations and the fusion's own settings.

    Attributes
    ----------
    axle, body : ClassifierConfig
        Configurations of the axle and body classifiers (sensor "axle" and "body").
    clip_max_permille : int
        Axle windows with more of their input cycles at the int16 rails than this [1/1000]
        are left out (body only). 20 = 2 %: ISO class F clips ~0.6 % of the Q9.6 axle
        samples at 50 km/h, ~6 % at 90 and ~14 % at 120 km/h.
    disagree_max_q10 : int
        Largest difference of the two log10 Gd(n0) estimates that is averaged [2^-10
        decades]; beyond it the axle estimate is used alone (a road change the body window
        has not caught up with). 410 = 0.4 decades, two thirds of a class.
    """

    axle: ClassifierConfig
    body: ClassifierConfig
    clip_max_permille: int = 20
    disagree_max_q10: int = 410

    def __post_init__(self) -> None:
        if not isinstance(self.axle, ClassifierConfig) or self.axle.sensor != "axle":
            raise ConfigError(f"axle must be a ClassifierConfig of sensor 'axle', got {self.axle!r}")
        if not isinstance(self.body, ClassifierConfig) or self.body.sensor != "body":
            raise ConfigError(f"body must be a ClassifierConfig of sensor 'body', got {self.body!r}")
        c = self.clip_max_permille
        if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c <= 1000:
            raise ConfigError(f"clip_max_permille must be an integer in [0, 1000], got {c!r}")
        d = self.disagree_max_q10
        if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= 32767:
            raise ConfigError(f"disagree_max_q10 must be an integer in [0, 32767], got {d!r}")

    @property
    def sensor(self) -> str:
        """"fused" (what the ECU app checks against ``EcuConfig.classifier_sensor``)."""
        return "fused"

    @property
    def sensor_code(self) -> int:
        """ECU_Status.SensorUsed of the fused classifier (2)."""
        return USED_BOTH


def default_fusion_config() -> FusionConfig:
    """The shipped axle (180 m) and body (360 m) configurations, 2 % clip limit."""
    return FusionConfig(axle=default_config("axle"), body=default_config("body"))


class FusedClassifier:
    """Axle and body road classifiers fused into one level (module docstring for the rule).

    Parameters
    ----------
    axle, body : ClassifierPipeline
        The two classifiers (same kernel set), built for sensors "axle" and "body".
    clip_max_permille, disagree_max_q10 : int
        See :class:`FusionConfig`.
    arithmetic : str
        The kernel set whose fusion rule runs: "q" (integer, on ``log_gd_q10``: the ECU) or
        "float" (the reference, on ``log_gd_f``); default the classifiers' own.

    Attributes
    ----------
    used_counts : dict
        Fused outputs by source ("both", "axle", "body", "none") and how often the axle was
        left out as saturated ("axle_clipped") or the two were too far apart ("apart").
    last_used : str or None
        Source of the last fused output.
    """

    config: FusionConfig
    used_counts: dict[str, int]
    last_used: str | None
    _last_axle: ClassifierOutput | None     # latest output of each classifier
    _last_body: ClassifierOutput | None
    _confirm: tuple[int, int, int, int]     # confirmation state of the fused level

    def __init__(self, axle: Any, body: Any, clip_max_permille: int = 20, arithmetic: str | None = None,
                 disagree_max_q10: int = 410) -> None:
        self.config = FusionConfig(axle=axle.config, body=body.config, clip_max_permille=clip_max_permille,
                                   disagree_max_q10=disagree_max_q10)
        self.axle, self.body = axle, body
        if arithmetic is None:
            arithmetic = axle.kernels.name
        if arithmetic not in KERNEL_SETS:
            raise ConfigError(f"arithmetic must be one of {sorted(KERNEL_SETS)}, got {arithmetic!r}")
        self.arithmetic = arithmetic
        self._kernels = KERNEL_SETS[arithmetic]
        self._margin_q6 = axle.config.confirm_margin_q6
        self._hops = axle.config.confirm_hops
        self._hops_weak = axle.config.confirm_hops_weak
        self.reset()

    def reset(self) -> None:
        """Both classifiers and the fusion state back to power-on."""
        self.axle.reset()
        self.body.reset()
        self._last_axle = None
        self._last_body = None
        self._confirm = NO_CONFIRM
        self.used_counts = {"both": 0, "axle": 0, "body": 0, "none": 0, "axle_clipped": 0, "apart": 0}
        self.last_used = None

    # ------------------------------------------------------------------ per cycle
    def push_samples(self, acc_axle_raw: int | None, acc_body_raw: int | None,
                     speed_uq8_8: int | None) -> ClassifierOutput | None:
        """Feed one control cycle to both classifiers; a fused output when either has one.

        ``acc_axle_raw`` (Q9.6) and ``acc_body_raw`` (Q5.10) as for
        :meth:`ecu.classifier.pipeline.ClassifierPipeline.push_sample` (None = missing, held
        over short gaps by each classifier); the body's hop is deferred by one cycle when
        the axle ran one in this cycle.
        """
        oa = self.axle.push_sample(acc_axle_raw, speed_uq8_8)
        ob = self.body.push_sample(acc_body_raw, speed_uq8_8, defer_hop=self.axle.hop_ran)
        if oa is None and ob is None:
            return None
        bits = 0
        if oa is not None:
            self._last_axle = oa
            bits |= oa.fault_bits
        if ob is not None:
            self._last_body = ob
            bits |= ob.fault_bits
        if oa is not None and oa.road_change:
            # the body window holds the old road: refill it, and leave it out meanwhile
            self.body.forget_segments(self.axle.config.change_keep_segments)
            self._last_body = None
        return self._fuse(bits)

    def _sources(self) -> tuple[str, tuple[ClassifierOutput, ...]]:
        """Which estimates the fused output uses (rules 1-4), counted in ``used_counts``."""
        a, b = self._last_axle, self._last_body
        a_ok = a is not None and a.valid
        b_ok = b is not None and b.valid and not b.provisional
        a_clipped = a_ok and a.clipped_permille > self.config.clip_max_permille
        apart = a_ok and b_ok and abs(a.log_gd_q10 - b.log_gd_q10) > self.config.disagree_max_q10
        if a_ok and b_ok and not a_clipped and not apart:
            used, src = "both", (a, b)
        elif a_ok and b_ok and apart and not a_clipped:
            used, src = "axle", (a,)
            self.used_counts["apart"] += 1
        elif b_ok:
            used, src = "body", (b,)
        elif a_ok:
            used, src = "axle", (a,)
        else:
            used, src = "none", ()
        self.used_counts[used] += 1
        self.used_counts["axle_clipped"] += int(a_clipped)
        self.last_used = used
        return used, src

    def _fuse(self, bits: int) -> ClassifierOutput:
        a, b = self._last_axle, self._last_body
        used, src = self._sources()
        if not src:
            if all(o is None or o.level == LEVEL_UNKNOWN for o in (a, b)):
                self._confirm = NO_CONFIRM
            n_seg = max((o.n_segments for o in (a, b) if o is not None), default=0)
            return self._kernels.output_type(
                level=self._confirm[0], error_q6=ERROR_Q6_NONE, log_gd_q10=LOG_GD_Q10_NONE,
                first_pass_level=LEVEL_UNKNOWN, sensor=USED_BOTH, valid=False, fault_bits=bits,
                n_segments=n_seg, band=a.band if a is not None else -1)
        fit: Fit = self._kernels.fuse(src)
        hops = 1 if any(o.provisional for o in src) else self._hops
        self._confirm = confirm_fit(self._confirm, fit, self._margin_q6, hops, self._hops_weak)
        lead = src[0]
        return self._kernels.output_type(
            level=self._confirm[0], error_q6=fit.error_q6, log_gd_q10=fit.log_gd_q10,
            first_pass_level=fit.level, sensor=_USED_CODES[used], valid=True, fault_bits=bits & ~FAULT_FILLING,
            raw_level=fit.level, n_segments=lead.n_segments, band=lead.band,
            road_change=a is not None and a.road_change, provisional=any(o.provisional for o in src),
            held_permille=max(o.held_permille for o in src),
            clipped_permille=a.clipped_permille if a is not None and a.valid else 0, **fit.output_extras())

    # ------------------------------------------------------------------ views
    def last_window(self):
        """The axle classifier's :class:`ecu.classifier.types.WindowDetail` (None if none)."""
        return self.axle.last_window()

    @property
    def hold(self):
        """The axle classifier's gap hold (counters for diagnostics)."""
        return self.axle.hold
