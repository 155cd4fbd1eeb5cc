"""Errors of the node runtime (:mod:`dbc.link`)."""

from dbc.errors import DbcError


class LinkError(DbcError):
    """Base class of every error raised by :mod:`dbc.link` itself (python-can raises its own)."""


class OptionError(LinkError, ValueError):
    """A bus or node option out of range, or inconsistent with another."""


class BusOpenError(LinkError, ConnectionError):
    """The bus the options select cannot be opened; the message names the bus and the reason."""


class OutputFileError(LinkError, OSError):
    """An output file that is not written: a symbolic link, not a regular file, or one that
    exists where a new file is asked for; the message names the file."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else super().__str__()
