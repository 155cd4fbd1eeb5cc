"""The one check of a log path given to replay or decode (CLI and library alike).

A log must be an existing regular file: a missing path and, say, ``/dev/null``, a directory
or a FIFO are different mistakes and are named differently. An existing regular file of
0 bytes is valid input, an empty log (no frames). Where a reader takes a stream of candump
``-L`` text (``cdc-sil decode``), ``-`` (standard input), a FIFO and a socket are valid too
(``streams=True``): ``candump -L can0 | cdc-sil decode -``.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a file"


#: the path that names standard input
STDIN = "-"


def is_stream(path: str | os.PathLike) -> bool:
    """True for ``-`` (standard input) and for a FIFO or a socket (read as they come)."""
    if str(path) == STDIN:
        return True
    try:
        mode = Path(path).stat().st_mode
    except OSError:
        return False
    return stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode)


def log_path_problem(path: str | os.PathLike, *, streams: bool = False) -> str | None:
    """Why ``path`` cannot be read as a log (one line naming it), or None if it can.

    With ``streams``, ``-`` and FIFOs/sockets are readable too (see the module doc).
    """
    if streams and str(path) == STDIN:
        return None
    p = Path(path)
    try:
        st = p.stat()  # follows symlinks: a dangling link does not exist
    except FileNotFoundError:
        return f"{p}: no such log file (the path does not exist)"
    except NotADirectoryError:
        return f"{p}: no such log file (a parent is not a directory)"
    except OSError as exc:
        return f"{p}: cannot be read: {exc.strerror or exc}"
    if streams and (stat.S_ISFIFO(st.st_mode) or stat.S_ISSOCK(st.st_mode)):
        return None
    if not stat.S_ISREG(st.st_mode):
        also = ", a pipe or '-' for standard input" if streams else ""
        return f"{p}: is not a regular file ({_kind(st.st_mode)}); a log must be a regular file{also}"
    return None


def check_log_path(path: str | os.PathLike, error: type[Exception] = ValueError, *,
                   streams: bool = False) -> Path:
    """``path`` as a Path if it is a readable log's path, else ``error(message)``."""
    problem = log_path_problem(path, streams=streams)
    if problem is not None:
        raise error(problem)
    return Path(path)
