"""The classifier's shipped scipy designs (ecu/data/classifier_design.json) are scipy's, and an
ECU start needs no scipy."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import resources

import pytest

from ecu.classifier import rom
from ecu.classifier.config import default_config
from tools.calibration.design_file import design_document


def test_the_shipped_file_is_a_fresh_scipy_design() -> None:
    shipped = json.loads(resources.files("ecu").joinpath("data", rom.DESIGN_FILE).read_text(encoding="utf-8"))
    # python -m tools.calibration.design_file rewrites it after a change of the design code
    assert shipped == json.loads(json.dumps(design_document()))


@pytest.mark.parametrize("sensor", ["axle", "body"])
def test_the_rom_from_the_file_is_the_rom_designed_with_scipy(sensor, monkeypatch) -> None:
    cfg = default_config(sensor)
    from_file = rom.build_rom.__wrapped__(cfg)
    monkeypatch.setattr(rom, "_shipped", lambda: {"fir_q15": {}, "welch_log10_bias": {}})
    designed = rom.build_rom.__wrapped__(cfg)
    assert from_file == designed
    assert from_file.frontend_digest() == designed.frontend_digest()


def test_a_design_outside_the_file_is_computed_with_scipy() -> None:
    taps = rom.design_fir_q15(2, 7)  # no packaged configuration has 7 taps per decimation
    assert taps == rom.design_fir_q15_scipy(2, 7) and sum(taps) == 32768
    assert rom.welch_log10_bias(40) == rom.design_welch_log10_bias(40)


def test_an_ecu_start_imports_no_scipy() -> None:
    code = ("import argparse, sys\nimport ecu.__main__ as m\n"
            "app = m.build_app(argparse.Namespace(config=None, tables=None, secoc_key=None, kernels='pure'))\n"
            "bad = sorted(k for k in sys.modules if k == 'scipy' or k.startswith('scipy.'))\n"
            "assert not bad, bad[:5]\n")
    r = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
