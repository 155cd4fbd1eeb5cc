"""The plant's compiled cycle (plant.kernels.halfcar) and sensor frames (plant.kernels.frames)
against the pure path, bit for bit.

Random states over every branch of the closures (damper rebound / compression / at rest,
both stops in their quadratic and linear parts, a tyre off the road, bilateral and
unilateral), every vehicle of the uncertainty grid with and without stops, valve lags and
steps per cycle; a state that goes non-finite raises the pure path's error; the sensor
frames' bytes, saturations, counters and clamp counts; and the choice of path (auto, pure,
compiled, numba missing).
"""

from __future__ import annotations

import dataclasses
import math
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.app.integration import CompiledIntegrator, PureIntegrator
from plant.app.sensor_channels import SensorChannels
from plant.app.valve import ValveLag
from plant.errors import KernelError, ParameterError, SimulationError
from plant.kernels import resolve_kernels
from plant.params import NO_STOPS, NOMINAL
from plant.simulate import PlantSample
from plant.uncertainty import paper_grid

pytest.importorskip("numba")

DT_S = 1e-3


def _vehicles():
    seen = []
    for base in (NOMINAL, NO_STOPS):
        for case in paper_grid(sensors=("axle",), base=base):
            if case.params not in seen:
                seen.append(case.params)
        for case in paper_grid(sensors=("axle",), tyre_sign=-1, base=base):
            if case.params not in seen:
                seen.append(case.params)
    out = []
    for p in seen:
        out += [p, dataclasses.replace(p, unilateral_tyre=True)]
    return out + [NOMINAL.with_current_range(0.2, 2.0)]


VEHICLES = _vehicles()


class _Inputs:
    """The fields of CycleInputs an integrator reads, for a chunk starting at cycle ``start``."""

    def __init__(self, q1: np.ndarray, q2: np.ndarray, start: int = 0) -> None:
        self.start = start
        self.q_front_m_array, self.q_rear_m_array = q1, q2
        self.q_front_m, self.q_rear_m = q1.tolist(), q2.tolist()


def _bits(values) -> bytes:
    """Every float of a (nested) result as its IEEE-754 bytes, bools as themselves."""
    out = []
    for v in values:
        if isinstance(v, tuple):
            out.append(_bits(v))
        elif isinstance(v, bool):
            out.append(b"T" if v else b"F")
        else:
            assert type(v) is float, type(v)
            out.append(struct.pack("<d", v))
    return b"|".join(out)


def _random_state(rng: np.random.Generator, p, q1: float, q2: float) -> tuple[float, ...]:
    """A state around the road: deflections up to past the stops' linear parts, some
    velocities exactly equal (a damper at rest), some wheels lifted off."""
    reach = max(p.bump_travel_m, p.rebound_travel_m) + 3.0 * p.stop_onset_m if p.has_stops else 0.15
    y1 = q1 + rng.uniform(-0.03, 0.03)
    y2 = q2 + rng.uniform(-0.03, 0.03)
    if rng.random() < 0.2:  # off the road: the tyre force beyond the static load
        y1 = q1 + rng.uniform(1.0, 3.0) * p.static_tyre_load_front_n / p.kt_npm
    if rng.random() < 0.2:
        y2 = q2 + rng.uniform(1.0, 3.0) * p.static_tyre_load_rear_n / p.kt_npm
    d1, d2 = rng.uniform(-reach, reach, 2)
    lsum = p.l1_m + p.l2_m
    # y3 + l1*th = y1 + d1 and y3 - l2*th = y2 + d2
    th = (y1 + d1 - y2 - d2) / lsum
    y3 = y1 + d1 - p.l1_m * th
    v = rng.normal(0.0, 1.5, 4)
    if rng.random() < 0.15:  # both dampers at rest: u1 = u2 = 0 exactly
        v[:] = 0.0
    return (float(y3), float(th), float(y1), float(y2), *map(float, v))


def _pair(p, spc: int, tau_s: float):
    lag = ValveLag.design(tau_s, DT_S)
    return PureIntegrator(p, DT_S, spc, lag), CompiledIntegrator(p, DT_S, spc, lag)


