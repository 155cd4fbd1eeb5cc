"""Errors of the node runtime (:mod:`dbc.link`)."""

from dbc.errors import DbcError


class LinkError(DbcError):
    """Base class of every error raised by :mod:`dbc.link` itself (python-can raises its own)."""


class OptionError(LinkError, ValueError):
    """A bus or node option out of range, or inconsistent with another."""


class BusOpenError(LinkError, ConnectionError):
    """The bus the options select cannot be opened; the message names the bus and the reason."""
