"""Output files opened without following symbolic links: the one helper of every writer.

A writer that opens ``OUT/logs/ecu.stderr`` with ``open(path, "w")`` follows a symbolic link
planted at that name and truncates whatever it points to. :func:`open_output` opens the file
itself with ``O_NOFOLLOW`` (a link at the last component is refused, never followed), refuses
anything that is not a regular file (a FIFO, a device), and with ``replace=False`` creates it
with ``O_EXCL`` (a file that exists, or appears meanwhile, is refused). A folder that holds
outputs is checked with :func:`output_dir` (created if missing, refused if it is a link).
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
from pathlib import Path
from typing import IO

from dbc.link.errors import OutputFileError

__all__ = ["open_output", "write_output_text", "output_dir"]

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


def open_output(path: str | os.PathLike, mode: str = "w", *, replace: bool = True, encoding: str | None = "utf-8",
                errors: str | None = None, newline: str | None = None) -> IO:
    """Open ``path`` for writing (``mode`` ``"w"``, ``"wb"``, ``"a"`` or ``"ab"``), never through a link.

    Parameters
    ----------
    path : path
        The output file.
    mode : str
        Text or binary, write (truncate) or append.
    replace : bool
        True: an existing regular file is truncated (or appended to); False: the file must not
        exist yet (created with ``O_EXCL``).
    encoding, errors, newline : str, optional
        As :func:`open`, text modes only.

    Raises
    ------
    OutputFileError
        ``path`` is a symbolic link, not a regular file, or exists while ``replace`` is False.
    OSError
        Any other reason the file cannot be opened (permissions, a missing folder).
    """
    if mode not in ("w", "wb", "a", "ab"):
        raise ValueError(f"open_output: mode must be w, wb, a or ab, got {mode!r}")
    flags = os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK | _NOFOLLOW | _CLOEXEC
    if "a" in mode:
        flags |= os.O_APPEND
    if not replace:
        flags |= os.O_EXCL
    # no O_TRUNC: the file is truncated below, once it is known to be a regular file
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP or (exc.errno == errno.EEXIST and os.path.islink(path)):
            raise OutputFileError(f"{path} is a symbolic link: an output file is never written through one") \
                from None
        if exc.errno == errno.EEXIST:
            raise OutputFileError(f"{path} exists: not overwritten") from None
        if exc.errno == errno.ENXIO:  # a FIFO nobody reads (O_NONBLOCK)
            raise OutputFileError(f"{path} is not a regular file: not written") from None
        raise
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OutputFileError(f"{path} is not a regular file: not written")
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~os.O_NONBLOCK)
        if replace and "a" not in mode:
            os.ftruncate(fd, 0)
        if "b" in mode:
            return os.fdopen(fd, mode)
        return os.fdopen(fd, mode, encoding=encoding, errors=errors, newline=newline)
    except BaseException:
        os.close(fd)
        raise


def write_output_text(path: str | os.PathLike, text: str, *, replace: bool = True) -> None:
    """Write ``text`` (UTF-8) to ``path`` through :func:`open_output`."""
    with open_output(path, "w", replace=replace) as fh:
        fh.write(text)


def output_dir(path: str | os.PathLike) -> Path:
    """``path`` as a folder for outputs: created (with its parents) if missing.

    Raises
    ------
    OutputFileError
        ``path`` is a symbolic link or exists and is not a folder.
    """
    p = Path(path)
    if p.is_symlink():
        raise OutputFileError(f"{p} is a symbolic link: outputs are never written through one")
    if p.exists() and not p.is_dir():
        raise OutputFileError(f"{p} exists and is not a folder")
    p.mkdir(parents=True, exist_ok=True)
    return p
