"""Errors of the plant package.

Every error derives from :class:`PlantError` and also from the matching builtin, so
callers may catch either (the python-can convention).
"""


class PlantError(Exception):
    """Base class of every error raised by :mod:`plant`."""


class ParameterError(PlantError, ValueError):
    """A parameter or scenario value is unknown, of the wrong type, non-finite or out of range.

    The message always names the offending field.
    """


class SimulationError(PlantError, ArithmeticError):
    """The simulation went non-finite; the message says at which time and in which state."""


class KernelError(PlantError, RuntimeError):
    """The compiled kernels were asked for and cannot run here (numba does not import)."""
