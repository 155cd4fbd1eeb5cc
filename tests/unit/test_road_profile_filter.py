"""The road's one-pole recursion is scipy's lfilter bit for bit (the road is the plant's truth)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import scipy.signal

from plant.road.profile import one_pole


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.999, 0.99999999, -0.3, 1.0])
def test_one_pole_is_lfilter_bit_for_bit(phi) -> None:
    rng = np.random.default_rng(7)
    for drive in (rng.standard_normal(5000) * 1e-3, rng.standard_normal(7) * 1e5,
                  np.array([0.0, -0.0, 1e-300, -1e-300, 1e300, 3.0]), np.zeros(3)):
        want = scipy.signal.lfilter([1.0], [1.0, -phi], drive)
        got = one_pole(drive, phi)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert got.tobytes() == want.tobytes()


def test_an_empty_drive_gives_an_empty_profile() -> None:
    assert one_pole(np.zeros(0), 0.9).shape == (0,)


def test_a_plant_start_does_not_import_scipy_signal() -> None:
    code = ("import sys\nfrom plant.app import PlantApp\nfrom plant.scenario import load_default_scenario, "
            "vehicle_params_for, with_overrides\nsc = with_overrides(load_default_scenario(), duration_s=0.1)\n"
            "app = PlantApp(sc, vehicle_params_for(sc), kernels='pure')\napp.begin_cycle(); app.integrate()\n"
            "assert 'scipy.signal' not in sys.modules, 'scipy.signal imported'\n")
    r = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
