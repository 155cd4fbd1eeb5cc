"""Calibration arithmetic of the transfer-function tables (pure numpy, no plant).

:func:`estimate_log10_h` turns simulated runs (raw sensor integers and the road input
q1(t), both at the 500 Hz cycle rate) into log10 H on a band's bin grid, through the
classifier's own front end (the same FIR, decimation and Hann segments), so H contains the
anti-alias filter exactly as the classifier sees it. H is the ratio of the run-averaged
spectra, ``sum_runs sum_segments PSD_acc / sum_runs sum_segments PSD_road``: an unbiased
estimate of E[PSD_acc] / E[PSD_road] (docs/model.md#calibration: one raw ratio is too noisy).
:func:`assemble_tables` packs per-(sensor, band, level) results into
:class:`ecu.classifier.tables.TransferTables`. The plant-driving part is build-time tooling
(``tools/calibration/build.py``, ``cdc-sil calibrate``).
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

import numpy as np

from ecu.classifier.config import Band, ClassifierConfig, band_plan
from ecu.classifier.rom import build_rom
from ecu.errors import CalibrationError
from ecu.classifier.psd_float import decimate_float, road_segment_psd, segment_psd
from ecu.classifier.tables import N_LEVELS, BandTable, SensorTables, TransferTables


def spectra_sums(acc_raw: np.ndarray, road_q_m: np.ndarray, cfg: ClassifierConfig, band: Band,
                 skip_segments: int = 1) -> tuple[np.ndarray, np.ndarray, int]:
    """Summed Hann-segment PSDs of one run: (sum PSD_acc, sum PSD_road, segments).

    ``acc_raw``: the sensor's raw integers at 500 Hz; ``road_q_m``: the road input under
    the sensor's axle [m] at the same instants. The first ``skip_segments`` segments are
    dropped (start-up transient of the vehicle). Bins ``band.bin_lo..band.bin_hi``.
    """
    rom = build_rom(cfg)
    h = rom.fir_q15[band.decimation]
    y = decimate_float(acc_raw, h, band.decimation)
    p_acc = segment_psd(y, rom.hann_q15, band.rate_hz, band.bin_lo, band.bin_hi, scale=cfg.acc_lsb_mps2)
    p_road = road_segment_psd(road_q_m, cfg, band.decimation, len(h), band.bin_lo, band.bin_hi)
    m = min(len(p_acc), len(p_road))
    if m <= skip_segments:
        raise CalibrationError(f"calibration run too short for band {band.index}: {m} segments")
    return p_acc[skip_segments:m].sum(axis=0), p_road[skip_segments:m].sum(axis=0), m - skip_segments


def estimate_log10_h(runs: Iterable[tuple[np.ndarray, np.ndarray]], cfg: ClassifierConfig,
                     band: Band, skip_segments: int = 1) -> tuple[np.ndarray, int]:
    """log10 H of one (band, level) from several runs; returns (log10 H per bin, segments)."""
    num = 0.0
    den = 0.0
    total = 0
    for acc, q in runs:
        a, r, m = spectra_sums(acc, q, cfg, band, skip_segments)
        num = num + a
        den = den + r
        total += m
    if total == 0 or not np.all(np.asarray(den) > 0) or not np.all(np.asarray(num) > 0):
        raise CalibrationError(f"calibration of band {band.index} produced empty spectra")
    return np.log10(np.asarray(num) / np.asarray(den)), total


def assemble_tables(configs: Mapping[str, ClassifierConfig], log10_h: Mapping[tuple[str, int, int], np.ndarray],
                    model_params: Mapping[str, Any], calibration: Mapping[str, Any]) -> TransferTables:
    """Pack ``log10_h[(sensor, band, level)]`` (bins of the band plan) into TransferTables."""
    sensors = {}
    for sensor, cfg in configs.items():
        bands = []
        for b in band_plan(cfg):
            rows = []
            for lvl in range(N_LEVELS):
                key = (sensor, b.index, lvl)
                if key not in log10_h:
                    raise CalibrationError(f"no calibration for sensor {sensor} band {b.index} level {lvl}")
                rows.append(np.asarray(log10_h[key], dtype=float))
            bands.append(BandTable(index=b.index, centre_kmh=b.centre_kmh, decimation=b.decimation,
                                   bin_lo=b.bin_lo, bin_hi=b.bin_hi, log10_h=np.vstack(rows)))
        sensors[sensor] = SensorTables(sensor=sensor, classifier=cfg.as_dict(),
                                       frontend_digest=build_rom(cfg).frontend_digest(), bands=tuple(bands))
    return TransferTables(sensors=sensors, model_params=dict(model_params), calibration=dict(calibration))
