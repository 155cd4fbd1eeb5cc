"""RAM, ROM and integer operations of the road classifier, as a C port lays it out.

Bytes are counted from the configuration (and the transfer tables, when given), the way a
Cortex-M build stores them (int16 taps and tables, int32 buffers, uint32 spectrum
mantissas ...), not from Python's memory use. Operations are counted analytically per
kernel, since the numpy/CMSIS kernels cannot be instrumented from Python. ``cdc-sil
budget`` prints these figures.
"""

from __future__ import annotations

import math
from typing import Any

from ecu.classifier.config import ClassifierConfig, band_plan, kmh_to_raw
from ecu.classifier.rom import build_rom
from ecu.classifier.rules import segments_for_window, select_band
from ecu.fixed_point import TABLES_ROM_BYTES

#: RAM/ROM items of a classifier that a second classifier of the same FFT length shares:
#: the FFT scratch (used only inside one segment spectrum; with the hops staggered two
#: classifiers never need it at the same time, and it is dead between calls), the CMSIS
#: rfft tables of N and the log2/exp2 tables.
SHARED_RAM = ("fft_in_out",)
SHARED_ROM = ("rfft_tables", "log2_exp2_tables")
#: Fusion state (:mod:`ecu.classifier.fused`): per sensor the latest output (log Gd int16,
#: error uint16, held and clipped permille uint16, level, raw level, fault bits, valid,
#: segments, band, road-change and provisional flags uint8 = 16 B), the confirmation state
#: (4 x uint8), the use counters
#: (5 x uint16) and the deferred-hop flag and segment speed / held / clipped counts
#: (1 + 3 x uint16).
FUSION_RAM_BYTES = 2 * 16 + 4 + 10 + 1 + 6
#: RAM of the change detector (:mod:`ecu.classifier.change`): 2 x int32 sums, int16
#: reference log Gd, uint8 reference level, refill and changed flags, uint16 counter.
CHANGE_RAM_BYTES = 2 * 4 + 2 + 1 + 1 + 1 + 2
#: Fusion ROM: log10 Gd_K(n0) of the 8 ISO classes (int16 Q10) and the clip limit.
FUSION_ROM_BYTES = 8 * 2 + 2
#: Points of the paper's ISO cost grid (the operation count of the costs).
_COST_GRID_POINTS = 101


def _spectrum_bins_and_taps(cfg: ClassifierConfig) -> tuple[int, int]:
    bands = band_plan(cfg)
    nbins = max(b.bin_hi for b in bands) - cfg.fit_min_bin + 1
    taps = max(cfg.fir_taps_per_decimation * b.decimation + 1 for b in bands)
    return nbins, taps