@pytest.mark.parametrize("spc, tau_s", [(2, 0.006), (1, 0.0), (3, 0.002)])
def test_compiled_cycle_is_the_pure_cycle_bit_for_bit(spc, tau_s):
    rng = np.random.default_rng(16 + spc)
    branches = set()
    for p in VEHICLES:
        pure, comp = _pair(p, spc, tau_s)
        d = p.damper
        for _ in range(60 if p is VEHICLES[0] else 25):
            q = rng.uniform(-0.08, 0.08, (2, 2 * spc + 1)) + rng.uniform(-0.5, 0.5)  # two cycles' road
            k = int(rng.integers(0, 1000))
            inputs = _Inputs(q[0], q[1], start=k)
            x = _random_state(rng, p, float(q[0, 0]), float(q[1, 0]))
            held = tuple(float(v) for v in rng.uniform(d.i_min_a, d.i_max_a, 2))
            for integ in (pure, comp):
                integ.restore(x, k * spc, (float(q[0, 0]), float(q[1, 0])), held)
            cf, cr, i_f, i_r = (float(v) for v in rng.uniform(d.i_min_a, d.i_max_a, 4))
            want = pure.cycle(inputs, k, cf, cr, i_f, i_r)
            got = comp.cycle(inputs, k, cf, cr, i_f, i_r)
            assert _bits(got) == _bits(want), (p, x, q, cf, cr, i_f, i_r)
            assert pure.plant.state == want[2].state  # the pure plant advanced, the arrays did too
            s = want[2]
            branches.update({("stop", s.on_stop_front or s.on_stop_rear), ("lift", s.lift_off_front),
                             ("uni", p.unilateral_tyre and s.lift_off_rear)})
            # the next cycle from the compiled path's own state
            if rng.random() < 0.3:
                assert _bits(comp.cycle(inputs, k + 1, cf, cr, got[0], got[1])) == \
                    _bits(pure.cycle(inputs, k + 1, cf, cr, want[0], want[1]))
    assert branches >= {("stop", True), ("stop", False), ("lift", True), ("lift", False), ("uni", True)}


_PAIRS = [_pair(p, 2, 0.006) for p in VEHICLES]


@settings(max_examples=150, deadline=None)
@given(x=st.tuples(*[st.floats(-0.3, 0.3)] * 4, *[st.floats(-20.0, 20.0)] * 4),
       q=st.lists(st.floats(-0.3, 0.3), min_size=6, max_size=6),
       cur=st.tuples(*[st.floats(0.0, 2.5)] * 4), which=st.sampled_from(range(len(VEHICLES))))
def test_compiled_cycle_matches_on_any_state(x, q, cur, which):
    p = VEHICLES[which]
    d = p.damper
    cf, cr, i_f, i_r = (min(max(c, d.i_min_a), d.i_max_a) for c in cur)
    pure, comp = _PAIRS[which]
    inputs = _Inputs(np.array(q[:3]), np.array(q[3:]))
    for integ in (pure, comp):
        integ.restore(x, 0, (q[0], q[3]), (cf, cr))
    try:
        want = pure.cycle(inputs, 0, cf, cr, i_f, i_r)
    except SimulationError as exc:
        with pytest.raises(SimulationError) as got:
            comp.cycle(inputs, 0, cf, cr, i_f, i_r)
        assert str(got.value) == str(exc)
        return
    assert _bits(comp.cycle(inputs, 0, cf, cr, i_f, i_r)) == _bits(want)


