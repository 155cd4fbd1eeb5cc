"""The kernel interface of the road classifier: what differs between the integer ECU and
its float reference.

:class:`ecu.classifier.pipeline.ClassifierPipeline` owns every decision (input checks, gap
hold, speed band, half segments, the ring of segment spectra, which segments make a window,
the two passes, the confirmation rule, halts and invalid outputs) and calls a kernel set
for the arithmetic only: FIR decimation, one segment's spectrum, the window's log PSD, one
pass's fit and costs, and the fusion of two estimates. Two sets implement it:
:class:`ecu.classifier.kernels_q.IntegerKernels` (the ECU: Q formats, CMSIS-DSP
``arm_rfft_q31``, block floating point, log2 tables) and
:class:`ecu.classifier.kernels_float.FloatKernels` (numpy/scipy float64). Back-to-back
tests hold the two sets to each other kernel by kernel and through the one pipeline. A
third, :class:`ecu.classifier.kernels_compiled.CompiledIntegerKernels`, is the integer set
with its arithmetic compiled (numba, the ``compiled`` kernels of :mod:`ecu.kernels`), held
to the integer set bit for bit.
"""

from __future__ import annotations

from typing import Any, Protocol, Sequence

from ecu.classifier.config import Band
from ecu.classifier.types import ClassifierOutput, WindowDetail


class Decimator(Protocol):
    """Anti-alias FIR and decimation by D of the raw acceleration, one input per call."""

    decimation: int

    def push(self, a_raw: int) -> Any:
        """Feed one raw int16 sample; the decimated output every D-th call once the delay
        line is full, else None."""


class Fit(Protocol):
    """One estimate: a pass's line fit and ISO costs, or the fused line of two estimates."""

    level: int
    """Argmin of the 8 ISO costs (lowest index on ties)."""

    @property
    def error_q6(self) -> int:
        """Cost of :attr:`level`, LSB 2^-6, saturated to uint16 (``ClassifierOutput.error_q6``)."""

    @property
    def log_gd_q10(self) -> int:
        """log10 Gd(n0) of the best ISO-slope line, LSB 2^-10, int16."""

    def cost_gain_q6(self, level: int) -> int | float:
        """``cost[level] - cost[self.level]`` in LSB 2^-6 (the confirmation rule's gain)."""

    def log_gd_delta_q10(self, ref: Any) -> int | float:
        """``log10 Gd(n0)`` of this estimate minus that of ``ref`` (same kernel set), LSB
        2^-10 decades (the change detector's deviation, :mod:`ecu.classifier.change`)."""

    def output_extras(self) -> dict[str, Any]:
        """Fields the kernel set's output type adds to :class:`ClassifierOutput` (or none)."""


class ClassifierKernels(Protocol):
    """The arithmetic of one classifier (see the module docstring).

    A kernel set is built for one configuration and its transfer tables and keeps the ring
    of ``k_max`` segment spectra in its own number format; the pipeline decides which slot
    a spectrum goes to and which slots make a window.
    """

    name: str
    """"q" (integer, the ECU) or "float" (the reference)."""
    output_type: type[ClassifierOutput]
    """The output class this set's pipeline returns."""

    def decimator(self, decimation: int) -> Decimator:
        """A fresh FIR decimator for ``decimation`` (zero delay line)."""

    def store_spectrum(self, slot: int, segment: Sequence[Any], band: Band) -> None:
        """The Hann-tapered power spectrum of one segment of N decimated samples into ``slot``."""

    def window(self, slots: list[int], band: Band, a: int, z: int, v_raw: int) -> Any | None:
        """Welch average of the spectra in ``slots`` over ring bins ``a:z``, in log, with the
        K-segment bias correction; None when a bin has no power."""

    def fit(self, window: Any, level: int) -> Fit | None:
        """One pass: minus log H of ``level``, spatial PSD, least-squares line and ISO
        costs; None when the fit is degenerate."""

    def window_detail(self, window: Any, fit: Fit, table_level: int) -> WindowDetail:
        """The per-bin road PSD and line of a pass, as floats (debug and study view)."""

    def fuse(self, outputs: Sequence[ClassifierOutput]) -> Fit:
        """The ISO-slope line through the mean log10 Gd(n0) of valid outputs and its costs."""
