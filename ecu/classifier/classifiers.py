"""The two road classifiers: the one pipeline with the integer kernels (the ECU's) and with
the float kernels (the reference the back-to-back tests hold it to)."""

from __future__ import annotations

from ecu.classifier.config import ClassifierConfig
from ecu.classifier.kernels_float import FloatKernels
from ecu.classifier.kernels_q import IntegerKernels
from ecu.classifier.pipeline import ClassifierPipeline
from ecu.classifier.tables import TransferTables

#: The kernel sets by name (``ClassifierKernels.name``).
KERNEL_SETS = {IntegerKernels.name: IntegerKernels, FloatKernels.name: FloatKernels}


class RoadClassifierQ(ClassifierPipeline):
    """The ECU's integer ISO 8608 road classifier fed one sample per control cycle.

    Parameters
    ----------
    config : ClassifierConfig
        Pipeline settings (sensor, window, bands, confirmation rule ...).
    tables : TransferTables
        Calibrated H tables; checked against ``config`` here (raises
        :class:`ecu.errors.CalibrationError` on a mismatch, the only exception this class
        raises, and only at construction).
    kernels : str
        ``"pure"`` (default): :class:`IntegerKernels`; ``"compiled"``: their numba twin
        :class:`ecu.classifier.kernels_compiled.CompiledIntegerKernels`, the same integers
        (a resolved choice, :mod:`ecu.kernels`).
    """

    def __init__(self, config: ClassifierConfig, tables: TransferTables, kernels: str = "pure") -> None:
        if kernels == "compiled":
            from ecu.classifier.kernels_compiled import CompiledIntegerKernels

            super().__init__(config, CompiledIntegerKernels(config, tables))
        else:
            super().__init__(config, IntegerKernels(config, tables))


class RoadClassifierFloat(ClassifierPipeline):
    """Float reference of :class:`RoadClassifierQ` (same constructor, API and decisions;
    outputs are :class:`ecu.classifier.types.ClassifierOutputF`)."""

    def __init__(self, config: ClassifierConfig, tables: TransferTables) -> None:
        super().__init__(config, FloatKernels(config, tables))
