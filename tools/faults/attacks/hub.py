"""Attacks on the SIL hub, played against real processes, with what each one measured.

Each function starts what it needs (a hub process, or a whole ``cdc-sil run`` with its own
hub), plays one attack from threads of this process as a hostile local client would (raw
sockets on 127.0.0.1), stops every process and socket it started, and returns its figures:

- :func:`silent_sockets`: 62 connections that never say a word; can a new client join, and
  how long does the attacker hold them?
- :func:`idle_clients`: every raw-mode slot held by an idle client and the handshake queue by
  silent ones; is a client without the token refused and one with it let in?
- :func:`echo_never_read`: ``< echo >`` in a loop, never reading; how much does the hub grow
  (its RSS from ``/proc``) and how soon is the attacker dropped?
- :func:`garbage_stream`: streams of ``>`` during a SIL run, from one connection and from a
  client that connects again at once; the run's real-time factor against one without the
  attack, frames lost, deadlines, how soon each garbage connection is closed.
- :func:`flood`: valid frames as fast as the hub takes them during a SIL run; honest frames
  lost (from the bus log), deadlines missed, how soon the flooder is dropped.

Verdicts on the run come from its bus log (:func:`tools.logs.table.read_bus_log`): the frames
the plant and the ECU say they sent against the frames logged, and the plant cycles without
a command.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

#: the ID the flooder sends (not in the matrix: the nodes count it as unknown)
FLOOD_ID = 0x7F0
_CHANNEL = "cdc0"


# ----------------------------------------------------------------------------- helpers
def _out(out: Path | str | None, name: str) -> Path:
    base = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="cdcsil-attack-"))
    d = base / name
    d.mkdir(parents=True, exist_ok=True)
    return d


def _say(progress: Callable[[str], None] | None, text: str) -> None:
    if progress is not None:
        progress(text)


def rss_mb(pid: int) -> float:
    """Resident set size of process ``pid`` [MiB] (Linux ``/proc``; NaN elsewhere)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return float("nan")


class _RssPeak(threading.Thread):
    """Samples a process's RSS every ``period_s`` until stopped; :attr:`peak_mb`."""

    def __init__(self, pid: int, period_s: float = 0.02) -> None:
        super().__init__(daemon=True)
        self.pid, self.period_s = pid, period_s
        self.halt = threading.Event()
        self.peak_mb = rss_mb(pid)

    def run(self) -> None:
        while not self.halt.wait(self.period_s):
            value = rss_mb(self.pid)
            if value > self.peak_mb:
                self.peak_mb = value

    def stop(self) -> float:
        self.halt.set()
        self.join(5)
        return self.peak_mb


