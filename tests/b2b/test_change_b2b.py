"""Back-to-back for road-change tracking: the half-segment spectrum kernel and the change
detector of the integer pipeline against the float reference.

On synthetic roads (ecu.classifier.synthetic: the exact AR(1) road through a fixed linear
"vehicle", the shipped axle tables) with a class change C -> E -> C and on a stationary road,
at 40, 50 and 90 km/h:

- the half-segment spectrum (half-length Hann taper, zero padding, exponent + 1) of the
  integer kernels against the float kernels on the same FIR outputs, within the limits of
  the full-segment spectrum (tests/b2b/test_classifier_b2b.py);
- the one pipeline with each kernel set: the detector fires at the same hops, the same
  outputs are provisional, the confirmed levels agree and the CUSUM sums stay within a few
  LSB (the deviations are the integer and the float one-segment estimates).
"""

from __future__ import annotations

import numpy as np
import pytest

from ecu.classifier.classifiers import RoadClassifierFloat, RoadClassifierQ
from ecu.classifier.config import band_plan, default_config, kmh_to_raw, spectrum_bins
from ecu.classifier.kernels_float import FloatKernels
from ecu.classifier.kernels_q import IntegerKernels
from ecu.classifier.psd_q import DEC_FRAC_BITS
from ecu.classifier.rules import fit_bins, select_band
from ecu.classifier.synthetic import synthetic_run
from ecu.classifier.tables import load_transfer_tables

#: Half-segment spectrum, integer against float on the same samples [dB]: largest bin
#: error (as the full segment's SPECTRUM_MAX_ERR_DB).
HALF_SPECTRUM_MAX_ERR_DB = 0.02
#: CUSUM sums of the two pipelines after each hop [LSB 2^-10 decades] (measured <= 1.4): the one-segment
#: estimates differ by at most a LSB or two (FIT_MAX_LOG_GD_ERR_LSB per pass).
CUSUM_MAX_DIFF_Q10 = 4
SPEEDS_KMH = (40, 50, 90)
GD_C, GD_E = 256e-6, 4096e-6
_LOG10_2 = float(np.log10(2.0))


@pytest.fixture(scope="module")
def tables():
    return load_transfer_tables()


def _road(parts, kmh: float) -> np.ndarray:
    v = kmh / 3.6
    return np.concatenate([synthetic_run(gd, v, m / v, seed=s)[0] for gd, m, s in parts])


@pytest.mark.parametrize("kmh", SPEEDS_KMH)
def test_half_segment_spectra_agree(tables, kmh) -> None:
    cfg = default_config("axle")
    kq, kf = IntegerKernels(cfg, tables), FloatKernels(cfg, tables)
    speed_raw = kmh_to_raw(kmh)
    bands = band_plan(cfg)
    band = bands[select_band(bands, -1, speed_raw, kmh_to_raw(cfg.band_hysteresis_kmh))]
    dq = kq.decimator(band.decimation)
    y = [o for x in _road([(GD_C, 200.0, 7 + kmh)], kmh) if (o := dq.push(int(x))) is not None]
    bin0 = spectrum_bins(cfg)[0]
    j_lo, j_hi = fit_bins(cfg, band, speed_raw)
    half = cfg.fft_len // 2
    errs = []
    for start in range(0, len(y) - half + 1, half):
        seg = y[start:start + half]
        kq.store_spectrum(0, seg, band)
        kf.store_spectrum(0, [v / 2 ** DEC_FRAC_BITS for v in seg], band)
        wq = kq.window([0], band, j_lo - bin0, j_hi - bin0 + 1, speed_raw)
        wf = kf.window([0], band, j_lo - bin0, j_hi - bin0 + 1, speed_raw)
        errs.append(float(np.max(np.abs(10 * (wq.log2_psd_q16 / 65536.0 * _LOG10_2 - wf.log10_psd)))))
    print(f"\nhalf-segment spectrum at {kmh} km/h over {len(errs)} segments: max bin error {max(errs):.5f} dB")
    assert len(errs) >= 3 and max(errs) <= HALF_SPECTRUM_MAX_ERR_DB


def _run(clf, raw, speed_raw):
    out = []
    for x in raw:
        o = clf.push_sample(int(x), speed_raw)
        if o is not None:
            out.append((o, clf.detector.pos_q10, clf.detector.neg_q10))
    return out


@pytest.mark.parametrize("kmh", SPEEDS_KMH)
@pytest.mark.parametrize("road", ["change", "stationary"])
def test_integer_and_float_detect_the_same_changes(tables, kmh, road) -> None:
    parts = ([(GD_C, 400.0, 11), (GD_E, 300.0, 12), (GD_C, 400.0, 13)] if road == "change"
             else [(GD_C, 1100.0, 14)])
    raw = _road(parts, kmh)
    cfg = default_config("axle")
    oq = _run(RoadClassifierQ(cfg, tables), raw, kmh_to_raw(kmh))
    of = _run(RoadClassifierFloat(cfg, tables), raw, kmh_to_raw(kmh))
    assert len(oq) == len(of) > 20
    fired_q = [i for i, (o, *_s) in enumerate(oq) if o.road_change]
    fired_f = [i for i, (o, *_s) in enumerate(of) if o.road_change]
    d_sum = max(max(abs(pq - pf), abs(nq - nf)) for (_a, pq, nq), (_b, pf, nf) in zip(oq, of))
    print(f"\n{road} at {kmh} km/h: detections at hops {fired_q} (float {fired_f}), CUSUM |d| max {d_sum:.2f} LSB")
    assert fired_q == fired_f
    assert len(fired_q) == (2 if road == "change" else 0)
    assert [o.provisional for o, *_s in oq] == [o.provisional for o, *_s in of]
    assert all(a.level == b.level and a.valid == b.valid for (a, *_x), (b, *_y) in zip(oq, of))
    assert d_sum <= CUSUM_MAX_DIFF_Q10
