"""Errors of the ecu package.

Runtime faults of the ECU (bad frames, stale data, absurd inputs) never raise: they become
fault bits and a safe output. These exceptions are for configuration and load time only.
"""


class EcuError(Exception):
    """Base class of every error raised by :mod:`ecu`."""


class ConfigError(EcuError, ValueError):
    """An ECU configuration value is unknown, of the wrong type or out of range."""


class CalibrationError(EcuError, ValueError):
    """A calibration (transfer-function table) file is corrupt, of the wrong version or mismatched."""
