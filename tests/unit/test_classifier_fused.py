"""The fusion rule of ecu.classifier.fused on scripted sub-classifier outputs (integer and
float arithmetic), the configuration checks and the hop staggering contract."""

from __future__ import annotations

import math

import pytest

from ecu.classifier.config import default_config
from ecu.classifier.fused import FusedClassifier, FusionConfig
from ecu.classifier.kernels_q import IntegerKernels
from ecu.classifier.rom import ISO_LOG_GD_Q10
from ecu.classifier.types import (
    FAULT_ACC_CLIPPED,
    FAULT_FILLING,
    FAULT_STALE,
    LEVEL_UNKNOWN,
    ClassifierOutput,
    ClassifierOutputF,
)
from ecu.errors import ConfigError


class Scripted:
    """A classifier double that returns scripted outputs and records the defer flags."""

    def __init__(self, sensor: str, hop_every: int | None = None) -> None:
        self.config = default_config(sensor)
        self.kernels = IntegerKernels
        self.script: dict[int, ClassifierOutput] = {}
        self.hop_every = hop_every
        self.reset()

    def reset(self) -> None:
        self.k = -1
        self.defers: list[bool] = []
        self.hop_ran = False

    def push_sample(self, acc, speed, defer_hop=False):
        self.k += 1
        self.defers.append(defer_hop)
        self.hop_ran = self.hop_every is not None and self.k % self.hop_every == 0
        return self.script.get(self.k)

    def last_window(self):
        return None


def _out(lg_dec: float, *, valid=True, clip=0, bits=0, level=2, cls=ClassifierOutput, sensor=0):
    kw = dict(level=level, error_q6=10 if valid else 65535,
              log_gd_q10=int(round(lg_dec * 1024)) if valid else -32768, first_pass_level=level, sensor=sensor,
              valid=valid, fault_bits=bits, raw_level=level, n_segments=5, band=2, clipped_permille=clip)
    if cls is ClassifierOutputF:
        kw["log_gd_f"] = lg_dec if valid else float("nan")
    return cls(**kw)


def _fused(arith="q"):
    a, b = Scripted("axle"), Scripted("body")
    return FusedClassifier(a, b, arithmetic=arith), a, b


LG_C = math.log10(256e-6)


@pytest.mark.parametrize("arith,cls", [("q", ClassifierOutput), ("float", ClassifierOutputF)])
def test_mean_of_both_estimates(arith, cls) -> None:
    f, a, b = _fused(arith)
    a.script[0] = _out(LG_C - 0.15, cls=cls)          # axle reads low (soft tyre) ...
    b.script[1] = _out(LG_C + 0.20, cls=cls, sensor=1)  # ... body high
    o0 = f.push_samples(1, 1, 3556)
    assert o0.valid and o0.sensor == 0 and f.last_used == "axle"
    o1 = f.push_samples(1, 1, 3556)
    assert o1.valid and o1.sensor == 2 and f.last_used == "both"
    assert abs(o1.log_gd - (LG_C + 0.025)) < 2e-3 and o1.raw_level == 2
    # the cost is the 101-point cost of the ISO-slope line through the mean
    assert abs(o1.error - 101 * (0.025 ** 2)) < 0.05


def test_axle_left_out_when_its_window_saturated() -> None:
    f, a, b = _fused()
    a.script[0] = _out(LG_C + 4 * 0.602 - 0.4, clip=60, bits=FAULT_ACC_CLIPPED, level=5)   # F read as E
    b.script[0] = _out(LG_C + 3 * 0.602, level=5, sensor=1)
    o = f.push_samples(1, 1, 3556)
    assert f.last_used == "body" and o.sensor == 1 and o.raw_level == 5 and o.clipped_permille == 60
    assert o.fault_bits & FAULT_ACC_CLIPPED and f.used_counts["axle_clipped"] == 1


def test_one_valid_and_none_valid() -> None:
    f, a, b = _fused()
    a.script[0] = _out(LG_C)
    b.script[0] = _out(0.0, valid=False, bits=FAULT_FILLING, level=LEVEL_UNKNOWN)
    o = f.push_samples(1, 1, 3556)
    assert o.valid and f.last_used == "axle" and not o.fault_bits & FAULT_FILLING and o.level == 2
    a.script[1] = _out(0.0, valid=False, bits=FAULT_FILLING)
    o = f.push_samples(1, 1, 3556)
    assert not o.valid and o.level == 2 and o.fault_bits & FAULT_FILLING   # filling keeps the level
    a.script[2] = _out(0.0, valid=False, bits=FAULT_STALE, level=LEVEL_UNKNOWN)
    b.script[2] = _out(0.0, valid=False, bits=FAULT_STALE, level=LEVEL_UNKNOWN)
    o = f.push_samples(None, None, 3556)
    assert not o.valid and o.level == LEVEL_UNKNOWN and o.fault_bits & FAULT_STALE
    assert f.push_samples(1, 1, 3556) is None


def test_confirmation_rule_applies_to_the_fused_level() -> None:
    f, a, b = _fused()
    step = 0.602
    for k in range(4):
        a.script[k] = _out(LG_C + (step if k else 0.0))
        b.script[k] = _out(LG_C + (step if k else 0.0), sensor=1)
    levels = [f.push_samples(1, 1, 3556).level for _ in range(4)]
    assert levels == [2, 2, 3, 3]      # two winning hops (confirm_hops = 2) before switching


