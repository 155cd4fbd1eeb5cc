"""The output rule of every command: where outputs go, and what is never overwritten.

- A command that writes a folder (``run``, ``fuzz``, ``study ...``) writes ``out/COMMAND``
  by default (``out/run``, ``out/fuzz``, ``out/study_NAME``) and refuses a ``--out`` folder
  that is not empty unless ``--force`` is given (then it replaces the files it writes there).
- A command that writes one file refuses an existing file unless ``--force``.
- No output is written through a symbolic link (:mod:`dbc.link.outfile`), ``--force`` or not.
- ``--jobs`` is at most the CPUs this process may use, unless ``--force``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from dbc.link.outfile import output_dir
from tools.errors import UsageError

__all__ = ["OUTPUT_RULE", "default_out", "add_force_argument", "prepare_output_folder", "check_output_file",
           "check_jobs", "usable_cpus"]

#: the rule as --help states it
OUTPUT_RULE = ("Outputs: a folder command writes out/COMMAND by default (out/run, out/fuzz, out/study_NAME) "
               "and refuses a --out folder that is not empty, a file command refuses an existing file, "
               "unless --force is given; no output is ever written through a symbolic link. --jobs is at "
               "most the number of usable CPUs unless --force.")


def default_out(command: str) -> Path:
    """The default output folder of ``command``: ``out/COMMAND``."""
    return Path("out") / command


def add_force_argument(parser: argparse.ArgumentParser, what: str = "write into a non-empty --out folder, "
                       "replacing the files this command writes there") -> None:
    """``--force``: the one override of the output rule (and of the --jobs bound)."""
    parser.add_argument("--force", action="store_true", help=f"{what} (see the output rule in cdc-sil --help)")


def prepare_output_folder(path: str | os.PathLike, force: bool) -> Path:
    """The ``--out`` folder, created if missing; a non-empty one only with ``force``.

    Raises
    ------
    UsageError
        The folder is not empty and ``force`` is False.
    dbc.link.errors.OutputFileError
        It is a symbolic link or not a folder.
    """
    p = output_dir(path)
    if not force and any(p.iterdir()):
        raise UsageError(f"--out {p} is not empty: give an empty or new folder, or --force to write into it")
    return p


def check_output_file(path: str | os.PathLike, force: bool) -> Path:
    """An output file path: one that exists only with ``force``; never a symbolic link."""
    from dbc.link.errors import OutputFileError

    p = Path(path)
    if p.is_symlink():
        raise OutputFileError(f"{p} is a symbolic link: an output file is never written through one")
    if p.exists() and not force:
        raise UsageError(f"{p} exists: give another file, or --force to overwrite it")
    return p


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity where known)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_jobs(jobs: int, force: bool, flag: str = "--jobs") -> int:
    """``jobs`` >= 1 and, unless ``force``, at most :func:`usable_cpus`."""
    if jobs < 1:
        raise UsageError(f"{flag} must be >= 1, got {jobs}")
    n = usable_cpus()
    if jobs > n and not force:
        raise UsageError(f"{flag} {jobs} is more than the {n} CPUs usable here: give at most {n}, or --force")
    return jobs