def memory_bytes(cfg: ClassifierConfig, tables: Any = None, shared: bool = False) -> dict[str, Any]:
    """RAM (state and buffers) and ROM (tables) of one classifier [bytes].

    Parameters
    ----------
    cfg : ClassifierConfig
        The classifier's configuration.
    tables : TransferTables, optional
        Its transfer tables (the H ROM is their size); without them, or without the
        sensor, the size the band plan implies.
    shared : bool
        The classifier uses the FFT scratch and CMSIS/log tables of another classifier of
        the same FFT length (:data:`SHARED_RAM`, :data:`SHARED_ROM`): not counted.

    Returns
    -------
    dict
        ``ram``, ``rom`` (totals) and ``ram_detail``, ``rom_detail`` (per item, in the
        order ``cdc-sil budget`` prints them).
    """
    bands = band_plan(cfg)
    n = cfg.fft_len
    nbins, taps = _spectrum_bins_and_taps(cfg)
    ram = {
        "fir_delay_line": 2 * taps + 2,            # int16 ring + index
        "segment_buffer": 4 * n,                   # FIR outputs (int32) of the current segment
        "fft_in_out": 4 * n + 4 * 2 * n,           # q31 input and CMSIS rfft output (2N q31)
        # uint32 mantissas + exponent + speed + held and clipped input-cycle counts (uint16),
        # and a half-segment flag (one bit a slot, 64-bit mask)
        "spectrum_ring": cfg.k_max * (4 * nbins + 2 + 2 + 2 + 2) + 8,
        "window_log_psd": 2 * 4 * nbins,           # log2 PSD and its H-corrected copy (Q16)
        "gap_hold": 16,                            # held sample, gap run, counters, half counts
        "scalars": 48,
    }
    if cfg.change_detect:
        # the one-segment fit runs before the long window's and reuses window_log_psd;
        # its own state: CUSUM sums (2 x int32), the reference log Gd (int16) and level,
        # the refill and changed flags, the fired counter (uint16)
        ram["change_detector"] = CHANGE_RAM_BYTES
    ram["confirm_weak_count"] = 1                  # the confirmation rule's wins-by-any-margin count (uint8)
    h_rom = (tables.rom_bytes(cfg.sensor) if tables is not None and cfg.sensor in getattr(tables, "sensors", {})
             else sum(2 * 8 * (b.bin_hi - b.bin_lo + 1) for b in bands))
    m = n // 2
    rom = {
        "fir_hann_constants": build_rom(cfg).rom_bytes(),
        "transfer_tables": h_rom,
        "log2_exp2_tables": TABLES_ROM_BYTES,
        "log2_bin_frequencies": 2 * nbins,
        # drift and threshold (int16 Q10), keep / arm / provisional segments, weak hops (uint8)
        "change_and_confirm_constants": 2 * 2 + 4,
        # N-specific CMSIS tables: real-split coefficients A and B (N q31 each), the
        # N/2-point CFFT twiddles (3/4 of N/2 complex q31) and its bit-reversal table
        "rfft_tables": 2 * 4 * n + 2 * 4 * (3 * m // 4) + 2 * (m // 2 + m // 8),
    }
    if shared:
        for k in SHARED_RAM:
            ram.pop(k)
        for k in SHARED_ROM:
            rom.pop(k)
    return {"ram": sum(ram.values()), "rom": sum(rom.values()), "ram_detail": ram, "rom_detail": rom}


def operations(cfg: ClassifierConfig) -> dict[str, Any]:
    """Integer operations of one segment spectrum, one evaluation, one hop and one window.

    Counted from the algorithm: FIR multiply-accumulates of the segment's new half, Hann
    taper, block floating point, CMSIS ``arm_rfft_q31`` butterflies, power per bin; the
    Welch sum with exponent alignment and log2 per bin, and per pass minus log H, the
    spatial shift, the least-squares sums and the 8 ISO costs on the 101-point grid. The
    window figures are for 50 km/h.
    """
    bands = band_plan(cfg)
    n = cfg.fft_len
    nbins, taps = _spectrum_bins_and_taps(cfg)
    m = n // 2
    logm = int(math.log2(m))
    fft_ops = (m // 2) * logm * (4 + 6) + m * (4 + 6)
    seg_ops = {"fir_mac": (n // 2) * 2 * taps, "hann": 2 * n, "block_float": 3 * n, "rfft_q31": fft_ops,
               "power": nbins * 4}
    per_segment = sum(seg_ops.values())
    band = bands[select_band(bands, -1, kmh_to_raw(50), kmh_to_raw(cfg.band_hysteresis_kmh))]
    k50 = segments_for_window(cfg, band, kmh_to_raw(50))
    one_pass = (nbins * 2                                 # per pass: minus log H, spatial shift
                + nbins * 7                               # least-squares sums
                + 8 * _COST_GRID_POINTS * 5 + 16)         # 8 ISO costs on the 101-point grid
    evaluation = k50 * nbins * 2 + nbins * 10 + 2 * one_pass  # Welch sum with exponent alignment, log2
    if cfg.change_detect:
        evaluation += nbins * 2 + nbins * 10 + one_pass + 8   # the newest segment alone, one pass, CUSUM
    return {"per_segment": per_segment, "per_segment_by_stage": seg_ops, "per_evaluation": evaluation,
            "per_hop": per_segment + evaluation, "segments_per_window_at_50kmh": k50,
            "per_window_at_50kmh": k50 * per_segment + evaluation, "hop_cycles_at_50kmh": (n // 2) * band.decimation,
            "fft_len": n, "fit_bins": nbins}
