"""The event announcer: one stderr line per peer or bus event, as it happens."""

from __future__ import annotations

import sys
from typing import IO, Callable


def announcer(node: str, stream: IO[str] | None = None) -> Callable[[dict], None]:
    """A callback that prints one line per peer/bus event (``NODE: EVENT at t=T s: detail``),
    for supervisors and people watching stderr."""

    def announce(ev: dict) -> None:
        out = stream or sys.stderr
        where = f" at t={ev['t_s']:.3f} s" if "t_s" in ev else ""
        out.write(f"{node}: {ev['event']}{where}: {ev.get('detail', '')}\n")
        out.flush()

    return announce
