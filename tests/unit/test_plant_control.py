"""Reference controllers: passivity of the control laws, saturation, array vs float law."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.damper import cdc_force_n
from plant.errors import ParameterError
from plant.model import CaseParams
from plant.params import NOMINAL
from plant.reference_control import HybridController, PassiveController, hybrid_force_n

CP = CaseParams.from_params(NOMINAL)
UNDERFLOW_POWER_W = 1e-300
vel = st.floats(-3.0, 3.0)


def _state(v3, w, v1, v2):
    return np.array([[0.0, 0.0, 0.0, 0.0, v3, w, v1, v2]])


@settings(max_examples=400, deadline=None)
@given(v3=vel, w=vel, v1=vel, v2=vel, beta=st.floats(0.0, 1.0))
def test_hybrid_law_is_passive_and_in_range(v3, w, v1, v2, beta):
    ctrl = HybridController(beta)
    x = _state(v3, w, v1, v2)
    f1, f2 = ctrl.desired_forces_n(x, CP)
    dv1 = v3 + 1.44 * w - v1
    dv2 = v3 - 0.96 * w - v2
    # The request is dissipative: a semi-active damper can make it (up to saturation).
    # UNDERFLOW_POWER_W allows the sign test v*V of the law to underflow to 0 for
    # denormal velocities, where the "wrong-signed" force is itself ~1e-320 N.
    assert f1[0] * dv1 >= -UNDERFLOW_POWER_W and f2[0] * dv2 >= -UNDERFLOW_POWER_W
    i1, i2 = ctrl.currents_a(x, CP)
    assert 0.3 <= i1[0] <= 1.6 and 0.3 <= i2[0] <= 1.6
    # The damper then dissipates too.
    assert float(cdc_force_n(i1[0], dv1, NOMINAL.damper)) * dv1 >= 0.0
    # The float law gives the same currents.
    s1, s2 = ctrl.scalar_law(NOMINAL)(tuple(x[0]))
    assert s1 == pytest.approx(i1[0], abs=1e-12) and s2 == pytest.approx(i2[0], abs=1e-12)


def test_skyhook_and_groundhook_branches():
    # Body corner moving up faster than the wheel: skyhook gives c_sky*v_corner.
    assert float(hybrid_force_n(0.5, 0.2, 1.0, 3000, 3000, 300)) == pytest.approx(1500.0)
    # Body corner up but suspension compressing: skyhook asks for the minimum damping.
    assert float(hybrid_force_n(0.2, 0.5, 1.0, 3000, 3000, 300)) == pytest.approx(300 * -0.3)
    # Groundhook: wheel moving down while extending: -c_grd*v_wheel.
    assert float(hybrid_force_n(0.1, -0.2, 0.0, 3000, 3000, 300)) == pytest.approx(600.0)
    assert float(hybrid_force_n(0.5, 0.2, 0.0, 3000, 3000, 300)) == pytest.approx(300 * 0.3)
    # The weighting is linear.
    assert float(hybrid_force_n(0.5, 0.2, 0.4, 3000, 3000, 300)) == pytest.approx(0.4 * 1500 + 0.6 * 90)


def test_soft_request_saturates_at_the_soft_end():
    # c_min*V is below what the damper can do at any current (docs/model.md#force-map).
    i1, _ = HybridController(1.0).currents_a(_state(0.2, 0.0, 0.5, 0.0), CP)
    assert i1[0] == 1.6


def test_per_case_beta():
    cp = CaseParams.from_params(NOMINAL, 3)
    x = np.repeat(_state(0.3, 0.1, -0.4, 0.2), 3, axis=0)
    ctrl = HybridController(np.array([0.0, 0.5, 1.0]))
    f1, _ = ctrl.desired_forces_n(x, cp)
    for k, beta in enumerate((0.0, 0.5, 1.0)):
        assert f1[k] == pytest.approx(HybridController(beta).desired_forces_n(x[:1], CP)[0][0])
    with pytest.raises(ParameterError, match="beta has 3 values for 2 cases"):
        ctrl.currents_a(x[:2], CaseParams.from_params(NOMINAL, 2))
    law = ctrl.scalar_law(NOMINAL, case=2)
    assert law(tuple(x[0])) == pytest.approx(tuple(float(a[2]) for a in ctrl.currents_a(x, cp)))


def test_passive_controller_holds_and_clips():
    i1, i2 = PassiveController().currents_a(np.zeros((2, 8)), CaseParams.from_params(NOMINAL, 2))
    np.testing.assert_array_equal(i1, [0.95, 0.95])
    np.testing.assert_array_equal(i2, [0.95, 0.95])
    assert PassiveController(2.4).scalar_law(NOMINAL)((0.0,) * 8) == (1.6, 1.6)


@pytest.mark.parametrize("kwargs, name", [
    ({"beta": 1.2}, "beta"), ({"beta": float("nan")}, "beta"), ({"beta": [[0.1]]}, "beta"),
    ({"c_sky_nspm": -1.0}, "c_sky_nspm"), ({"c_grd_nspm": float("inf")}, "c_grd_nspm"),
    ({"c_min_nspm": "300"}, "c_min_nspm"),
])
def test_controller_validation_names_the_field(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        HybridController(**kwargs)
    with pytest.raises(ParameterError, match="current_a"):
        PassiveController(float("nan"))
