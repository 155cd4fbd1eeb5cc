"""Which implementation of the plant's per-cycle numeric work runs: pure Python or compiled.

The pure-Python path (:class:`plant.simulate.HalfCarPlant`'s closures) is the reference;
the compiled path (:mod:`plant.kernels.halfcar`, numba, the ``fast`` extra) is a second
implementation of the same arithmetic in the same order, proven bit for bit equal by the
tests. Importing this package never imports numba: only selecting the compiled path does.
"""

from __future__ import annotations

from plant.errors import KernelError, ParameterError

#: the accepted values of a ``kernels`` option
KERNEL_CHOICES = ("auto", "pure", "compiled")


def numba_available() -> bool:
    """True if ``import numba`` works (it is imported here: that is the test)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_kernels(kernels: str) -> str:
    """``"pure"`` or ``"compiled"`` for a ``kernels`` option.

    ``"auto"`` is compiled iff numba imports; ``"compiled"`` without numba raises.

    Raises
    ------
    ParameterError
        ``kernels`` is not one of :data:`KERNEL_CHOICES`.
    KernelError
        ``"compiled"`` was asked for and numba does not import.
    """
    if kernels not in KERNEL_CHOICES:
        raise ParameterError(f"kernels must be one of {', '.join(KERNEL_CHOICES)}, got {kernels!r}")
    if kernels == "pure":
        return "pure"
    if numba_available():
        return "compiled"
    if kernels == "compiled":
        raise KernelError("kernels 'compiled' needs numba, which does not import here: "
                          "pip install 'cdc-sil[fast]', or use kernels 'auto' or 'pure'")
    return "pure"