class _HubProcess:
    """``python -m tools.hub`` on an ephemeral port with a token file, in a launcher."""

    def __init__(self, d: Path, extra: list[str] = ()) -> None:
        from tools.sil.launcher import SilLauncher, python_module

        self.d = d
        self.token_file = d / "hub.token"
        self.token_file.unlink(missing_ok=True)
        fd = os.open(self.token_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(secrets.token_hex(16) + "\n")
        self.token = self.token_file.read_text().strip()
        port_file, self.stats_file = d / "hub.port", d / "hub.json"
        for f in (port_file, self.stats_file):
            f.unlink(missing_ok=True)
        self.sil = SilLauncher(d / "logs")
        cmd = python_module("tools.hub", "--port", "0", "--port-file", str(port_file), "--stats-file",
                            str(self.stats_file), "--token-file", str(self.token_file), *extra)
        self.sil.__enter__()
        try:
            self.child = self.sil.start("hub", cmd, ready_file=port_file)
            self.sil.wait_ready(self.child, 30)
            self.port = int(port_file.read_text().split()[-1])
        except BaseException:
            self.sil.__exit__(None, None, None)
            raise
        self.pid = self.child.popen.pid

    def stats(self) -> dict[str, Any]:
        """Stop the hub and read the counters it wrote."""
        self.sil.stop(self.child, timeout_s=10)
        self.sil.__exit__(None, None, None)
        try:
            return json.loads(self.stats_file.read_text())
        except (OSError, ValueError):
            return {}

    def close(self) -> None:
        self.sil.__exit__(None, None, None)


def _raw(port: int, timeout_s: float = 10.0) -> socket.socket:
    """A raw-mode client socket (handshake done)."""
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
    try:
        buf = b""
        for cmd in (b"< open cdc0 >", b"< rawmode >", None):
            while buf.count(b">") < 1:
                chunk = s.recv(256)
                if not chunk:
                    raise ConnectionError("hub closed during the handshake")
                buf += chunk
            buf = buf.split(b">", 1)[1]
            if cmd is not None:
                s.sendall(cmd)
    except BaseException:
        s.close()
        raise
    return s


def _wait_closed(s: socket.socket, deadline: float) -> float | None:
    """Read and discard until the peer closes; the monotonic time it did, or None at ``deadline``."""
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        s.settimeout(left)
        try:
            if not s.recv(65536):
                return time.monotonic()
        except TimeoutError:
            return None
        except OSError:
            return time.monotonic()


def _exchange_ms(port: int, **bus_kw: Any) -> float:
    """Time for two new cdcsil clients to join and pass one frame [ms]; raises if they cannot."""
    import can

    from dbc.link.bus import SocketcandRawBus

    t0 = time.perf_counter()
    with SocketcandRawBus(_CHANNEL, "127.0.0.1", port, **bus_kw) as a, \
            SocketcandRawBus(_CHANNEL, "127.0.0.1", port, **bus_kw) as b:
        a.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        m = b.recv(10)
        if m is None or m.arbitration_id != 0x123:
            raise TimeoutError("the frame between the two new clients did not arrive")
        return (time.perf_counter() - t0) * 1e3


def _bus_figures(d: Path) -> dict[str, Any]:
    """What the bus log of a run says about its nodes: frames sent, logged, lost, cycles
    without a command, foreign frames."""
    import numpy as np

    from tools.logs.table import read_bus_log

    log = read_bus_log(d / "bus.log")
    sent: dict[str, int] = {}
    for name in ("plant.json", "ecu.json"):
        try:
            sent.update(json.loads((d / name).read_text())["frames_sent_bus"])
        except (OSError, ValueError, KeyError):
            pass
    logged = {name: int(log[name].valid.sum()) for name in sent}
    cycles = log["PLANT_AccelAxle"].raw("CycleCounter")
    echoes = log["ECU_DamperCmd"].raw("CycleEcho")
    return {"honest_frames_sent": sum(sent.values()), "honest_frames_logged": sum(logged.values()),
            "honest_frames_lost": sum(max(sent[k] - logged[k], 0) for k in sent),
            "cycles_without_command": int(np.setdiff1d(cycles, echoes).size),
            "foreign_frames_logged": int(sum(log.unknown_ids.values()))}


def _run_under(d: Path, attacker: Callable[[int, threading.Event], None] | None, duration_s: float,
               progress=None) -> dict[str, Any]:
    """A ``cdc-sil run`` (own hub) in ``d``; ``attacker(port, halt)`` runs in a thread from the
    moment the hub listens until the plant has finished. Returns the run's figures."""
    from tools.commands.run import run_captured
    from tools.faults.process_faults import wait_text

    halt = threading.Event()
    errors: list[str] = []

    def attack() -> None:
        if wait_text(d / "hub.port", "", 120) is None:
            return
        try:
            port = int((d / "hub.port").read_text().split()[-1].rsplit(":", 1)[-1])
            attacker(port, halt)  # type: ignore[misc]
        except Exception as exc:  # noqa: BLE001 - reported with the figures
            errors.append(f"{type(exc).__name__}: {exc}")

    def stopper() -> None:  # the attack ends when the plant does
        wait_text(d / "logs" / "plant.stderr", "plant: finished", 600)
        halt.set()

    threads = [threading.Thread(target=stopper, daemon=True)]
    if attacker is not None:
        threads.append(threading.Thread(target=attack, daemon=True))
    for t in threads:
        t.start()
    try:
        rc, _ = run_captured(["--out", str(d), "--duration-s", repr(float(duration_s)), "--no-passive",
                              "--no-plots", "--quiet"], report_file=d / "run_report.txt")
    finally:
        halt.set()
        for t in threads:
            t.join(30)
    try:
        s = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError):
        s = {}
    res: dict[str, Any] = {"run_exit_code": rc, "complete": bool(s.get("complete")),
                           "real_time_factor": s.get("real_time_factor"),
                           "deadline_misses": s.get("deadline_misses")}
    try:
        res.update(_bus_figures(d))
    except Exception as exc:  # noqa: BLE001 - a missing log is a finding too
        res["bus_log_error"] = f"{type(exc).__name__}: {exc}"
    try:
        res["hub"] = json.loads((d / "hub.json").read_text())
    except (OSError, ValueError):
        res["hub"] = {}
    if errors:
        res["attacker_errors"] = errors
    return res


