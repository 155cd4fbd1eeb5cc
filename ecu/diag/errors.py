"""Errors of the diagnostic core (load time only: bus input never raises)."""

from ecu.errors import EcuError


class DiagError(EcuError, ValueError):
    """A diagnostic setting or an NVM image field is out of range or malformed."""
