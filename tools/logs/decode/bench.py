"""Decode throughput against ``cantools decode`` on the same log, and a synthetic log writer."""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

def _cantools_command() -> list[str]:
    """The cantools console script next to this interpreter (the venv's), else on PATH."""
    here = Path(sys.executable).with_name("cantools")
    if here.exists():
        return [str(here)]
    found = shutil.which("cantools")
    if found:
        return [found]
    return [sys.executable, "-m", "cantools"]


def write_synthetic_log(path: str | Path, db, n_frames: int, seed: int = 0,
                        channel: str = "vcan0", t0_s: int = 1_700_000_000) -> int:
    """Write ``n_frames`` frames of the DBC's messages in python-can's ``.log`` format.

    Each message appears at its ``GenMsgCycleTime`` (100 ms when the DBC has none) with
    random payload bytes of the DBC length, so every signal takes random raw values; the
    lines are ``(SECONDS.MICROS) CHANNEL ID#DATA R``, byte-identical to what
    ``can.Logger`` writes. Returns the number of frames written.
    """
    rng = np.random.default_rng(seed)
    msgs = list(db.messages)
    cycles_ms = np.array([m.cycle_time or 100 for m in msgs], dtype=np.float64)
    rate = (1000.0 / cycles_ms).sum()
    duration_ms = n_frames / rate * 1000.0 + cycles_ms.max()
    ts_list, which = [], []
    for i, c in enumerate(cycles_ms):
        t = np.arange(0.0, duration_ms, c) + rng.uniform(0, c)
        ts_list.append(t)
        which.append(np.full(t.size, i))
    t_ms = np.concatenate(ts_list)
    msg_i = np.concatenate(which)
    order = np.argsort(t_ms, kind="stable")[:n_frames]
    t_us = np.rint(t_ms[order] * 1000).astype(np.int64)
    msg_i = msg_i[order]
    prefixes = []
    for m in msgs:
        ident = f"{m.frame_id:08X}" if m.is_extended_frame else f"{m.frame_id:03X}"
        prefixes.append(f" {channel} {ident}#")
    with open(path, "w", encoding="ascii", newline="\n") as f:
        step = 200_000
        for a in range(0, order.size, step):
            sl = slice(a, a + step)
            us = t_us[sl]
            mi = msg_i[sl]
            lines = []
            data = rng.integers(0, 256, size=(us.size, 8), dtype=np.uint8)
            hexes = [row.tobytes().hex().upper() for row in data]
            for u, k, h in zip(us.tolist(), mi.tolist(), hexes):
                lines.append(f"({t0_s + u // 1_000_000:010d}.{u % 1_000_000:06d})"
                             f"{prefixes[k]}{h[:2 * msgs[k].length]} R\n")
            f.write("".join(lines))
    return int(order.size)


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def measure_decode_throughput(log_path: str | Path, dbc_path: str | Path,
                              cantools_timeout_s: float = 3600.0) -> dict:
    """Time our decode and ``cantools decode DBC < LOG`` on the same log, one run each.

    Ours runs in this process (``decode_log`` into a temporary CSV, one process, the DBC
    load included) and as a process (``python -m tools.cli decode``, interpreter start-up
    and imports included); cantools runs as its console script with its output to
    ``/dev/null`` (start-up included). Wall time and CPU time are both recorded: on a
    loaded machine the wall-time ratio drifts with whatever else runs, the CPU-time ratio
    much less.

    Returns
    -------
    dict
        ``frames``; for ``ours``, ``ours_cli`` and ``cantools``: ``*_s`` (wall),
        ``*_cpu_s`` and ``*_frames_per_s`` (wall-based); ``ratio`` (ours in-process over
        cantools, wall frames/s), ``ratio_cli`` (both as processes), ``ratio_cpu`` (ours
        in-process over cantools, CPU seconds).
    """
    import cantools

    from tools.logs.decode.decoder import decode_log

    log_path, dbc_path = Path(log_path), Path(dbc_path)
    with tempfile.TemporaryDirectory(prefix="cdc-sil-decode-") as tmp:
        csv_path = Path(tmp) / "out.csv"
        t0, c0 = time.perf_counter(), time.process_time()
        db = cantools.database.load_file(str(dbc_path), strict=True)
        stats = decode_log(log_path, csv_path, db)
        ours_s, ours_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        t0, c0 = time.perf_counter(), _children_cpu_s()
        subprocess.run([sys.executable, "-m", "tools.cli", "decode", str(log_path),
                        "--dbc", str(dbc_path), "--out", str(csv_path), "--quiet", "--force"],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        cli_s, cli_cpu_s = time.perf_counter() - t0, _children_cpu_s() - c0
    t0, c0 = time.perf_counter(), _children_cpu_s()
    with open(log_path, "rb") as src, open(os.devnull, "wb") as sink:
        subprocess.run(_cantools_command() + ["decode", str(dbc_path)], stdin=src,
                       stdout=sink, stderr=subprocess.DEVNULL, check=True,
                       timeout=cantools_timeout_s)
    ct_s, ct_cpu_s = time.perf_counter() - t0, _children_cpu_s() - c0
    frames = stats.frames
    return {
        "frames": frames,
        "ours_s": ours_s, "ours_cpu_s": ours_cpu_s, "ours_frames_per_s": frames / ours_s,
        "ours_cli_s": cli_s, "ours_cli_cpu_s": cli_cpu_s,
        "ours_cli_frames_per_s": frames / cli_s,
        "cantools_s": ct_s, "cantools_cpu_s": ct_cpu_s,
        "cantools_frames_per_s": frames / ct_s,
        "ratio": ct_s / ours_s,
        "ratio_cli": ct_s / cli_s,
        "ratio_cpu": ct_cpu_s / ours_cpu_s if ours_cpu_s > 0 else float("inf"),
    }
