"""A node that prepares while its peers start, and joins the bus only when told to.

``cdc-sil run`` starts the plant process at the same time as the ECU and the logger, so that
the plant's start-up (imports, the road, the kernels) overlaps theirs, but a lockstep plant
must not send its first cycle before the ECU and the logger are on the bus (the frames would
be lost and the log would differ). The plant is given ``--start-after FILE``: it builds its
app, then waits here until the supervisor creates FILE (once the ECU and the logger are
ready), and only then opens its bus. The supervisor stops the plant as any other child if a
peer fails meanwhile; the timeout is this node's own guard against a supervisor gone.
"""

from __future__ import annotations

import os
import time

from dbc.link.errors import OptionError

#: how often the file is looked for [s]: a fraction of a node's start-up, not a cycle
POLL_S = 0.01


def wait_for_start(path: str | os.PathLike, timeout_s: float) -> float:
    """Block until ``path`` exists; the seconds waited.

    Raises
    ------
    OptionError
        ``path`` did not appear within ``timeout_s`` (the node exits with one line).
    """
    t0 = time.monotonic()
    deadline = t0 + timeout_s
    while not os.path.exists(path):
        if time.monotonic() > deadline:
            raise OptionError(f"--start-after {path}: not created within {timeout_s:g} s")
        time.sleep(POLL_S)
    return time.monotonic() - t0
