"""Which implementation runs the ECU's per-cycle integer work: the pure-Python reference or
the compiled (numba) kernels, bit for bit the same output.

``"auto"`` takes the compiled kernels when numba imports, else the pure ones; ``"compiled"``
without numba is an error (:class:`KernelsError`, one line at the command line); ``"pure"``
never imports numba. The app (:class:`ecu.app.EcuApp`) resolves the choice once and reports
it (``EcuApp.kernels``, the node's stats). The choice is an argument of the app, not a field
of :class:`ecu.config.EcuConfig`: it changes how the integers are computed, never which, so
it is no calibration and no part of a configuration file; it belongs to the host.
"""

from __future__ import annotations

from typing import Any

from dbc import kernels as _choice
from ecu.errors import EcuError

#: the values of the app's ``kernels`` argument and of ``--kernels``
KERNEL_CHOICES = _choice.KERNEL_CHOICES
numba_available = _choice.numba_available


class KernelsError(EcuError, ValueError):
    """The compiled kernels were asked for and cannot run (numba missing), or an unknown choice."""


def resolve_kernels(choice: str) -> str:
    """``"pure"`` or ``"compiled"`` for a choice of :data:`KERNEL_CHOICES` (:func:`dbc.kernels.resolve`).

    Raises
    ------
    KernelsError
        An unknown choice, or ``"compiled"`` without numba.
    """
    return _choice.resolve(choice, bad_choice=KernelsError, missing=KernelsError)


def controller_for(config: Any, kernels: str):
    """The controller of a resolved ``kernels`` (``"pure"`` or ``"compiled"``).

    The compiled one refuses (ConfigError) damper constants outside its int64 proof's
    bounds (:mod:`ecu.controller_kernel`): the app asked with ``"auto"`` then takes the pure
    one (:func:`compiled_fits`).
    """
    if kernels == "compiled":
        from ecu.controller_compiled import HybridControllerCompiled

        return HybridControllerCompiled(config)
    from ecu.controller import HybridControllerQ

    return HybridControllerQ(config)


def compiled_fits(config: Any) -> bool:
    """Whether the compiled controller takes ``config`` (see :func:`controller_for`)."""
    from ecu.controller_compiled import compiled_bounds_ok

    return compiled_bounds_ok(config)


def resolve_for(choice: str, config: Any) -> str:
    """:func:`resolve_kernels`, and ``"auto"`` falls back to ``"pure"`` for a configuration
    the compiled kernels do not take (``"compiled"`` then raises at construction)."""
    kernels = resolve_kernels(choice)
    if kernels == "compiled" and choice == "auto" and not compiled_fits(config):
        return "pure"
    return kernels
