"""The one check of a log path given to replay or decode (CLI and library alike).

A log must be an existing regular file: a missing path and, say, ``/dev/null``, a directory
or a FIFO are different mistakes and are named differently. An existing regular file of
0 bytes is valid input, an empty log (no frames).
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


def log_path_problem(path: str | os.PathLike) -> str | None:
    """Why ``path`` cannot be read as a log (one line naming it), or None if it can."""
    p = Path(path)
    try:
        st = p.stat()  # follows symlinks: a dangling link does not exist
    except FileNotFoundError:
        return f"{p}: no such log file (the path does not exist)"
    except NotADirectoryError:
        return f"{p}: no such log file (a parent is not a directory)"
    except OSError as exc:
        return f"{p}: cannot be read: {exc.strerror or exc}"
    if not stat.S_ISREG(st.st_mode):
        return f"{p}: is not a regular file ({_kind(st.st_mode)}); a log must be a regular file"
    return None


def check_log_path(path: str | os.PathLike, error: type[Exception] = ValueError) -> Path:
    """``path`` as a Path if it is a readable log file's path, else ``error(message)``."""
    problem = log_path_problem(path)
    if problem is not None:
        raise error(problem)
    return Path(path)
