"""The ECU's road classifier: the ISO 8608 road level from an accelerometer (or two, fused).

One pipeline (:mod:`ecu.classifier.pipeline`) holds the control flow: input checks and gap
hold (:mod:`~ecu.classifier.gaps`), speed bands, half segments, the ring of segment
spectra, which segments make a window, two passes, the confirmation rule
(:mod:`~ecu.classifier.rules`), halts and invalid outputs. It runs over a kernel set
(:mod:`~ecu.classifier.kernel`): the integer kernels of the ECU
(:mod:`~ecu.classifier.kernels_q` over :mod:`~ecu.classifier.psd_q` and
:mod:`~ecu.classifier.fit_q`) or the float reference (:mod:`~ecu.classifier.kernels_float`
over :mod:`~ecu.classifier.psd_float`); :mod:`~ecu.classifier.classifiers` pairs them into
:class:`RoadClassifierQ` and :class:`RoadClassifierFloat`, and :mod:`~ecu.classifier.fused`
fuses an axle and a body classifier. Around them: the configuration and its speed bands
(:mod:`~ecu.classifier.config`), the outputs (:mod:`~ecu.classifier.types`), the ROM
tables (:mod:`~ecu.classifier.rom`), the transfer-function table file
(:mod:`~ecu.classifier.tables`) and its calibration arithmetic
(:mod:`~ecu.classifier.calib`), the float view of a window (:mod:`~ecu.classifier.view`),
the memory and operation budget (:mod:`~ecu.classifier.budget`) and synthetic test roads
(:mod:`~ecu.classifier.synthetic`).

The names below are importable from the package itself; they load their module on first
use, so importing ``ecu.classifier.types`` alone stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "RoadClassifierQ": "classifiers",
    "RoadClassifierFloat": "classifiers",
    "ClassifierPipeline": "pipeline",
    "FusedClassifier": "fused",
    "FusionConfig": "fused",
    "default_fusion_config": "fused",
    "ClassifierConfig": "config",
    "default_config": "config",
    "band_plan": "config",
    "kmh_to_raw": "config",
    "ClassifierOutput": "types",
    "ClassifierOutputF": "types",
    "WindowDetail": "types",
    "TransferTables": "tables",
    "load_transfer_tables": "tables",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ecu.classifier' has no attribute {name!r}")
    return getattr(importlib.import_module(f"ecu.classifier.{module}"), name)
