"""Realtime priority for a node process (SCHED_FIFO), where the system grants it."""

from __future__ import annotations

import os


def set_realtime_priority(priority: int, pid: int = 0) -> str:
    """Ask for SCHED_FIFO at ``priority`` (1..99) for process ``pid`` (0: this one); returns what happened.

    HIL rigs run their cyclic tasks this way: a sleeping FIFO task preempts ordinary work the
    moment its timer fires, which is what bounds the cycle jitter on a busy machine. Without
    the privilege (CAP_SYS_NICE / rtprio limit) the node keeps the normal scheduler.
    """
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO not available on this platform: normal scheduling"
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, ValueError) as exc:
        return f"SCHED_FIFO {priority} refused ({exc}): normal scheduling"
    return f"SCHED_FIFO priority {priority}"
