"""Transfer-function tables H(f) of the classifier: data model, JSON file, integer view.

H is stored per sensor, per speed band and per road level (docs/model.md#transfer-functions: the
nonlinear damper and the level-scheduled control make H depend on both), in **temporal
frequency** on the FFT bin grid of the band (bin j at ``f_j = j * fs_c / N``), so the
classifier divides by H with a subtraction per bin and no interpolation; with n = f/v one
table serves the whole band for the linear part of the vehicle. Values are
``log10 H = log10(PSD_acc(f) / PSD_road,t(f))`` [log10 of (m/s^2)^2/Hz per m^2/Hz].

File format (JSON, no pickle), ``format_version`` :data:`FORMAT_VERSION`::

    {"format": "cdc-sil-transfer-tables", "format_version": 1,
     "model_params": {...}, "calibration": {...settings...},
     "sensors": {"axle": {"classifier": {...}, "frontend_digest": "...",
                          "bands": [{"index", "centre_kmh", "decimation", "bin_lo", "bin_hi",
                                     "log10_h": [[...bins...] x 8 levels]}, ...]}, ...},
     "checksum": "sha256:<hex of the canonical JSON of everything else>"}

Integer view: ``log2_h_q9`` = round(log10 H / log10 2 * 2^9), int16 (LSB 2^-9 of log2,
0.0006 decades); the classifier shifts it to Q16.16. Loading refuses a corrupt, truncated,
tampered, wrong-version or mismatched file with a one-line :class:`CalibrationError`.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ecu.classifier.config import ClassifierConfig, band_plan
from ecu.classifier.rom import build_rom
from ecu.classifier.types import N_LEVELS
from ecu.errors import CalibrationError

FORMAT_NAME = "cdc-sil-transfer-tables"
FORMAT_VERSION = 1
DEFAULT_FILE = "transfer_tables_v1.json"
#: Q fraction bits of the integer table (log2 H in Q6.9, int16).
H_FRAC_BITS = 9
_LOG2_10 = math.log2(10.0)


@dataclass(frozen=True)
class BandTable:
    """H of one speed band: ``log10_h[level, j - bin_lo]`` for bins ``bin_lo..bin_hi``."""

    index: int
    centre_kmh: int
    decimation: int
    bin_lo: int
    bin_hi: int
    log10_h: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        nb = self.bin_hi - self.bin_lo + 1
        if self.log10_h.shape != (N_LEVELS, nb):
            raise CalibrationError(f"band {self.index}: log10_h has shape {self.log10_h.shape}, "
                                   f"expected ({N_LEVELS}, {nb})")
        if not np.all(np.isfinite(self.log10_h)):
            raise CalibrationError(f"band {self.index}: log10_h holds non-finite values")
        if np.any(np.abs(self.log10_h * _LOG2_10) >= 63.9):
            raise CalibrationError(f"band {self.index}: |log2 H| >= 64 does not fit the Q6.9 table")


@dataclass(frozen=True)
class SensorTables:
    """All bands of one sensor plus the classifier settings they were made with."""

    sensor: str
    classifier: Mapping[str, Any]
    frontend_digest: str
    bands: tuple[BandTable, ...]


@dataclass(frozen=True)
class TransferTables:
    """Calibrated transfer functions with their provenance (see the module docstring)."""

    sensors: Mapping[str, SensorTables]
    model_params: Mapping[str, Any]
    calibration: Mapping[str, Any]
    format_version: int = FORMAT_VERSION

    # ----------------------------------------------------------------- views
    def _band(self, sensor: str, band: int) -> BandTable:
        try:
            return self.sensors[sensor].bands[band]
        except (KeyError, IndexError):
            raise CalibrationError(f"no transfer table for sensor {sensor!r} band {band}") from None

    def log10_h(self, sensor: str, band: int, level: int) -> np.ndarray:
        """Float view: log10 H for bins ``bin_lo..bin_hi`` of the band (float64 array)."""
        return self._band(sensor, band).log10_h[level]

    def log2_h_q9(self, sensor: str, band: int, level: int) -> np.ndarray:
        """Integer view: log2 H in Q6.9 (int16 values in an int64 array), rounded half up."""
        v = np.floor(self._band(sensor, band).log10_h[level] * _LOG2_10 * (1 << H_FRAC_BITS) + 0.5)
        return np.clip(v, -32768, 32767).astype(np.int64)

    def on_bins(self, sensor: str, band: int, bin0: int, bin1: int, q9: bool = False) -> np.ndarray:
        """Every level's H of a band on the bins ``bin0..bin1``, zero where the table has none.

        Shape (levels, bins): the float view (log10 H) or, with ``q9``, the integer view
        (log2 H in Q6.9, int64 array) on a classifier's spectrum bin range, so a pass
        subtracts a row slice per bin.
        """
        lo, hi = self.bin_range(sensor, band)
        a, z = max(lo, bin0), min(hi, bin1)
        out = np.zeros((N_LEVELS, bin1 - bin0 + 1), dtype=np.int64 if q9 else np.float64)
        for lvl in range(N_LEVELS):
            row = self.log2_h_q9(sensor, band, lvl) if q9 else self.log10_h(sensor, band, lvl)
            out[lvl, a - bin0:z - bin0 + 1] = row[a - lo:z - lo + 1]
        return out

    def bin_range(self, sensor: str, band: int) -> tuple[int, int]:
        """Inclusive bin range stored for a band."""
        b = self._band(sensor, band)
        return b.bin_lo, b.bin_hi

    def rom_bytes(self, sensor: str) -> int:
        """Bytes of the sensor's integer tables in a C build (int16 per bin and level)."""
        return sum(2 * b.log10_h.size for b in self.sensors[sensor].bands)

    def check_compatible(self, cfg: ClassifierConfig) -> None:
        """Raise :class:`CalibrationError` unless these tables fit the classifier ``cfg``.

        The sensor must be present, the front end (FIR and Hann tables) identical, and every
        band of ``band_plan(cfg)`` matched by a table with the same centre and decimation
        whose bins cover the band's fit bins.
        """
        st = self.sensors.get(cfg.sensor)
        if st is None:
            raise CalibrationError(f"transfer tables have no sensor {cfg.sensor!r} "
                                   f"(have {sorted(self.sensors)})")
        digest = build_rom(cfg).frontend_digest()
        if st.frontend_digest != digest:
            raise CalibrationError(f"transfer tables for {cfg.sensor!r} were made with another "
                                   f"front end (digest {st.frontend_digest}, classifier {digest}): "
                                   "recalibrate with `cdc-sil calibrate`")
        plan = band_plan(cfg)
        if len(plan) != len(st.bands):
            raise CalibrationError(f"transfer tables for {cfg.sensor!r} have {len(st.bands)} speed "
                                   f"bands, the classifier {len(plan)}")
        for b, t in zip(plan, st.bands):
            if (b.centre_kmh, b.decimation) != (t.centre_kmh, t.decimation) or \
                    b.bin_lo < t.bin_lo or b.bin_hi > t.bin_hi:
                raise CalibrationError(
                    f"transfer table band {b.index} ({t.centre_kmh} km/h, D={t.decimation}, bins "
                    f"{t.bin_lo}-{t.bin_hi}) does not match the classifier ({b.centre_kmh} km/h, "
                    f"D={b.decimation}, bins {b.bin_lo}-{b.bin_hi})")

    # ----------------------------------------------------------------- (de)serialisation
    def to_json_dict(self) -> dict[str, Any]:
        """The file content without its checksum (plain JSON types)."""
        sensors = {}
        for name, st in sorted(self.sensors.items()):
            sensors[name] = {
                "classifier": dict(st.classifier),
                "frontend_digest": st.frontend_digest,
                "bands": [{"index": b.index, "centre_kmh": b.centre_kmh, "decimation": b.decimation,
                           "bin_lo": b.bin_lo, "bin_hi": b.bin_hi,
                           "log10_h": [[round(float(v), 6) for v in row] for row in b.log10_h]}
                          for b in st.bands],
            }
        return {"format": FORMAT_NAME, "format_version": self.format_version,
                "model_params": dict(self.model_params), "calibration": dict(self.calibration),
                "sensors": sensors}


