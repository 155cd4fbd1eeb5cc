"""Which implementation of the plant's per-cycle numeric work runs: pure Python or compiled.

The pure-Python path (:class:`plant.simulate.HalfCarPlant`'s closures) is the reference;
the compiled path (:mod:`plant.kernels.halfcar`, numba, the ``fast`` extra) is a second
implementation of the same arithmetic in the same order, proven bit for bit equal by the
tests. Importing this package never imports numba: only selecting the compiled path does.
"""

from __future__ import annotations

from dbc import kernels as _choice
from plant.errors import KernelError, ParameterError

KERNEL_CHOICES = _choice.KERNEL_CHOICES
numba_available = _choice.numba_available


def resolve_kernels(kernels: str) -> str:
    """``"pure"`` or ``"compiled"`` for a ``kernels`` option (:func:`dbc.kernels.resolve`).

    Raises
    ------
    ParameterError
        ``kernels`` is not one of :data:`KERNEL_CHOICES`.
    KernelError
        ``"compiled"`` was asked for and numba does not import.
    """
    return _choice.resolve(kernels, bad_choice=ParameterError, missing=KernelError)