def _run_ok(res: dict[str, Any]) -> bool:
    return (res.get("run_exit_code") == 0 and res.get("complete") is True and res.get("deadline_misses") == 0
            and res.get("honest_frames_lost") == 0 and res.get("cycles_without_command") == 0)


# ----------------------------------------------------------------------------- attacks
def silent_sockets(out: Path | str | None = None, *, n_silent: int = 62, handshake_timeout_s: float = 2.0,
                   progress=None) -> dict[str, Any]:
    """``n_silent`` connections that never say a word, then two new clients without the token.

    Figures: the new clients' time to join and pass a frame, how many of the silent
    connections the hub pushed out (to make room) or timed out, how many it still held
    ``handshake_timeout_s`` + 10 s after the attack began (0 expected; the slack is for a
    loaded machine, the figure ``last_closed_after_s`` says when the last one went).
    """
    d = _out(out, "silent_sockets")
    _say(progress, f"attack silent_sockets: {n_silent} silent connections")
    hub = _HubProcess(d, ["--handshake-timeout-s", repr(handshake_timeout_s)])
    socks: list[socket.socket] = []
    try:
        t0 = time.monotonic()
        for _ in range(n_silent):
            socks.append(socket.create_connection(("127.0.0.1", hub.port), timeout=10))
        join_ms = _exchange_ms(hub.port)
        token_join_ms = _exchange_ms(hub.port, token=hub.token)
        deadline = t0 + handshake_timeout_s + 10.0
        closed_at = [_wait_closed(s, deadline) for s in socks]
        held = sum(1 for t in closed_at if t is None)
        last_close_s = max((t - t0 for t in closed_at if t is not None), default=float("nan"))
    finally:
        for s in socks:
            s.close()
        st = hub.stats()
    drops = st.get("drops", {})
    return {"attack": "silent_sockets", "silent_connections": n_silent,
            "new_client_join_ms": round(join_ms, 1), "token_client_join_ms": round(token_join_ms, 1),
            "pushed_out": drops.get("pending_evicted", 0), "timed_out": drops.get("handshake_timeout", 0),
            "held_after_deadline": held, "last_closed_after_s": round(last_close_s, 2),
            "handshake_timeout_s": handshake_timeout_s,
            "ok": held == 0}