def _canonical(doc: Mapping[str, Any]) -> bytes:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def checksum_of(doc: Mapping[str, Any]) -> str:
    """``sha256:<hex>`` of the canonical JSON of ``doc`` without its ``checksum`` key."""
    body = {k: v for k, v in doc.items() if k != "checksum"}
    return "sha256:" + hashlib.sha256(_canonical(body)).hexdigest()


def dumps_transfer_tables(tables: TransferTables) -> str:
    """The JSON text of a table file (with checksum)."""
    doc = tables.to_json_dict()
    doc["checksum"] = checksum_of(doc)
    return json.dumps(doc, sort_keys=True, indent=1, allow_nan=False) + "\n"


def save_transfer_tables(tables: TransferTables, path: str | Path) -> Path:
    """Write a table file (JSON with checksum); returns the path."""
    p = Path(path)
    p.write_text(dumps_transfer_tables(tables), encoding="utf-8")
    return p


def _req(mapping: Any, key: str, typ: type | tuple[type, ...], where: str) -> Any:
    if not isinstance(mapping, dict) or key not in mapping:
        raise CalibrationError(f"transfer table file: missing {where}{key!r}")
    v = mapping[key]
    if not isinstance(v, typ) or isinstance(v, bool) and typ is not bool:
        raise CalibrationError(f"transfer table file: {where}{key!r} has the wrong type "
                               f"({type(v).__name__})")
    return v