def test_a_state_that_goes_non_finite_raises_the_pure_error_and_keeps_the_state():
    pure, comp = _pair(NOMINAL, 2, 0.006)
    x = (1e200, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    inputs = _Inputs(np.zeros(3), np.zeros(3), start=10)
    for integ in (pure, comp):
        integ.restore(x, 20, (0.0, 0.0), (1.0, 1.0))
    with pytest.raises(SimulationError) as want:
        pure.cycle(inputs, 10, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(SimulationError) as got:
        comp.cycle(inputs, 10, 1.0, 1.0, 1.0, 1.0)
    assert str(got.value) == str(want.value)
    assert "t=0.0210 s (step 21)" in str(got.value)


def test_reset_gives_the_same_sample_and_the_same_first_cycles():
    p = VEHICLES[3]
    pure, comp = _pair(p, 2, 0.006)
    q = np.linspace(0.0, 0.02, 21)
    inputs = _Inputs(q, q[::-1].copy())
    assert _bits(comp.reset(0.0, 0.02)) == _bits(pure.reset(0.0, 0.02))
    from plant.kernels import halfcar

    s = pure.plant.sample()  # the compiled array holds the reset's sample too (the first frames read it)
    assert _bits(tuple(float(comp.out[i]) for i in (halfcar.OUT_A3, halfcar.OUT_A1, halfcar.OUT_ABF, halfcar.OUT_D1))) \
        == _bits((s.acc_y3_mps2, s.acc_y1_mps2, s.acc_body_front_mps2, s.d1_m))
    a = b = (p.damper.i_max_a, p.damper.i_max_a)
    for k in range(10):
        wa = pure.cycle(inputs, k, 0.4, 1.7, *a)
        wb = comp.cycle(inputs, k, 0.4, 1.7, *b)
        assert _bits(wb) == _bits(wa)
        a, b = wa[:2], wb[:2]


def test_kernels_choice():
    assert resolve_kernels("pure") == "pure"
    assert resolve_kernels("compiled") == "compiled"
    assert resolve_kernels("auto") == "compiled"  # numba imports here
    with pytest.raises(ParameterError, match="kernels must be one of auto, pure, compiled, got 'fast'"):
        resolve_kernels("fast")


def test_compiled_without_numba_is_a_clear_error_and_auto_falls_back(monkeypatch):
    from plant.app import PlantApp
    from plant.scenario import load_default_scenario, vehicle_params_for, with_overrides

    monkeypatch.setitem(sys.modules, "numba", None)  # `import numba` now raises ImportError
    sc = with_overrides(load_default_scenario(), duration_s=0.1)
    with pytest.raises(KernelError, match=r"kernels 'compiled' needs numba.*pip install 'cdc-sil\[fast\]'"):
        PlantApp(sc, vehicle_params_for(sc), kernels="compiled")
    assert resolve_kernels("auto") == "pure"
    assert PlantApp(sc, vehicle_params_for(sc)).kernels == "pure"


def test_the_pure_path_does_not_import_numba():
    code = ("import sys\n"
            "from plant.app import PlantApp\n"
            "from plant.scenario import load_default_scenario, vehicle_params_for, with_overrides\n"
            "sc = with_overrides(load_default_scenario(), duration_s=0.1)\n"
            "app = PlantApp(sc, vehicle_params_for(sc), kernels='pure')\n"
            "app.begin_cycle(); app.integrate()\n"
            "assert app.kernels == 'pure' and 'numba' not in sys.modules, sorted(sys.modules)\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# -- the sensor frames ---------------------------------------------------------------------------

class _Channels:
    """SensorChannels' interface with chosen channels (e.g. counts past the codec's range)."""

    def __init__(self, channels) -> None:
        self.channels = self._channels = tuple(channels)

    raw = SensorChannels.raw


def _frames_pair(channels):
    from dbc.codec import RawCodec
    from plant.app.frames_out import FrameBuilder
    from plant.app.sensor_frames import CompiledSensorFrames
    from plant.kernels import halfcar

    pure_codec, fast_codec = RawCodec(), RawCodec()
    out = np.zeros(halfcar.N_OUT)
    return (FrameBuilder(pure_codec), pure_codec), (CompiledSensorFrames(fast_codec, _Channels(channels), out),
                                                    fast_codec, out)


def _sample_in(out: np.ndarray, acc) -> PlantSample:
    from plant.kernels import halfcar

    a1, a2, abf, abr, a3 = acc
    out[[halfcar.OUT_A1, halfcar.OUT_A2, halfcar.OUT_ABF, halfcar.OUT_ABR, halfcar.OUT_A3]] = acc
    return PlantSample(0.0, (0.0,) * 8, a3, 0.0, a1, a2, abf, abr, 0.0, 0.0, 0.0, 0.0, False, False)


@pytest.mark.parametrize("sigma, scale", [(0.05, 3.0), (0.2, 60.0), (0.0, 1e5)])
def test_compiled_sensor_frames_are_the_pure_bytes(sigma, scale):
    from plant.scenario.parts import ChannelNoise, SensorNoiseSpec

    noise = {n: ChannelNoise(sigma_mps2=sigma, bias_mps2=0.01 * i) for i, n in enumerate(
        ("front_axle", "rear_axle", "body_front", "body_rear", "body_com"))}
    sensors = SensorChannels(SensorNoiseSpec(**noise))
    (builder, _), (fast, _, out) = _frames_pair(sensors.channels)
    rng = np.random.default_rng(int(scale))
    xi = rng.standard_normal((300, 5))
    xi_list = xi.tolist()
    for n in range(300):  # the counters wrap 14 -> 0 many times; the cycle counter wraps at 2**16
        k = int(rng.integers(0, 200_000))
        acc = rng.normal(0.0, scale, 5)
        acc[rng.random(5) < 0.1] = 0.0
        s = _sample_in(out, acc)
        want = builder.sensor_frames(k, sensors.raw(s, xi_list[n]))
        assert fast.frames(k, s, xi, xi_list, n) == want, (k, acc)
    fast.reset()
    builder.reset()
    s = _sample_in(out, np.full(5, 0.5))
    assert fast.frames(3, s, xi, xi_list, 0) == builder.sensor_frames(3, sensors.raw(s, xi_list[0]))


def test_compiled_sensor_frames_count_the_codec_clamps_and_raise_on_nan():
    wide = [(0.0, 0.0, 0.0009765625, -40000, 40000)] * 5  # counts past the signals' +-32767
    (builder, pure_codec), (fast, fast_codec, out) = _frames_pair(wide)
    xi = np.zeros((1, 5))
    for acc in ([35.0, -0.5, 33.0, -36.0, 1.0], [0.1, 0.2, -31.999, 40.0, -40.0]):
        s = _sample_in(out, np.array(acc))
        want = builder.sensor_frames(7, _Channels(wide).raw(s, [0.0] * 5))
        assert fast.frames(7, s, xi, xi.tolist(), 0) == want
    assert fast_codec.clamps.as_dict() == pure_codec.clamps.as_dict() != {}
    s = _sample_in(out, np.array([0.0, math.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError) as want:
        _Channels(wide).raw(s, [0.0] * 5)
    with pytest.raises(ValueError) as got:
        fast.frames(8, s, xi, xi.tolist(), 0)
    assert str(got.value) == str(want.value)


def test_the_plant_node_says_compiled_needs_numba_in_one_line(tmp_path):
    import os

    (tmp_path / "numba.py").write_text("raise ImportError('numba hidden by the test')\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "plant", "--kernels", "compiled", "--duration-s", "0.1",
                        "-i", "virtual", "-c", "kernels-test"], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "python -m plant: error: kernels 'compiled' needs numba, which does not import here: "
        "pip install 'cdc-sil[fast]', or use kernels 'auto' or 'pure'"]


def test_compiled_sensor_frames_refuse_count_limits_an_int64_kernel_could_not_hold():
    with pytest.raises(ParameterError, match="within"):
        _frames_pair([(0.0, 0.0, 1e-12, -2**40, 2**40)] * 5)


def test_the_compiled_code_has_no_fused_multiply_add_and_no_fast_math(tmp_path):
    # a fresh compile (an empty cache: code loaded from numba's cache has no assembly to show)
    import os

    code = ("import re\n"
            "from plant.kernels import frames, halfcar\n"
            "from plant.app.integration import CompiledIntegrator\n"
            "from plant.app.valve import ValveLag\n"
            "from plant.params import NOMINAL\n"
            "CompiledIntegrator(NOMINAL, 1e-3, 2, ValveLag.design(0.006, 1e-3))\n"
            "import numpy as np\n"
            "out = np.zeros(halfcar.N_OUT)\n"
            "frames.sensor_frames(np.ones((5, 5)), out, np.zeros((1, 5)), 0, 0, np.zeros(31, np.int64),\n"
            "                     np.zeros(2, np.int64), frames.crc8_table(), np.zeros(16, np.uint8))\n"
            "for f in (halfcar.cycle, halfcar.sample, frames.sensor_frames):\n"
            "    (asm,), (ir,) = f.inspect_asm().values(), f.inspect_llvm().values()\n"
            "    assert not re.findall(r'\\bv?f?n?m(?:add|sub)\\d{3}[sp]d', asm), f\n"
            "    assert 'llvm.fma' not in ir and 'fmuladd' not in ir, f\n"
            "    assert not re.findall(r'f(?:mul|add|sub|div) (?:fast|contract|reassoc|afn|nnan|ninf|nsz|arcp)', ir), f\n"
            "assert halfcar.cycle.inspect_asm().popitem()[1].count('expm1') >= 4  # libm's, called\n")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=300)
