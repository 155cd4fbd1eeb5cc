"""Errors of the dbc package (CAN matrix, codecs, E2E)."""


class DbcError(Exception):
    """Base class of every error raised by :mod:`dbc`."""


class DatabaseLoadError(DbcError, ValueError):
    """The DBC file does not load in strict mode."""


class CodecError(DbcError, ValueError):
    """A frame cannot be encoded or decoded (unknown message, wrong length, bug in the caller)."""
