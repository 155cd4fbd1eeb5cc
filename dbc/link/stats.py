"""A node's final stats: frame counts by message name, written as one JSON document."""

from __future__ import annotations

import json
import os
import sys
from typing import IO


def id_names() -> dict[int, str]:
    """Arbitration ID -> message name of the matrix."""
    from dbc import FRAME_IDS

    return {fid: name for name, fid in FRAME_IDS.items()}


def named_counts(counts: dict[int, int]) -> dict[str, int]:
    """``{id: n}`` -> ``{message name (or hex id): n}``."""
    names = id_names()
    return {names.get(i, f"0x{i:03X}"): n for i, n in sorted(counts.items())}


def max_rss_kib() -> int | None:
    """Peak resident memory of this process [KiB]: ``VmHWM`` of ``/proc/self/status`` (Linux;
    getrusage's ru_maxrss keeps the peak of the process before its exec, the parent's copy
    a child was forked from), else ru_maxrss, else None."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource

        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    except (ImportError, OSError, ValueError):
        return None


def emit_stats(stats: dict, path: str | None, stream: IO[str] | None = None) -> None:
    """Write the final stats as JSON to ``path`` (atomically: a reader never sees half a file)
    or as one line on ``stream`` (default stdout)."""
    text = json.dumps(stats, sort_keys=True)
    if path:
        from dbc.link.outfile import open_output

        tmp = f"{path}.tmp{os.getpid()}"
        # a new file (never through a link planted at its name); the rename replaces a link
        # at ``path`` itself, never what it points to
        with open_output(tmp, "w", replace=False) as fh:
            fh.write(text + "\n")
        os.replace(tmp, path)
    else:
        out = stream or sys.stdout
        out.write(text + "\n")
        out.flush()
