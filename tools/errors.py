"""Errors raised by the command line layer."""


class CliError(Exception):
    """Bad command-line input: reported as one line and a non-zero exit."""


class UsageError(CliError, ValueError):
    """An argument value that is out of range or inconsistent with another."""
