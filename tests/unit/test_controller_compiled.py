"""The compiled controller (:mod:`ecu.controller_compiled`) against the pure reference
(:class:`ecu.controller.HybridControllerQ`): the same outputs, velocities and modes, cycle by
cycle, on random inputs over the whole int16 range, at the rails (saturated velocities and
forces), through every failsafe path, and for configurations at the ends of their ranges.
And the kernel choice: ``compiled`` without numba is a clear error, ``auto`` falls back."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.config import LEVEL_UNKNOWN, EcuConfig
from ecu.controller import ControlMode, HybridControllerQ, SensorSampleQ
from ecu.errors import ConfigError
from ecu.fixed_point import INT32_MAX, INT32_MIN
from ecu.kernels import KernelsError, resolve_for, resolve_kernels

pytest.importorskip("numba")
from ecu.controller_compiled import HybridControllerCompiled  # noqa: E402

CFG = EcuConfig()
CYCLE = CFG.cycle_ns
I16 = st.integers(-(1 << 15), (1 << 15) - 1)
SAMPLE = st.one_of(st.none(), st.builds(SensorSampleQ, I16, I16, I16, I16))
#: level codes: the 8 levels, unknown, and other codes (unknown too)
LEVEL = st.one_of(st.integers(0, 7), st.just(LEVEL_UNKNOWN), st.integers(-3, 40))
#: configurations at the ends of the ranges the law and the failsafe use
CONFIGS = [
    CFG,
    dataclasses.replace(CFG, velocity_dc_block_hz=0.0, hold_beta_on_unknown=False, beta_unknown=1.0),
    dataclasses.replace(CFG, c_sky_nspm=65535, c_grd_nspm=65535, c_min_nspm=65535, slew_ma_per_cycle=2500,
                        current_min_ma=0, failsafe_current_ma=0, failsafe_hold_ns=0, recover_cycles=1),
    dataclasses.replace(CFG, c_sky_nspm=0, c_grd_nspm=0, c_min_nspm=0, damper_deadband_mps=0.0,
                        velocity_corner_hz=0.01, failsafe_ramp_ma_per_cycle=2500, beta_by_level=(0.0,) * 8),
    dataclasses.replace(CFG, damper_deadband_mps=0.5, velocity_corner_hz=2.0, velocity_dc_block_hz=2.0,
                        cycle_ns=100_000, failsafe_hold_ns=10_000_000_000, recover_cycles=100_000),
]


def _lockstep(cfg: EcuConfig, steps) -> list:
    """Both controllers over ``(t_ns, sample, level)`` steps; every output compared."""
    pure, comp = HybridControllerQ(cfg), HybridControllerCompiled(cfg)
    outs = []
    for k, (t_ns, sample, level) in enumerate(steps):
        a = pure.step(t_ns, sample, level)
        b = comp.step(t_ns, sample, level)
        assert a == b, (k, a, b)
        assert pure.mode is comp.mode
        outs.append(a)
    return outs


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(range(len(CONFIGS))),
       st.lists(st.tuples(SAMPLE, LEVEL, st.integers(1, 40)), min_size=1, max_size=300))
def test_random_sequences_are_bit_identical(ci: int, seq) -> None:
    cfg = CONFIGS[ci]
    t, steps = 0, []
    for sample, level, dt_cycles in seq:
        t += dt_cycles * cfg.cycle_ns // 4  # some steps within the hold time, some beyond it
        steps.append((t, sample, level))
    _lockstep(cfg, steps)


@pytest.mark.parametrize("cfg", CONFIGS, ids=range(len(CONFIGS)))
def test_rails_saturate_identically(cfg: EcuConfig) -> None:
    """Full-scale inputs for long enough to saturate the velocities and forces (int32
    rails reached: the int64 intermediates at their largest), with losses in between."""
    rng = np.random.default_rng(7)
    rails = (-(1 << 15), (1 << 15) - 1)
    steps, t = [], 0
    for k in range(6000):
        t += cfg.cycle_ns
        if 2000 <= k < 2100 or 4000 <= k < 4003:
            steps.append((t, None, 2))
            continue
        phase = (k // 700) % 4
        if phase == 0:    # constant at one rail: the integrators run into int32 saturation
            s = SensorSampleQ(rails[1], rails[0], rails[1], rails[0])
        elif phase == 1:  # full-scale alternation: the DC blockers' largest steps
            r = rails[k % 2]
            s = SensorSampleQ(r, -r - 1, -r - 1, r)
        else:
            s = SensorSampleQ(*(int(rng.choice(rails)) for _ in range(4)))
        steps.append((t, s, int(rng.integers(0, 9))))
    outs = _lockstep(cfg, steps)
    vel = [x for o in outs if o.velocities is not None for x in (o.velocities.vb_front, o.velocities.vw_rear,
                                                                  o.velocities.vd_front, o.velocities.vd_rear)]
    if cfg.velocity_dc_block_hz == 0.0 or cfg.velocity_corner_hz <= 0.2:
        assert INT32_MAX in vel or INT32_MIN in vel  # the rails were reached


def test_every_failsafe_path_is_bit_identical() -> None:
    cfg = dataclasses.replace(CFG, failsafe_hold_ns=10 * CYCLE, failsafe_ramp_ma_per_cycle=50, recover_cycles=20)
    s = SensorSampleQ(900, -700, 300, 100)
    plan = [None] * 30 + [s] * 40 + [None] * 5 + [s] * 3 + [None] * 60 + [s] * 10 + [None] * 3 + [s] * 40
    outs = _lockstep(cfg, [(k * CYCLE, x, 3 if k % 50 < 40 else LEVEL_UNKNOWN) for k, x in enumerate(plan)])
    assert {o.mode for o in outs} == set(ControlMode)


def test_reset_schedule_and_memory_match_the_pure_class() -> None:
    pure, comp = HybridControllerQ(CFG), HybridControllerCompiled(CFG)
    assert comp.schedule.beta_q15(LEVEL_UNKNOWN) == pure.schedule.beta_q15(LEVEL_UNKNOWN)
    for c in (pure, comp):
        for k in range(30):
            c.step(k * CYCLE, SensorSampleQ(300, 200, 100, -50), 6)
    for level in (LEVEL_UNKNOWN, 2, 99, LEVEL_UNKNOWN):
        assert comp.schedule.beta_q15(level) == pure.schedule.beta_q15(level)
    pure.reset()
    comp.reset()
    assert comp.mode is ControlMode.STARTUP
    _lockstep(CFG, [(k * CYCLE, SensorSampleQ(300, 200, 100, -50), LEVEL_UNKNOWN) for k in range(20)])
    assert comp.memory_bytes() == pure.memory_bytes()
    o = comp.step(0, SensorSampleQ(1000, -1000, 200, -200), 3)
    assert all(type(x) is int for x in (o.i_front_ma, o.i_rear_ma, o.beta_q15, o.velocities.vd_front))
    assert type(o.current_limited) is bool and type(o.level_unknown) is bool


def test_inputs_outside_int16_are_refused_not_wrapped() -> None:
    comp = HybridControllerCompiled(CFG)
    with pytest.raises(ValueError, match="int16"):
        comp.step(0, SensorSampleQ(1 << 15, 0, 0, 0), 2)
    assert comp.mode is ControlMode.STARTUP  # nothing changed


def test_damper_constants_beyond_the_int64_bounds() -> None:
    wild = dataclasses.replace(CFG, damper_b0p=1e9)  # rate_q24 far beyond 2^31
    with pytest.raises(ConfigError, match="int64 bounds"):
        HybridControllerCompiled(wild)
    assert resolve_for("auto", wild) == "pure"
    assert resolve_for("auto", CFG) == "compiled"
    with pytest.raises(ConfigError):
        from ecu.app import EcuApp

        EcuApp(wild, classifier=_NoClassifier(), kernels="compiled")


class _NoClassifier:
    config = None

    def push_sample(self, acc_raw, speed):
        return None

    def push_samples(self, a, b, speed):
        return None

    def reset(self) -> None:
        pass


def test_compiled_without_numba_is_a_clear_error(monkeypatch) -> None:
    from ecu.__main__ import build_app
    from ecu.app import EcuApp

    monkeypatch.setitem(sys.modules, "numba", None)  # import numba raises ImportError
    assert resolve_kernels("auto") == "pure"
    assert resolve_kernels("pure") == "pure"
    with pytest.raises(KernelsError, match="needs numba.*pip install 'cdc-sil\\[fast\\]'"):
        resolve_kernels("compiled")
    with pytest.raises(KernelsError):
        EcuApp(CFG, classifier=_NoClassifier(), kernels="compiled")
    assert EcuApp(CFG, classifier=_NoClassifier()).kernels == "pure"
    from argparse import Namespace

    with pytest.raises(KernelsError):
        build_app(Namespace(config=None, tables=None, secoc_key=None, kernels="compiled"))
    with pytest.raises(KernelsError, match="one of"):
        resolve_kernels("fast")


def test_pure_kernels_never_import_numba() -> None:
    code = ("import sys\nfrom argparse import Namespace\nfrom ecu.__main__ import build_app\n"
            "app = build_app(Namespace(config=None, tables=None, secoc_key=None, kernels='pure'))\n"
            "assert app.kernels == 'pure' and 'numba' not in sys.modules, sorted(sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_the_node_takes_kernels() -> None:
    import argparse

    from ecu.__main__ import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert parser.parse_args([]).kernels == "auto"
    assert parser.parse_args(["--kernels", "pure"]).kernels == "pure"
    with pytest.raises(SystemExit):
        parser.parse_args(["--kernels", "fast"])


def test_the_node_without_numba_says_so_in_one_line() -> None:
    code = ("import sys\nsys.modules['numba'] = None\n"
            "from dbc.link.command import node_main\nfrom ecu.errors import EcuError\n"
            "from ecu.__main__ import DESCRIPTION, add_arguments, run\n"
            "sys.exit(node_main('python -m ecu', DESCRIPTION, add_arguments, run, sys.argv[1:], expected=(EcuError,)))\n")
    r = subprocess.run([sys.executable, "-c", code, "--kernels", "compiled", "--quiet"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs numba" in lines[0], r.stderr