def tables_from_json_dict(doc: Any) -> TransferTables:
    """Validate a parsed table file and build :class:`TransferTables` (checksum checked)."""
    if not isinstance(doc, dict):
        raise CalibrationError("transfer table file: top level is not a JSON object")
    if doc.get("format") != FORMAT_NAME:
        raise CalibrationError(f"transfer table file: format is {doc.get('format')!r}, "
                               f"expected {FORMAT_NAME!r}")
    version = _req(doc, "format_version", int, "")
    if version != FORMAT_VERSION:
        raise CalibrationError(f"transfer table file: format_version {version} is not supported "
                               f"(this ECU reads {FORMAT_VERSION})")
    want = _req(doc, "checksum", str, "")
    got = checksum_of(doc)
    if want != got:
        raise CalibrationError(f"transfer table file: checksum mismatch (file says {want[:20]}..., "
                               f"content gives {got[:20]}...): corrupt or edited")
    model = _req(doc, "model_params", dict, "")
    calib = _req(doc, "calibration", dict, "")
    sensors_doc = _req(doc, "sensors", dict, "")
    if not sensors_doc:
        raise CalibrationError("transfer table file: no sensors")
    sensors = {}
    for name, sd in sensors_doc.items():
        where = f"sensors.{name}."
        bands = []
        for i, bd in enumerate(_req(sd, "bands", list, where)):
            w = f"{where}bands[{i}]."
            rows = _req(bd, "log10_h", list, w)
            try:
                arr = np.array(rows, dtype=float)
            except (TypeError, ValueError):
                raise CalibrationError(f"transfer table file: {w}log10_h is not a numeric "
                                       "level x bin array") from None
            bands.append(BandTable(index=_req(bd, "index", int, w), centre_kmh=_req(bd, "centre_kmh", int, w),
                                   decimation=_req(bd, "decimation", int, w), bin_lo=_req(bd, "bin_lo", int, w),
                                   bin_hi=_req(bd, "bin_hi", int, w), log10_h=arr))
        sensors[name] = SensorTables(sensor=name, classifier=_req(sd, "classifier", dict, where),
                                     frontend_digest=_req(sd, "frontend_digest", str, where),
                                     bands=tuple(bands))
    return TransferTables(sensors=sensors, model_params=model, calibration=calib, format_version=version)


def loads_transfer_tables(text: str) -> TransferTables:
    """Parse the JSON text of a table file (see :func:`load_transfer_tables`)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"transfer table file is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:  # json parses nested arrays and objects recursively
        raise CalibrationError("transfer table file is not valid JSON (nested too deeply)") from None
    return tables_from_json_dict(doc)


def load_transfer_tables(path: str | Path | None = None, cfg: ClassifierConfig | None = None) -> TransferTables:
    """Load and validate a table file; the packaged default when ``path`` is None.

    With ``cfg`` the tables are also checked against that classifier configuration.

    Raises
    ------
    CalibrationError
        Missing, unreadable, corrupt (bad JSON, checksum), wrong version, or mismatched file;
        the message is one line.
    """
    try:
        if path is None:
            text = resources.files("ecu").joinpath("data", DEFAULT_FILE).read_text(encoding="utf-8")
        else:
            text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"cannot read transfer table file {path or DEFAULT_FILE}: "
                               f"{getattr(exc, 'strerror', None) or exc}") from None
    tables = loads_transfer_tables(text)
    if cfg is not None:
        tables.check_compatible(cfg)
    return tables
