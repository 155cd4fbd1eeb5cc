"""Errors of the SIL hub."""


class HubError(Exception):
    """Base class of every error raised by :mod:`tools.hub`."""


class HubConfigError(HubError, ValueError):
    """A hub limit or address that is out of range; the message names the field."""


class NonLoopbackRefusedError(HubError, PermissionError):
    """A bind to an address other than loopback without the explicit allow flag."""
