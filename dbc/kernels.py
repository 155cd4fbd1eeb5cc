"""The choice both nodes make once: their per-cycle numeric work pure-Python or compiled.

The pure-Python kernels are the reference; the compiled ones (numba, the ``fast`` extra) are
a second implementation of the same arithmetic, bit for bit the same output (docs/speed.md).
The plant (:mod:`plant.kernels`) and the ECU (:mod:`ecu.kernels`) each resolve a ``kernels``
option with :func:`resolve`, raising their own error classes. Importing this module never
imports numba: only asking whether it is there does.
"""

from __future__ import annotations

#: the accepted values of a ``kernels`` option (``--kernels`` of the nodes and of ``cdc-sil run``)
KERNEL_CHOICES = ("auto", "pure", "compiled")

#: what a user without numba is told
MISSING = "kernels 'compiled' needs numba, which does not import here: pip install 'cdc-sil[fast]', " \
          "or use kernels 'auto' or 'pure'"


def numba_available() -> bool:
    """True if ``import numba`` works (it is imported then: the compiled path needs it anyway)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def resolve(choice: str, *, bad_choice: type[Exception], missing: type[Exception]) -> str:
    """``"pure"`` or ``"compiled"`` for a ``kernels`` option.

    ``"auto"`` is compiled iff numba imports; ``"pure"`` never imports it.

    Raises
    ------
    bad_choice
        ``choice`` is not one of :data:`KERNEL_CHOICES`.
    missing
        ``"compiled"`` was asked for and numba does not import.
    """
    if choice not in KERNEL_CHOICES:
        raise bad_choice(f"kernels must be one of {', '.join(KERNEL_CHOICES)}, got {choice!r}")
    if choice == "pure":
        return "pure"
    if numba_available():
        return "compiled"
    if choice == "compiled":
        raise missing(MISSING)
    return "pure"
