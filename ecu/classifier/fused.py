"""Sensor fusion of the road classifier (request S5): axle and body estimates combined.

The front-axle estimate of log10 Gd(n0) moves with the tyre stiffness (-20 % tyre: -0.10
decades), the body (centre-of-mass) estimate with the body mass (+30 %: -0.10..-0.15
decades), nearly independently, so their mean cancels much of both
(``cdc-sil study accuracy``: nominal 97.4 % axle / 99.4 % body / 100 % mean; reasonable
uncertainty 92.1 / 95.5 / 97.7 %). :class:`FusedClassifier` runs both classifiers (axle
window 180 m, body 360 m, each with its own calibrated tables) and fuses their latest
outputs whenever either produces one.

Fusion rule (integer on the ECU, ``arithmetic="q"``; the float reference does the same in
float64 on the classifiers' unquantised estimates):

1. a sensor counts when its latest output is valid (it is replaced at each of its hops;
   a halted or filling window makes it invalid);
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
5. the fused line is the ISO-slope line through the fused log10 Gd(n0); its cost against
   class K is the paper's 101-point cost of that line, ``101 * (lg - lg_K)^2`` (an
   ISO-slope line has no slope term), ``lg_K = log10(16e-6 * 4^K)``; level = argmin
   (lowest index on ties) and the same confirmation rule as one classifier
   (:func:`ecu.classifier.config.confirm_level`, margin and hops of the axle configuration).

Work per cycle stays bounded: the body classifier defers a hop that completes in a cycle in
which the axle classifier ran one (``push_sample(..., defer_hop=True)``), so at most one
segment spectrum and one window evaluation run per cycle, and the two classifiers can share
one FFT scratch buffer (``cdc-sil budget`` counts it once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ecu.classifier.config import ClassifierConfig, confirm_level, default_config
from ecu.classifier.rom import GD_A_N0_M3
from ecu.classifier.types import (
    ERROR_Q6_NONE,
    FAULT_FILLING,
    LEVEL_UNKNOWN,
    LOG_GD_Q10_NONE,
    ClassifierOutput,
)
from ecu.errors import ConfigError
from ecu.fixed_point import div_round, rshift_round, sat_uint16

N_LEVELS = 8
GRID_POINTS = 101
#: ECU_Status.SensorUsed codes: the estimate came from the axle only, the body only, both.
USED_AXLE, USED_BODY, USED_BOTH = 0, 1, 2
#: ROM: log10 Gd_K(n0) of the ISO classes A..H in Q10 (rounded half up), int16.
ISO_LOG_GD_Q10 = tuple(int(math.floor((math.log10(GD_A_N0_M3) + k * math.log10(4.0)) * 1024 + 0.5))
                       for k in range(N_LEVELS))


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
    axle, body : RoadClassifierQ or RoadClassifierFloat
        The two classifiers (same kind), built for sensors "axle" and "body".
    clip_max_permille, disagree_max_q10 : int
        See :class:`FusionConfig`.
    arithmetic : str
        "q" (integer rule on ``log_gd_q10``, the ECU) or "float" (the float reference, on
        ``log_gd_f``); default from the classifiers' kind.
    """

    def __init__(self, axle: Any, body: Any, clip_max_permille: int = 20, arithmetic: str | None = None,
                 disagree_max_q10: int = 410) -> None:
        self.config = FusionConfig(axle=axle.config, body=body.config, clip_max_permille=clip_max_permille,
                                   disagree_max_q10=disagree_max_q10)
        self.axle, self.body = axle, body
        if arithmetic is None:
            from ecu.classifier.classifier_float import RoadClassifierFloat

            arithmetic = "float" if isinstance(axle, RoadClassifierFloat) else "q"
        if arithmetic not in ("q", "float"):
            raise ConfigError(f"arithmetic must be 'q' or 'float', got {arithmetic!r}")
        self.arithmetic = arithmetic
        self._margin_q6 = axle.config.confirm_margin_q6
        self._hops = axle.config.confirm_hops
        self.reset()

    def reset(self) -> None:
        """Both classifiers and the fusion state back to power-on."""
        self.axle.reset()
        self.body.reset()
        self._last_axle: ClassifierOutput | None = None
        self._last_body: ClassifierOutput | None = None
        self._confirm = (LEVEL_UNKNOWN, LEVEL_UNKNOWN, 0)
        self.used_counts = {"both": 0, "axle": 0, "body": 0, "none": 0, "axle_clipped": 0, "apart": 0}
        self.last_used: str | None = None

    # ------------------------------------------------------------------ per cycle
    def push_samples(self, acc_axle_raw: int | None, acc_body_raw: int | None,
                     speed_uq8_8: int | None) -> ClassifierOutput | None:
        """Feed one control cycle to both classifiers; a fused output when either has one.

        ``acc_axle_raw`` (Q9.6) and ``acc_body_raw`` (Q5.10) as for
        :meth:`ecu.classifier.classifier_q.RoadClassifierQ.push_sample` (None = missing, held over short
        gaps by each classifier); the body's hop is deferred by one cycle when the axle ran
        one in this cycle.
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
        return self._fuse(bits)

    def _fuse(self, bits: int) -> ClassifierOutput:
        a, b = self._last_axle, self._last_body
        a_ok = a is not None and a.valid
        b_ok = b is not None and b.valid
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
        if not src:
            stopped = all(o is None or o.level == LEVEL_UNKNOWN for o in (a, b))
            if stopped:
                self._confirm = (LEVEL_UNKNOWN, LEVEL_UNKNOWN, 0)
            return self._output_invalid(bits, a, b)
        lg_q10, costs_q6, lg_f, costs_f = self._combine(src)
        # argmin on the unsaturated cost (|e| to the nearest class line): the uint16 costs
        # saturate 1.6 decades from a class line, and an estimate far off every class must
        # still take the nearest one
        raw = min(range(N_LEVELS), key=lambda k: (abs(lg_q10 - ISO_LOG_GD_Q10[k]) if costs_f is None
                                                  else costs_f[k], k))
        cur = self._confirm[0]
        if cur == LEVEL_UNKNOWN:
            gain = 0
        elif costs_f is None:
            gain = costs_q6[cur] - costs_q6[raw]
        else:
            gain = (costs_f[cur] - costs_f[raw]) * 64.0
        self._confirm = confirm_level(self._confirm, raw, gain, self._margin_q6, self._hops)
        code = {"both": USED_BOTH, "body": USED_BODY, "axle": USED_AXLE}[used]
        lead = src[0]
        out = ClassifierOutput(
            level=self._confirm[0], error_q6=costs_q6[raw], log_gd_q10=lg_q10,
            first_pass_level=raw, sensor=code, valid=True, fault_bits=bits & ~FAULT_FILLING,
            raw_level=raw, n_segments=lead.n_segments, band=lead.band,
            held_permille=max(o.held_permille for o in src),
            clipped_permille=a.clipped_permille if a_ok else 0)
        if costs_f is None:
            return out
        from ecu.classifier.classifier_float import ClassifierOutputF

        return ClassifierOutputF(**{**out.__dict__, "error_f": costs_f[raw], "log_gd_f": lg_f,
                                    "slope_f": -2.0, "costs_f": tuple(costs_f)})

    def _combine(self, src: tuple[ClassifierOutput, ...]):
        """Fused log10 Gd(n0) and the 8 ISO costs: (lg_q10, costs_q6, lg_f or None, costs_f or None).

        Integer (``"q"``): ``lg = div_round(sum lg_q10, n)`` (Q10); ``e_K = lg - ISO_K`` (Q10,
        |e| < 2^15); ``cost_K = sat_uint16(rshift_round(101 e_K^2, 14))`` (Q20 -> Q6, int64).
        Float: the same in float64 on ``log_gd_f``, then quantised like the float classifier.
        """
        if self.arithmetic == "q":
            lg = div_round(sum(o.log_gd_q10 for o in src), len(src))
            costs = tuple(sat_uint16(rshift_round(GRID_POINTS * (lg - iso) * (lg - iso), 14))
                          for iso in ISO_LOG_GD_Q10)
            return lg, costs, None, None
        lg_f = sum(float(o.log_gd_f) for o in src) / len(src)
        iso_f = [math.log10(GD_A_N0_M3) + k * math.log10(4.0) for k in range(N_LEVELS)]
        costs_f = [GRID_POINTS * (lg_f - x) ** 2 for x in iso_f]
        lg_q10 = max(-32768, min(32767, int(math.floor(lg_f * 1024.0 + 0.5))))
        costs_q6 = tuple(min(ERROR_Q6_NONE, int(math.floor(c * 64.0 + 0.5))) for c in costs_f)
        return lg_q10, costs_q6, lg_f, costs_f

    def _output_invalid(self, bits: int, a: ClassifierOutput | None, b: ClassifierOutput | None) -> ClassifierOutput:
        n_seg = max((o.n_segments for o in (a, b) if o is not None), default=0)
        out = ClassifierOutput(level=self._confirm[0], error_q6=ERROR_Q6_NONE, log_gd_q10=LOG_GD_Q10_NONE,
                               first_pass_level=LEVEL_UNKNOWN, sensor=USED_BOTH, valid=False, fault_bits=bits,
                               n_segments=n_seg, band=a.band if a is not None else -1)
        if self.arithmetic == "q":
            return out
        from ecu.classifier.classifier_float import ClassifierOutputF

        return ClassifierOutputF(**out.__dict__)

    # ------------------------------------------------------------------ views
    def last_window(self):
        """The axle classifier's :class:`ecu.classifier.types.WindowDetail` (None if none)."""
        return self.axle.last_window()

    @property
    def hold(self):
        """The axle classifier's gap hold (counters for diagnostics)."""
        return self.axle.hold
