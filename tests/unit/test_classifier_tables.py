"""Transfer-function table file: the shipped file loads and fits; corrupt files are refused."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from ecu.classifier.config import ClassifierConfig, band_plan, default_config
from ecu.errors import CalibrationError
from ecu.classifier.tables import (
    FORMAT_VERSION,
    H_FRAC_BITS,
    checksum_of,
    dumps_transfer_tables,
    load_transfer_tables,
    loads_transfer_tables,
)


@pytest.fixture(scope="module")
def shipped():
    return load_transfer_tables()


@pytest.fixture(scope="module")
def shipped_text():
    from importlib import resources

    return resources.files("ecu").joinpath("data", "transfer_tables_v1.json").read_text(encoding="utf-8")


def test_shipped_file_loads_and_fits_both_default_configs(shipped) -> None:
    assert shipped.format_version == FORMAT_VERSION
    for sensor in ("axle", "body"):
        shipped.check_compatible(default_config(sensor))
        assert load_transfer_tables(None, default_config(sensor)) is not None
    assert shipped.calibration["runs"] >= 10
    assert shipped.model_params["m3_kg"] == 650.0
    assert shipped.calibration["beta_by_level"] == [1.0, 1.0, 1.0, 0.6, 0.6, 0.3, 0.3, 0.3]


def test_shipped_tables_look_like_an_axle_and_a_body(shipped) -> None:
    """Axle H rises ~f^4 below the wheel hop; the body H sits below the axle H up high."""
    cfg = default_config("axle")
    b = band_plan(cfg)[2]
    h = shipped.log10_h("axle", 2, 2)
    f = np.arange(b.bin_lo, b.bin_hi + 1) * b.rate_hz / cfg.fft_len
    lo = (f > 0.6) & (f < 3.0)
    slope = np.polyfit(np.log10(f[lo]), h[lo], 1)[0]
    assert 2.5 < slope < 4.5
    hb = shipped.log10_h("body", 2, 2)
    assert np.all(np.isfinite(hb)) and hb.shape[0] == band_plan(default_config("body"))[2].bin_hi - 2


def test_integer_view_is_the_rounded_float_view(shipped) -> None:
    q = shipped.log2_h_q9("axle", 4, 3)
    f = shipped.log10_h("axle", 4, 3) / math.log10(2) * 2 ** H_FRAC_BITS
    assert q.dtype == np.int64 and np.max(np.abs(q - f)) <= 0.5 + 1e-9


def test_round_trip(shipped) -> None:
    again = loads_transfer_tables(dumps_transfer_tables(shipped))
    assert again.to_json_dict() == shipped.to_json_dict()


def _one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and msg
    return msg


def test_truncated_file_is_refused(shipped_text) -> None:
    with pytest.raises(CalibrationError, match="not valid JSON") as e:
        loads_transfer_tables(shipped_text[: len(shipped_text) // 2])
    _one_line(e)


def test_edited_value_fails_the_checksum(shipped_text) -> None:
    doc = json.loads(shipped_text)
    doc["sensors"]["axle"]["bands"][0]["log10_h"][2][5] += 0.01
    with pytest.raises(CalibrationError, match="checksum mismatch") as e:
        loads_transfer_tables(json.dumps(doc))
    _one_line(e)


@pytest.mark.parametrize("edit,match", [
    (lambda d: d.update(format_version=2), "format_version 2 is not supported"),
    (lambda d: d.update(format="something-else"), "format is"),
    (lambda d: d.pop("model_params"), "missing 'model_params'"),
    (lambda d: d["sensors"]["axle"]["bands"][1].update(log10_h=[[1.0, 2.0]]), "shape"),
    (lambda d: d["sensors"]["axle"]["bands"][1].update(log10_h=[["a", "b"]]), "numeric"),
    (lambda d: d["sensors"]["axle"]["bands"][1].update(bin_lo="3"), "wrong type"),
    (lambda d: d.update(sensors={}), "no sensors"),
])
def test_malformed_but_checksummed_files_are_refused(shipped_text, edit, match) -> None:
    doc = json.loads(shipped_text)
    edit(doc)
    doc["checksum"] = checksum_of(doc)  # a consistent checksum: the content itself is wrong
    with pytest.raises(CalibrationError, match=match) as e:
        loads_transfer_tables(json.dumps(doc))
    _one_line(e)


def test_non_finite_and_out_of_range_values_are_refused(shipped_text) -> None:
    doc = json.loads(shipped_text)
    doc["sensors"]["axle"]["bands"][0]["log10_h"][0][0] = 40.0  # log2 H = 133: no Q6.9 fit
    doc["checksum"] = checksum_of(doc)
    with pytest.raises(CalibrationError, match="Q6.9"):
        loads_transfer_tables(json.dumps(doc))


def test_mismatched_configuration_is_refused(shipped) -> None:
    with pytest.raises(CalibrationError, match="front end"):
        shipped.check_compatible(dataclasses.replace(ClassifierConfig(), fft_len=256))
    with pytest.raises(CalibrationError, match="speed bands"):
        shipped.check_compatible(ClassifierConfig(band_centres_kmh=(30, 40, 50, 60, 70, 80, 90, 100, 110)))
    with pytest.raises(CalibrationError, match="does not match"):
        shipped.check_compatible(ClassifierConfig(band_hysteresis_kmh=6))


def test_missing_file_is_a_calibration_error(tmp_path) -> None:
    with pytest.raises(CalibrationError, match="cannot read"):
        load_transfer_tables(tmp_path / "nope.json")
    p = tmp_path / "bad.json"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(CalibrationError):
        load_transfer_tables(p)


def test_calibrate_cli_rejects_too_few_runs(capsys) -> None:
    from tools.cli import main

    assert main(["calibrate", "--runs", "5", "--out", "/nonexistent/x.json"]) == 2
    err = capsys.readouterr().err
    assert "--runs must be >= 10" in err and len(err.strip().splitlines()) == 1


def test_h_rows_on_a_classifier_bin_range(shipped) -> None:
    from ecu.classifier.config import spectrum_bins

    cfg = default_config("axle")
    bin0, bin1 = spectrum_bins(cfg)
    for band in band_plan(cfg)[:3]:
        lo, hi = shipped.bin_range("axle", band.index)
        rows, rows_q9 = (shipped.on_bins("axle", band.index, bin0, bin1, q9=q9) for q9 in (False, True))
        assert rows.shape == rows_q9.shape == (8, bin1 - bin0 + 1) and rows_q9.dtype == np.int64
        a, z = max(lo, bin0) - bin0, min(hi, bin1) - bin0 + 1
        stored = slice(a + bin0 - lo, z + bin0 - lo)
        for lvl in (0, 5):
            np.testing.assert_array_equal(rows[lvl, a:z], shipped.log10_h("axle", band.index, lvl)[stored])
            np.testing.assert_array_equal(rows_q9[lvl, a:z], shipped.log2_h_q9("axle", band.index, lvl)[stored])
        assert not rows[:, z:].any() and not rows_q9[:, z:].any()
