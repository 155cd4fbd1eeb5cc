"""A lockstep SIL run with an attacker on its hub: the processes, the attacker's thread, the log.

:func:`run_with_attacker` starts a hub (127.0.0.1, ephemeral port), a lockstep logger, the ECU
and then the plant as processes (:class:`tools.sil.launcher.SilLauncher`), and an attacker: a
raw socketcand client (:class:`tools.hub.rawclient.RawClient`) in a thread of this process
that reads every frame on the bus and answers with what its :class:`Attacker` object returns.
Everything is bounded: the plant's simulated duration, the attacker's frame budget, and
wall-clock timeouts on every wait; every process and the client are stopped before it returns.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

#: lockstep cycle [s]
CYCLE_S = 0.002


class Attacker:
    """What an attack does with each frame it sees on the bus (subclass and override)."""

    #: most frames it may send in a run
    budget = 20_000

    def __init__(self) -> None:
        self.sent = 0
        self.first_cycle: int | None = None  # plant cycle of its first frame
        self.payloads: set[tuple[int, bytes]] = set()  # (ID, data) of every frame it made up
        self.copies: set[tuple[int, bytes]] = set()  # (ID, data) of frames it copied from the bus

    def on_frame(self, can_id: int, data: bytes) -> list[tuple[int, bytes]]:
        """Frames to send now for one frame seen (ID, payload)."""
        return []

    def note(self, cycle: int | None, frames: list[tuple[int, bytes]], copied: bool = False) -> None:
        for f in frames:
            (self.copies if copied else self.payloads).add(f)
        if frames and self.first_cycle is None and cycle is not None:
            self.first_cycle = cycle


@dataclass
class AttackRun:
    """What one run left: its files and the attacker."""

    out: Path
    attacker: Attacker
    plant: dict = field(default_factory=dict)
    ecu: dict = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)

    @property
    def log(self) -> Path:
        return self.out / "bus.log"


def _parse_frame(element: bytes) -> tuple[int, bytes] | None:
    parts = element.strip(b"<> ").split(b" ")
    if len(parts) < 3 or parts[0] != b"frame":
        return None
    try:
        can_id = int(parts[1], 16)
        data = bytes.fromhex(parts[3].decode()) if len(parts) > 3 and parts[3] else b""
    except ValueError:
        return None
    if len(parts[1]) > 3:  # a 29-bit ID: not one of the matrix's
        return None
    return can_id, data


def _attack_loop(port: int, attacker: Attacker, stop: threading.Event, ready: threading.Event,
                 errors: list[str]) -> None:
    from tools.hub.rawclient import RawClient

    try:
        with RawClient("127.0.0.1", port, timeout_s=5.0) as client:
            client.handshake()
            ready.set()
            while not stop.is_set():
                try:
                    element = client.read_element(timeout_s=0.05)
                except TimeoutError:
                    continue
                parsed = _parse_frame(element)
                if parsed is None:
                    continue
                out = attacker.on_frame(*parsed)
                if out and attacker.sent < attacker.budget:
                    out = out[: attacker.budget - attacker.sent]
                    for can_id, data in out:
                        client.send_frame(can_id, data)
                    attacker.sent += len(out)
    except (OSError, ConnectionError, AssertionError) as exc:
        if not stop.is_set():
            errors.append(f"attacker: {type(exc).__name__}: {exc}")
    finally:
        ready.set()


def run_with_attacker(out: Path, attacker: Attacker, *, duration_s: float = 4.0, seed: int = 1,
                      secoc_key_file: Path | None = None, trace_file: Path | None = None,
                      startup_timeout_s: float = 60.0, progress=None) -> AttackRun:
    """One lockstep SIL run of the built-in scenario (cut to ``duration_s``) with ``attacker``
    (``trace_file``: the plant's per-cycle trace, with the valve targets it kept)."""
    import json

    from tools.sil.launcher import SilLauncher, hub_bus

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("bus.log", "plant.json", "ecu.json", "logger.json", "hub.port", "trace.npz"):
        (out / stale).unlink(missing_ok=True)
    key = str(secoc_key_file) if secoc_key_file is not None else None
    run = AttackRun(out, attacker)
    stop = threading.Event()
    ready = threading.Event()
    th = None
    with SilLauncher(out / "logs", progress=progress) as sil:
        try:
            hub = sil.start_hub(port_file=out / "hub.port")
            port = sil.wait_hub(hub, startup_timeout_s)
            bus = hub_bus(port)
            logger = sil.start_logger(log_file=out / "bus.log", lockstep=True, stats_file=out / "logger.json",
                                      bus=bus)
            ecu = sil.start_ecu(mode="lockstep", stats_file=out / "ecu.json", peer_timeout_s=3.0, bus=bus,
                                secoc_key=key)
            th = threading.Thread(target=_attack_loop, args=(port, attacker, stop, ready, run.errors),
                                  name="attacker", daemon=True)
            th.start()
            sil.wait_ready(logger, startup_timeout_s)
            sil.wait_ready(ecu, startup_timeout_s)
            if not ready.wait(startup_timeout_s):
                run.errors.append("attacker: no handshake")
            plant = sil.start_plant(seed=seed, mode="lockstep", duration_s=duration_s, stats_file=out / "plant.json",
                                    bus=bus, wait_s=startup_timeout_s, secoc_key=key, trace_file=trace_file)
            why = sil.wait_for(plant, marker="plant: finished", fatal=(ecu, logger))
            if why != "marker":  # the plant ended without finishing, or the ECU or logger died
                run.errors.append(f"the run ended early: {why}")
            sil.stop(ecu, timeout_s=10.0)
            sil.wait_exit(plant, timeout_s=60.0)
            stop.set()
            th.join(5.0)
            sil.stop(logger, timeout_s=15.0)
        except Exception as exc:  # noqa: BLE001 - reported with the figures
            run.errors.append(f"{type(exc).__name__}: {exc}")
        finally:
            stop.set()
            if th is not None:
                th.join(5.0)
            sil.stop_all()
    for name in ("plant", "ecu"):
        try:
            setattr(run, name, json.loads((out / f"{name}.json").read_text(encoding="utf-8")))
        except (OSError, ValueError):
            run.errors.append(f"no {name}.json")
    return run


def first_count_after(log, message: str, signals: tuple[str, ...], t0_s: float) -> float | None:
    """Simulated time [s] of the first valid ``message`` at or after ``t0_s`` whose ``signals``
    sum above their value before ``t0_s`` (a counter frame showing the attack), else None."""
    import numpy as np

    m = log[message]
    ok = m.valid
    t = m.t_rel_s[ok]
    total = sum(m.raw(s)[ok].astype(np.int64) for s in signals)
    before = total[t < t0_s]
    base = int(before[-1]) if before.size else 0
    hit = np.nonzero((t >= t0_s) & (total > base))[0]
    return float(t[hit[0]]) if hit.size else None
