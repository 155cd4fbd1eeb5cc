"""The plant's compiled cycle (plant.kernels.halfcar) against the pure path, bit for bit.

Random states over every branch of the closures (damper rebound / compression / at rest,
both stops in their quadratic and linear parts, a tyre off the road, bilateral and
unilateral), every vehicle of the uncertainty grid with and without stops, valve lags and
steps per cycle; a state that goes non-finite raises the pure path's error; and the choice
of path (auto, pure, compiled, numba missing).
"""

from __future__ import annotations

import dataclasses
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.app.integration import CompiledIntegrator, PureIntegrator
from plant.app.valve import ValveLag
from plant.errors import KernelError, ParameterError, SimulationError
from plant.kernels import resolve_kernels
from plant.params import NO_STOPS, NOMINAL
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