def test_body_hop_deferred_when_the_axle_hopped() -> None:
    a, b = Scripted("axle", hop_every=3), Scripted("body")
    f = FusedClassifier(a, b)
    for _ in range(7):
        f.push_samples(1, 1, 3556)
    assert b.defers == [k % 3 == 0 for k in range(7)]


def test_iso_table_and_config_checks() -> None:
    assert ISO_LOG_GD_Q10[2] == round(math.log10(256e-6) * 1024) and ISO_LOG_GD_Q10[1] - ISO_LOG_GD_Q10[0] in (616, 617)
    with pytest.raises(ConfigError, match="body"):
        FusionConfig(axle=default_config("axle"), body=default_config("axle"))
    with pytest.raises(ConfigError, match="clip_max_permille"):
        FusionConfig(axle=default_config("axle"), body=default_config("body"), clip_max_permille=-1)
    assert FusionConfig(axle=default_config("axle"), body=default_config("body")).sensor == "fused"


@pytest.mark.parametrize("arith,cls", [("q", ClassifierOutput), ("float", ClassifierOutputF)])
def test_an_estimate_far_beyond_every_class_takes_the_nearest(arith, cls) -> None:
    """The uint16 costs saturate ~1.6 decades off a class line: the level must not."""
    for lg, want in ((LG_C + 9.0, 7), (LG_C - 6.0, 0)):
        f, a, b = _fused(arith)
        a.script[0] = _out(lg, cls=cls)
        o = f.push_samples(1, 1, 3556)
        assert o.raw_level == want and o.error_q6 == 65535


def test_estimates_far_apart_use_the_axle_alone() -> None:
    """A road change: the body's 360 m window still holds the old road; the axle is fresher."""
    f, a, b = _fused()
    lg_b = math.log10(64e-6)      # class B under the axle ...
    a.script[0] = _out(lg_b, level=1)
    b.script[0] = _out(lg_b + 1.2, level=3, sensor=1)   # ... class D still in the body window
    o = f.push_samples(1, 1, 3556)
    assert f.last_used == "axle" and o.sensor == 0 and o.raw_level == 1 and f.used_counts["apart"] == 1
    a.script[1] = _out(lg_b, level=1)
    b.script[1] = _out(lg_b + 0.35, level=1, sensor=1)  # caught up within 0.4 decades: averaged
    o = f.push_samples(1, 1, 3556)
    assert f.last_used == "both" and o.raw_level == 1


def test_real_classifiers_give_the_arithmetic_and_share_one_fft() -> None:
    from ecu.classifier.classifiers import RoadClassifierFloat, RoadClassifierQ
    from ecu.classifier.tables import load_transfer_tables

    tables = load_transfer_tables()
    fq = FusedClassifier(RoadClassifierQ(default_config("axle"), tables),
                         RoadClassifierQ(default_config("body"), tables))
    ff = FusedClassifier(RoadClassifierFloat(default_config("axle"), tables),
                         RoadClassifierFloat(default_config("body"), tables))
    assert fq.arithmetic == "q" and ff.arithmetic == "float"
    # one CMSIS rfft instance for both (the staggered hops never use it at once)
    assert fq.axle.kernels._fft is fq.body.kernels._fft
    with pytest.raises(ConfigError, match="arithmetic"):
        FusedClassifier(fq.axle, fq.body, arithmetic="double")


class ForgetfulScripted(Scripted):
    """A scripted classifier that records :meth:`forget_segments` calls."""

    def reset(self) -> None:
        super().reset()
        self.forgot: list[tuple[int, int]] = []

    def forget_segments(self, keep: int) -> None:
        self.forgot.append((self.k, keep))


def test_an_axle_road_change_refills_the_body_and_leaves_it_out_meanwhile() -> None:
    a, b = ForgetfulScripted("axle"), ForgetfulScripted("body")
    f = FusedClassifier(a, b)
    a.script[0] = _out(LG_C)
    b.script[0] = _out(LG_C, sensor=1)
    assert f.push_samples(1, 1, 3556).sensor == 2
    # the axle sees E: a change, a provisional one-segment estimate
    a.script[1] = dataclasses_replace(_out(LG_C + 2 * 0.602, level=2), road_change=True, provisional=True)
    o = f.push_samples(1, 1, 3556)
    assert b.forgot == [(1, a.config.change_keep_segments)] and o.road_change and o.provisional
    assert f.last_used == "axle" and o.level == 4          # provisional: one hop by the margin
    # a provisional body estimate does not count; a full one does again
    b.script[2] = dataclasses_replace(_out(LG_C + 1.5 * 0.602, sensor=1), provisional=True)
    f.push_samples(1, 1, 3556)
    assert f.last_used == "axle"
    b.script[3] = _out(LG_C + 2 * 0.602, sensor=1)
    f.push_samples(1, 1, 3556)
    assert f.last_used == "both"


def dataclasses_replace(o, **kw):
    import dataclasses

    return dataclasses.replace(o, **kw)