def idle_clients(out: Path | str | None = None, *, n_idle: int = 64, n_silent: int = 16,
                 progress=None) -> dict[str, Any]:
    """Every raw-mode slot held by an idle client and the handshake queue by silent ones.

    Figures: whether a client without the token is refused (``< error hub full >``) and the
    time for two token clients (a SIL run's nodes) to join and pass a frame.
    """
    import can

    from dbc.link.bus import SocketcandRawBus

    d = _out(out, "idle_clients")
    _say(progress, f"attack idle_clients: {n_idle} idle raw-mode clients, {n_silent} silent")
    hub = _HubProcess(d)
    socks: list[socket.socket] = []
    try:
        socks += [_raw(hub.port) for _ in range(n_idle)]
        socks += [socket.create_connection(("127.0.0.1", hub.port), timeout=10) for _ in range(n_silent)]
        try:
            SocketcandRawBus(_CHANNEL, "127.0.0.1", hub.port).shutdown()
            refused = False
        except can.CanInitializationError as exc:
            refused = "hub full" in str(exc)
        token_join_ms = _exchange_ms(hub.port, token=hub.token)
    finally:
        for s in socks:
            s.close()
        st = hub.stats()
    return {"attack": "idle_clients", "idle_clients": n_idle, "silent_connections": n_silent,
            "refused_without_token": refused, "token_client_join_ms": round(token_join_ms, 1),
            "reserved_slots_used": st.get("clients_reserved", 0), "ok": refused}


def echo_never_read(out: Path | str | None = None, *, max_s: float = 20.0, progress=None) -> dict[str, Any]:
    """``< echo >`` sent in a loop by a raw-mode client that never reads.

    Figures: the hub's RSS before and at its peak [MiB], whether and after how long the
    attacker was dropped, the echo requests it got out; then two new clients must still pass
    a frame.
    """
    d = _out(out, "echo_never_read")
    _say(progress, "attack echo_never_read: < echo > in a loop, never read")
    hub = _HubProcess(d)
    s = None
    try:
        rss0 = rss_mb(hub.pid)
        peak = _RssPeak(hub.pid)
        peak.start()
        s = _raw(hub.port)
        s.settimeout(0.5)
        blob = b"< echo >" * 4096
        sent, t0, dropped_s = 0, time.monotonic(), None
        while time.monotonic() - t0 < max_s:
            try:
                s.sendall(blob)
                sent += 4096
            except TimeoutError:
                continue  # the hub is not reading us (any more)
            except OSError:
                dropped_s = time.monotonic() - t0
                break
        rss_peak = peak.stop()
        after_ms = _exchange_ms(hub.port)
    finally:
        if s is not None:
            s.close()
        st = hub.stats()
    drops = {k: v for k, v in st.get("drops", {}).items() if v}
    return {"attack": "echo_never_read", "echo_requests_sent": sent, "hub_rss_before_mb": round(rss0, 1),
            "hub_rss_peak_mb": round(rss_peak, 1), "hub_rss_growth_mb": round(rss_peak - rss0, 1),
            "dropped": dropped_s is not None,
            "time_to_drop_s": round(dropped_s, 3) if dropped_s is not None else None,
            "drop_reasons": drops, "bad_by_kind": {k: v for k, v in st.get("bad_kinds", {}).items() if v},
            "new_clients_join_ms": round(after_ms, 1),
            "ok": dropped_s is not None and rss_peak - rss0 < 16.0}


