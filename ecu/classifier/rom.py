"""ROM tables of the classifier, generated from a :class:`ClassifierConfig` at build time.

This is the classifier's offline table generator: float design code (numpy/scipy) that a C
build would run once and compile in as ``const`` arrays (scipy's results for the packaged
configurations are shipped in ``ecu/data/`` :data:`DESIGN_FILE`, so an ECU start needs no scipy). Nothing here runs per cycle; the
integer path (:mod:`ecu.classifier.kernels_q`, :mod:`ecu.classifier.psd_q`, :mod:`ecu.classifier.fit_q`) only
reads the integer tuples of :class:`ClassifierRom`. The float reference reads the same
tuples (as floats), so both paths filter with bit-identical coefficients, and
:meth:`ClassifierRom.frontend_digest` fingerprints them so a calibration made with another
front end is refused.

Tables
------
- ``fir_q15[D]``: anti-alias FIR per decimation factor, Q15, DC gain exactly 32768.
- ``hann_q15``: periodic Hann taper of ``fft_len`` points, Q15, saturated at 32767.
- ``bias_q16[K]``: log2 bias correction of a K-segment Welch average (K = 0..k_max; entry 0
  unused), Q16.16; added to log2 PSD.
- ``psd_const_q16[band]``: log2 of the PSD scale of each band (see :mod:`ecu.classifier.psd_q`).
- ``log2_rate_over_n_q16[band]``: log2(fs_c / N) per band, Q16.16.
- scalar constants: log2 Gd_A(n0), log2 n0 (Q16.16), log10(2) (Q30), (log10 2)^2 (Q16).
- :data:`ISO_LOG_GD_Q10`: log10 Gd(n0) of the eight ISO class lines (Q10), for the fusion.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from functools import lru_cache

from importlib import resources

import numpy as np

from ecu.classifier.config import ClassifierConfig, band_plan
from ecu.classifier.types import N_LEVELS

#: ISO 8608 geometric-mean Gd(n0) of class A [m^3] and the reference n0 [cycles/m].
GD_A_N0_M3 = 16e-6
N0_CPM = 0.1
#: log10 Gd_K(n0) of the ISO classes A..H in Q10 (rounded half up), int16: the class lines
#: the fused classifier's costs measure from.
ISO_LOG_GD_Q10 = tuple(int(math.floor((math.log10(GD_A_N0_M3) + k * math.log10(4.0)) * 1024 + 0.5))
                       for k in range(N_LEVELS))
#: Hann 50 %-overlap correlation of adjacent periodograms: (sum w[n] w[n+N/2] / sum w^2)^2.
HANN_OVERLAP_RHO2 = (1.0 / 6.0) ** 2
#: Kaiser beta of the anti-alias FIR (about 60 dB stop band).
FIR_KAISER_BETA = 5.65
#: Q formats of the classifier's integer intermediates (documented in psd_q).
DEC_FRAC_BITS = 8


#: scipy's results for the designs the packaged configurations need (the FIR taps per
#: decimation and the Welch bias per segment count), written by
#: ``python -m tools.calibration.design_file`` and checked against a fresh scipy design by
#: tests/unit/test_classifier_design_file.py: an ECU start reads them instead of importing
#: scipy.signal and scipy.special (0.5-2 s), as a C build compiles its tables in.
DESIGN_FILE = "classifier_design.json"


@lru_cache(maxsize=1)
def _shipped() -> dict:
    try:
        text = resources.files("ecu").joinpath("data", DESIGN_FILE).read_text(encoding="utf-8")
    except FileNotFoundError:  # a tree without the file designs everything with scipy
        return {"fir_q15": {}, "welch_log10_bias": {}}
    return json.loads(text)


def _q16(x: float) -> int:
    return int(math.floor(x * 65536.0 + 0.5))


def welch_dof(k: int) -> float:
    """Equivalent chi-square degrees of freedom of a K-segment Hann Welch average (50 %).

    Welch (1967): var ratio = (1 + 2 * rho2 * (K-1)/K) / K, with rho2 the squared overlap
    correlation of the Hann window at half a segment; dof = 2 / var ratio.
    """
    var = (1.0 + 2.0 * HANN_OVERLAP_RHO2 * (k - 1) / k) / k
    return 2.0 / var


def welch_log10_bias(k: int) -> float:
    """E[log10(Welch/true)] for K segments: (digamma(nu/2) - ln(nu/2)) / ln 10, negative.

    K = 1 gives -gamma/ln10 = -0.2507 decades (docs/model.md#bias-correction). Read from
    :data:`DESIGN_FILE` where it holds ``k``, else :func:`design_welch_log10_bias`.
    """
    got = _shipped()["welch_log10_bias"].get(str(k))
    return float(got) if got is not None else design_welch_log10_bias(k)


def design_welch_log10_bias(k: int) -> float:
    """:func:`welch_log10_bias` computed with scipy's digamma."""
    from scipy.special import digamma

    if k == 1:
        half = 1.0
    else:
        half = welch_dof(k) / 2.0
    return float((digamma(half) - math.log(half)) / math.log(10.0))


def design_fir_q15(decimation: int, taps_per_dec: int) -> tuple[int, ...]:
    """Anti-alias low-pass for decimation by D, quantised to Q15 with DC gain 32768.

    Kaiser-windowed sinc with cut-off at 0.5 * fs_c (the centre of the transition band
    0.4 fs_c .. 0.6 fs_c: the fit band ends at 0.4 fs_c, and aliases only fold into it from
    above 0.6 fs_c). Rounding error of the DC gain goes into the centre tap. Read from
    :data:`DESIGN_FILE` where it holds the pair, else :func:`design_fir_q15_scipy`.
    """
    got = _shipped()["fir_q15"].get(str(taps_per_dec), {}).get(str(decimation))
    return tuple(int(v) for v in got) if got is not None else design_fir_q15_scipy(decimation, taps_per_dec)


def design_fir_q15_scipy(decimation: int, taps_per_dec: int) -> tuple[int, ...]:
    """:func:`design_fir_q15` designed with scipy's ``firwin`` (Kaiser window)."""
    from scipy.signal import firwin

    ntaps = taps_per_dec * decimation + 1
    h = firwin(ntaps, 0.5 / decimation, window=("kaiser", FIR_KAISER_BETA), fs=1.0)
    q = np.round(h * 32768.0).astype(np.int64)
    q[ntaps // 2] += 32768 - int(q.sum())
    return tuple(int(v) for v in q)


def design_hann_q15(n: int) -> tuple[int, ...]:
    """Periodic Hann taper of n points (scipy's ``get_window('hann', n)``) in Q15.

    Rounded to nearest; the peak 1.0 saturates to 32767.
    """
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    return tuple(int(min(32767, math.floor(v * 32768.0 + 0.5))) for v in w)


@dataclass(frozen=True)
class ClassifierRom:
    """The integer tables one configuration needs (see the module docstring)."""

    fir_q15: dict
    hann_q15: tuple[int, ...]
    bias_q16: tuple[int, ...]
    psd_const_q16: tuple[int, ...]
    log2_rate_over_n_q16: tuple[int, ...]
    log2_gd_a_q16: int
    log2_n0_q16: int
    log10_2_q30: int
    log10_2_sq_q16: int

    def frontend_digest(self) -> str:
        """SHA-256 (hex, first 16) of the FIR and Hann tables: the calibration fingerprint."""
        blob = json.dumps({"fir": {str(k): list(v) for k, v in sorted(self.fir_q15.items())},
                           "hann": list(self.hann_q15)}, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def rom_bytes(self) -> int:
        """Bytes of these tables in a C build (int16 FIR and Hann, int32 constants).

        The Hann taper is symmetric: a C build stores N/2 + 1 entries.
        """
        fir = sum(2 * len(v) for v in self.fir_q15.values())
        hann = 2 * (len(self.hann_q15) // 2 + 1)
        consts = 4 * (len(self.bias_q16) + len(self.psd_const_q16) + len(self.log2_rate_over_n_q16) + 4)
        return fir + hann + consts


@lru_cache(maxsize=16)
def build_rom(cfg: ClassifierConfig) -> ClassifierRom:
    """Generate the ROM tables of ``cfg`` (cached: a configuration is immutable)."""
    bands = band_plan(cfg)
    n = cfg.fft_len
    hann = design_hann_q15(n)
    w = np.array(hann, dtype=float) / 32768.0
    s2 = float(np.sum(w * w))
    fir = {b.decimation: design_fir_q15(b.decimation, cfg.fir_taps_per_decimation) for b in bands}
    bias = (0,) + tuple(_q16(-welch_log10_bias(k) / math.log10(2.0)) for k in range(1, cfg.k_max + 1))
    lsb = cfg.acc_lsb_exp
    psd_const = []
    rate_over_n = []
    for b in bands:
        fs = 500.0 / b.decimation
        # PSD_t = mean(P) * 2^E * 2 N^2 / (fs S2) * 2^(-2 (15 + DEC_FRAC_BITS + lsb)); see psd_q
        c = math.log2(2.0 * n * n / (fs * s2)) - 2.0 * (15 + DEC_FRAC_BITS + lsb)
        psd_const.append(_q16(c))
        rate_over_n.append(_q16(math.log2(fs / n)))
    return ClassifierRom(
        fir_q15=fir,
        hann_q15=hann,
        bias_q16=bias,
        psd_const_q16=tuple(psd_const),
        log2_rate_over_n_q16=tuple(rate_over_n),
        log2_gd_a_q16=_q16(math.log2(GD_A_N0_M3)),
        log2_n0_q16=_q16(math.log2(N0_CPM)),
        log10_2_q30=int(math.floor(math.log10(2.0) * (1 << 30) + 0.5)),
        log10_2_sq_q16=_q16(math.log10(2.0) ** 2),
    )