def garbage_stream(out: Path | str | None = None, *, duration_s: float = 4.0, baseline: bool = True,
                   progress=None) -> dict[str, Any]:
    """Streams of ``>`` during a SIL run: from one connection (it is dropped at its budget and
    stays away), and from a client that connects again at once, for the whole run (a
    connection storm: each new connection costs the hub an accept, a greeting and a close).

    Figures: the run's real-time factor without the attack (``baseline``), under the single
    stream and under the storm; the garbage connections and bytes, the median time from the
    first garbage byte to the hub's close, and each run's verdict from its bus log.
    """
    base_d = _out(out, "garbage_stream")

    def attacker(reconnect: bool, stats: dict[str, Any]) -> Callable[[int, threading.Event], None]:
        def attack(port: int, halt: threading.Event) -> None:
            blob = b">" * 65536
            while not halt.is_set():
                try:
                    s = _raw(port)
                except OSError:
                    continue
                t0 = time.monotonic()
                try:
                    s.sendall(blob)
                    stats["bytes"] += len(blob)
                except OSError:
                    pass
                closed = _wait_closed(s, time.monotonic() + 10)
                s.close()
                stats["connections"] += 1
                if closed is not None:
                    stats["drop_s"].append(closed - t0)
                if not reconnect:
                    return
        return attack

    res: dict[str, Any] = {"attack": "garbage_stream"}
    ok = True
    if baseline:
        _say(progress, f"attack garbage_stream: baseline run ({duration_s:g} s)")
        run = _run_under(_out(base_d, "baseline"), None, duration_s)
        res["real_time_factor_baseline"] = run.get("real_time_factor")
        ok &= _run_ok(run)
    for phase, reconnect in (("stream", False), ("storm", True)):
        _say(progress, f"attack garbage_stream: run ({duration_s:g} s) with a '>' {phase}")
        stats: dict[str, Any] = {"connections": 0, "bytes": 0, "drop_s": []}
        run = _run_under(_out(base_d, phase), attacker(reconnect, stats), duration_s)
        hub = run.get("hub", {})
        dropped = hub.get("drops", {}).get("garbage", 0)
        drop_s = stats["drop_s"]
        res.update({f"real_time_factor_{phase}": run.get("real_time_factor"),
                    f"{phase}_connections": stats["connections"], f"{phase}_bytes": stats["bytes"],
                    f"{phase}_dropped_by_hub": dropped,
                    f"{phase}_median_time_to_drop_ms": round(statistics.median(drop_s) * 1e3, 2) if drop_s else None,
                    f"{phase}_deadline_misses": run.get("deadline_misses"),
                    f"{phase}_honest_frames_lost": run.get("honest_frames_lost"),
                    f"{phase}_cycles_without_command": run.get("cycles_without_command")})
        ok &= _run_ok(run) and stats["connections"] > 0 and dropped >= stats["connections"]
    res["ok"] = ok
    return res


def flood(out: Path | str | None = None, *, duration_s: float = 4.0, progress=None) -> dict[str, Any]:
    """Valid frames of a foreign ID, as fast as the hub takes them, for a whole SIL run.

    Figures: flood frames sent and on the bus (logged), honest frames lost and plant cycles
    without a command (bus log), deadline misses, the hub's throttles, how soon the flooder
    was dropped.
    """
    d = _out(out, "flood")
    stats: dict[str, Any] = {"sent": 0, "dropped_s": None}

    def attacker(port: int, halt: threading.Event) -> None:
        blob = b"".join(b"< send %03X 8 11 22 33 44 55 66 77 %x >" % (FLOOD_ID, i & 0xFF) for i in range(1000))
        s = _raw(port)
        s.settimeout(0.5)
        t0 = time.monotonic()
        try:
            while not halt.is_set():
                try:
                    s.sendall(blob)
                    stats["sent"] += 1000
                except TimeoutError:
                    continue
                except OSError:
                    stats["dropped_s"] = time.monotonic() - t0
                    return
        finally:
            s.close()

    _say(progress, f"attack flood: run ({duration_s:g} s) with a flood of valid frames")
    res: dict[str, Any] = {"attack": "flood"}
    run = _run_under(d, attacker, duration_s, progress)
    hub = run.pop("hub", {})
    res.update(run)
    res.update({"flood_frames_sent": stats["sent"], "flood_frames_on_bus": run.get("foreign_frames_logged"),
                "hub_throttles": hub.get("throttles"), "hub_backpressure_holds": hub.get("backpressure_holds"),
                "flooder_dropped": hub.get("drops", {}).get("flood", 0) > 0,
                "time_to_drop_s": round(stats["dropped_s"], 2) if stats["dropped_s"] is not None else None,
                "honest_clients_dropped": hub.get("drops", {}).get("slow_reader", 0),
                "ok": _run_ok(run) and hub.get("drops", {}).get("slow_reader", 0) == 0})
    return res


#: the hub's attacks, in the order a report lists them
HUB_ATTACKS: list[Callable[..., dict[str, Any]]] = [silent_sockets, idle_clients, echo_never_read,
                                                    garbage_stream, flood]
