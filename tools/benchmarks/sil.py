"""``cdc-sil bench sil``: the SIL run's speed, and what this machine allows, in one table.

Rows (the SIL targets of docs/design.md#targets in brackets):

1. **lockstep across processes** [>= 10x]: a real ``cdc-sil run`` (hub, logger, ECU, plant as
   processes, the default scenario cut to ``--duration-s``); simulated / wall seconds of the
   plant's loop and where a cycle's time goes (from the nodes' own timers).
2. **bare round trip**: the nodes' bus (python-can's ``cdcsil`` interface) at both ends of the
   same hub, one frame each way, no ECU work: the floor of any lockstep design that waits for
   each command (2 ms / this round trip is its real-time cap); beside it the same with
   python-can's own ``socketcand`` client, and the machine's floor: plain TCP through a plain
   relay process, the same hops with none of our code (:mod:`tools.benchmarks.floor`).
3. **both nodes in one process** [>= 50x]: the one-process lockstep run (``cdc-sil run
   --in-process``, :mod:`tools.sil.inprocess`: the same bus.log as row 1's mode, logger
   included); PlantNode and EcuNode (real apps) on python-can's ``virtual`` bus, the ECU in a
   thread; and both apps called directly without a bus, the ceiling set by the apps' own
   Python cost.
4. **realtime jitter** [p99 < 0.5 ms, misses < 0.1 %]: a realtime ``cdc-sil run``; beside it
   a bare timer loop (select() to an absolute 2 ms schedule, nothing else) on this machine,
   so the node's share can be told from the machine's.
5. **memory** [bounded: the same peak for a longer run]: one-process lockstep runs
   (``--memory-s``, default 600 and 1800 s simulated, the default road repeated, passive
   reference and plots included), each in a child process: its peak RSS (``wait4``); and the
   peak RSS of each process of row 1's run (the nodes' own figures, the hub's at its stop).
6. **decode** [>= 25x ``cantools decode``]: ``cdc-sil decode`` and ``cantools decode`` on the
   lockstep run's ``bus.log``, frames/s and the ratio (one run each).

The load average is printed first: on a shared 2-core box every figure moves with it. The
last table puts each row beside what this machine allowed in the same run (the apps' own cost
without a bus, the bare round trip's cap), so a row can be judged on a loaded machine too.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

HELP = "SIL speed: lockstep real-time factor across processes and in one process, realtime jitter, decode"
DESCRIPTION = __doc__

TARGET_LOCKSTEP_RTF = 10.0
TARGET_INPROCESS_RTF = 50.0
TARGET_JITTER_P99_US = 500.0
TARGET_MISS_PCT = 0.1
TARGET_DECODE_RATIO = 25.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration-s", type=float, default=20.0, metavar="S",
                        help="simulated seconds per lockstep measurement (default 20)")
    parser.add_argument("--realtime-s", type=float, default=10.0, metavar="S",
                        help="seconds of the realtime run (default 10)")
    parser.add_argument("--rt-priority", type=int, metavar="PRIO",
                        help="pass --rt-priority to the runs (SCHED_FIFO for hub, plant, ECU)")
    parser.add_argument("--skip", action="append", default=[],
                        choices=("processes", "baseline", "inprocess", "realtime", "memory", "decode"),
                        help="leave a row out (repeatable)")
    parser.add_argument("--memory-s", type=float, nargs="+", default=[600.0, 1800.0], metavar="S",
                        help="simulated seconds of the memory row's one-process runs (default 600 1800)")
    parser.add_argument("--json", metavar="FILE", help="also write the figures as JSON")


def _py() -> list[str]:
    # -P: the current directory must not shadow modules (a stray e2e.py would replace autosar-e2e)
    return [sys.executable, "-P"]


def _env() -> dict:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _run_cli(argv: list[str], timeout: float = 900.0) -> subprocess.CompletedProcess:
    return subprocess.run([*_py(), "-m", "tools", *argv], capture_output=True, text=True, timeout=timeout,
                          env=_env())


def _sil_run(out: Path, duration_s: float, mode: str, rt: int | None) -> dict:
    argv = ["run", "--out", str(out), "--duration-s", repr(duration_s), "--mode", mode, "--no-passive",
            "--no-plots", "--quiet"]
    if rt is not None:
        argv += ["--rt-priority", str(rt)]
    res = _run_cli(argv)
    if res.returncode != 0:
        raise RuntimeError(f"cdc-sil run failed: {res.stderr.strip().splitlines()[-1:]}")
    return json.loads((out / "summary.json").read_text())


def bare_round_trip(n: int = 2000, interface: str = "cdcsil") -> dict:
    """Median/p99 round trip [us] between two python-can clients of ``interface`` (``cdcsil``
    or ``socketcand``) through a hub process."""
    import can

    from dbc.link.options import quiet_socketcand_logger

    quiet_socketcand_logger()
    with tempfile.TemporaryDirectory() as td:
        port_file = Path(td) / "port"
        hub = subprocess.Popen([*_py(), "-m", "tools.hub", "--port", "0", "--port-file", str(port_file)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                               env=_env())
        try:
            t_end = time.monotonic() + 30
            while not port_file.exists() and time.monotonic() < t_end:
                time.sleep(0.02)
            port = int(port_file.read_text().strip())
            echo = subprocess.Popen([*_py(), "-c", _ECHO, str(port), str(n + 50), interface],
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                    start_new_session=True, env=_env())
            try:
                assert echo.stdout.readline().strip() == "ready"
                # tcp_tune as open_bus sets it: on for python-can's client, off for cdcsil (its
                # TCP_NODELAY is always on)
                bus = can.Bus(interface=interface, channel="cdc0", host="127.0.0.1", port=port,
                              tcp_tune=interface == "socketcand", ignore_config=True)
                msg = can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False)
                lat = []
                for k in range(n + 50):
                    t0 = time.perf_counter()
                    bus.send(msg)
                    while True:
                        m = bus.recv(2.0)
                        if m is None:
                            raise RuntimeError("echo did not answer")
                        if m.arbitration_id == 0x100:
                            break
                    if k >= 50:
                        lat.append((time.perf_counter() - t0) * 1e6)
                bus.shutdown()
            finally:
                echo.kill()
                echo.wait()
        finally:
            hub.terminate()
            hub.wait(10)
    lat.sort()
    return {"p50_us": round(lat[len(lat) // 2], 1), "p99_us": round(lat[int(len(lat) * 0.99)], 1),
            "mean_us": round(sum(lat) / len(lat), 1), "cap_rtf": round(2000.0 / lat[len(lat) // 2], 1)}


_ECHO = r"""
import sys, can, logging
logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.CRITICAL)
port, n, interface = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
bus = can.Bus(interface=interface, channel="cdc0", host="127.0.0.1", port=port, tcp_tune=interface == "socketcand",
              ignore_config=True)
print("ready", flush=True)
reply = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
k = 0
while k < n:
    m = bus.recv(5.0)
    if m is None:
        break
    if m.arbitration_id == 0x110:
        bus.send(reply); k += 1
bus.shutdown()
"""


def _ecu_app(kernels: str = "auto"):
    from argparse import Namespace

    from tools.commands.ecu_node import build_app

    # as the ECU node builds it (the default configuration and tables), on the chosen kernels
    return build_app(Namespace(config=None, tables=None, secoc_key=None, kernels=kernels))


def in_process(duration_s: float) -> dict:
    """Both nodes on python-can's virtual bus in this process, and both apps without a bus."""
    import can

    from ecu.node import EcuNode
    from plant.app import PlantApp
    from plant.node import PlantNode
    from plant.scenario import load_default_scenario, vehicle_params_for, with_overrides

    sc = with_overrides(load_default_scenario(), duration_s=duration_s)
    params = vehicle_params_for(sc)
    # both apps, no bus
    plant, ecu = PlantApp(sc, params), _ecu_app()
    c0 = time.process_time()
    t0 = time.perf_counter()
    out: list = []
    k = 0
    while not plant.done:
        frames = plant.begin_cycle()
        plant.integrate()
        out = ecu.step(k * plant.cycle_ns, frames)
        plant.end_cycle(out)
        k += 1
    direct_s = time.perf_counter() - t0
    direct_cpu_s = time.process_time() - c0
    # the nodes on virtual
    ch = f"bench-{uuid.uuid4().hex}"
    pbus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    ebus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    enode = EcuNode(ebus, _ecu_app(), mode="lockstep")
    th = threading.Thread(target=enode.run, daemon=True)
    th.start()
    try:
        stats = PlantNode(pbus, PlantApp(sc, params)).run()
    finally:
        import signal

        enode.stop.signum = signal.SIGTERM
        th.join(10)
        pbus.shutdown()
        ebus.shutdown()
    return {"virtual_rtf": stats["real_time_factor"], "virtual_deadline_misses": stats["app"]["deadline_misses"],
            "apps_direct_rtf": round(sc.duration_s / direct_s, 2),
            "apps_direct_us_per_cycle": round(direct_s / k * 1e6, 1),
            "apps_direct_cpu_us_per_cycle": round(direct_cpu_s / k * 1e6, 1)}


def in_process_lockstep(duration_s: float, kernels: str = "auto") -> dict:
    """The one-process lockstep run (``cdc-sil run --in-process``) of the default scenario."""
    from tools.sil.inprocess import run_in_process

    with tempfile.TemporaryDirectory() as td:
        res = run_in_process(None, None, Path(td) / "run", duration_s=duration_s, passive=False, plots=False,
                             kernels=kernels)
        import hashlib

        log_sha256 = hashlib.sha256((res.out / "bus.log").read_bytes()).hexdigest()
    s = res.summary
    cycles = s["integrity"]["commands"]["plant_cycles"] or 1
    return {"real_time_factor": s["real_time_factor"], "exit_code": res.exit_code,
            "us_per_cycle": round(s["plant_wall_time_s"] / cycles * 1e6, 1),
            "cpu_us_per_cycle": (s.get("cpu_us_per_cycle") or {}).get("plant"), "kernels": s.get("kernels"),
            "bus_log_sha256": log_sha256}


def cycle_parts(duration_s: float, kernels: str = "auto") -> dict:
    """CPU per cycle [us] of each part of a lockstep cycle, each run alone on the same
    recorded cycles of the default scenario: the plant app (with the recorded commands), the
    ECU app (the recorded plant frames through its LockstepDriver), the logger's recording
    (stamp, candump line, write) of every frame, a cycle's frames in one call as the
    one-process run hands them over (:meth:`LogRecorder.take_frames`). Where the one-process
    mode's time goes."""
    from ecu.drive import LockstepDriver
    from plant.app import PlantApp
    from plant.scenario import load_default_scenario, vehicle_params_for, with_overrides
    from tools.sil.logger import LogRecorder

    sc = with_overrides(load_default_scenario(), duration_s=duration_s)
    params = vehicle_params_for(sc)
    plant, driver = PlantApp(sc, params, kernels=kernels), LockstepDriver(_ecu_app(kernels))
    cycles = []
    while not plant.done:
        frames = plant.begin_cycle()
        plant.integrate()
        out = [o for f in frames for o in (driver.push(f) or ())]
        plant.end_cycle(out)
        cycles.append((frames, out))
    cpu = time.process_time
    plant, driver = PlantApp(sc, params, kernels=kernels), LockstepDriver(_ecu_app(kernels))
    t0 = cpu()
    for frames, out in cycles:
        plant.begin_cycle()
        plant.integrate()
        plant.end_cycle(out)
    t1 = cpu()
    for frames, _ in cycles:
        for f in frames:
            driver.push(f)
    t2 = cpu()
    with tempfile.TemporaryDirectory() as td:
        rec = LogRecorder(Path(td) / "bus.log", lockstep=True, epoch_s=sc.log_epoch_s)
        take_frames = rec.take_frames  # the one-process run's path (tools.sil.inprocess._cycles)
        t3 = cpu()
        for frames, out in cycles:
            take_frames(frames + out)
        rec.close()
        t4 = cpu()
    n = max(len(cycles), 1)
    return {"plant_cpu_us": round((t1 - t0) / n * 1e6, 1), "ecu_cpu_us": round((t2 - t1) / n * 1e6, 1),
            "logger_cpu_us": round((t4 - t3) / n * 1e6, 1), "cycles": n}


def _kernel_paths() -> list[str]:
    """The kernel paths this machine can run: pure, and compiled where numba imports (last)."""
    from dbc.kernels import numba_available

    return ["pure", "compiled"] if numba_available() else ["pure"]


def ratio_rows(res: dict) -> list[tuple[str, str, str, str]]:
    """``(row, measured, against this machine in this run, target)`` for the final table."""
    rows = []
    ip, lp = res.get("in_process") or {}, res.get("lockstep_processes") or {}
    cap = (res.get("bare_round_trip") or {}).get("cap_rtf")
    direct = ip.get("apps_direct_rtf")
    one = res.get("in_process_lockstep") or {}

    def share(x, of) -> str:
        return f"{x / of:.2f} of it" if x and of else "-"

    floor = (res.get("relay_round_trip") or {}).get("p50_us")
    bare = (res.get("bare_round_trip") or {}).get("p50_us")
    if floor and bare:
        rows.append(("bare round trip through the hub", f"p50 {bare} us",
                     f"plain TCP relay {floor} us: {bare / floor:.1f}x it", "well under 200 us"))
    if lp:
        rows.append(("lockstep, 4 processes", f"{lp['real_time_factor']}x",
                     f"round-trip cap {cap}x: {share(lp['real_time_factor'], cap)}" if cap else "-",
                     f">= {TARGET_LOCKSTEP_RTF:g}x"))
    by = res.get("in_process_lockstep_by_kernels") or {}
    if "pure" in by and "compiled" in by:
        p, c = by["pure"].get("cpu_us_per_cycle"), by["compiled"].get("cpu_us_per_cycle")
        if p and c:
            same = by["pure"].get("bus_log_sha256") == by["compiled"].get("bus_log_sha256")
            rows.append(("one process, compiled against pure kernels", f"CPU {c} against {p} us/cycle",
                         f"{p / c:.2f}x less CPU; bus.log " + ("the same" if same else "DIFFERS"),
                         "byte-identical"))
    if one:
        cpu, cpu_direct = one.get("cpu_us_per_cycle"), ip.get("apps_direct_cpu_us_per_cycle")
        rows.append(("lockstep, one process (--in-process)", f"{one['real_time_factor']}x, "
                     f"{one['us_per_cycle']} us/cycle (CPU {cpu})",
                     (f"apps without a bus {direct}x: {share(one['real_time_factor'], direct)}; CPU per cycle "
                      f"{cpu_direct} us: {cpu / cpu_direct:.2f}x it" if direct and cpu and cpu_direct else "-"),
                     f">= {TARGET_INPROCESS_RTF:g}x ({2000.0 / TARGET_INPROCESS_RTF:g} us/cycle)"))
    if ip:
        rows.append(("both nodes on python-can virtual", f"{ip['virtual_rtf']}x",
                     f"apps without a bus {direct}x: {share(ip['virtual_rtf'], direct)}", "-"))
        rows.append(("both apps, no bus", f"{direct}x, {ip['apps_direct_us_per_cycle']} us/cycle "
                     f"(CPU {ip.get('apps_direct_cpu_us_per_cycle')})", "the ceiling",
                     f">= {TARGET_INPROCESS_RTF:g}x"))
    return rows


def long_scenario(duration_s: float, road_s: float | None = None):
    """The default scenario run for ``duration_s``, its road repeated to be driven for
    ``road_s`` (default ``duration_s``; the road stays under plant.scenario's 50 km limit up
    to ~1850 s at its speeds). The memory row drives every duration on the same road, so that
    the road's own memory (generated whole before the drive) is the same in each."""
    import math

    from plant.scenario import load_default_scenario, with_overrides
    from plant.scenario.definition import MAX_ROAD_LENGTH_M

    sc = load_default_scenario()
    lap_m = sum(seg.length_m for seg in sc.road)
    longest = with_overrides(sc, road=tuple(sc.road) * int(MAX_ROAD_LENGTH_M // lap_m))
    need_m = longest.distance_m_at(max(duration_s, road_s or 0.0))
    reps = max(1, math.ceil(need_m / lap_m + 1e-9))
    return with_overrides(sc, road=tuple(sc.road) * reps, duration_s=duration_s)


def _memory_child(duration_s: float, road_s: float, folder: str) -> None:
    """A memory row's run, in the child process that is measured."""
    from tools.sil.inprocess import run_in_process

    run_in_process(long_scenario(duration_s, road_s), None, Path(folder) / "run", duration_s=duration_s)


def peak_rss_in_process(duration_s: float, road_s: float | None = None) -> dict:
    """Peak RSS [MiB] of a child process that makes one whole in-process run of ``duration_s``
    on the road of ``road_s`` (plant, ECU, logger, then the run's end: passive reference,
    verdicts, plots)."""
    with tempfile.TemporaryDirectory() as td:
        code = ("import sys; from tools.benchmarks.sil import _memory_child; "
                f"_memory_child({duration_s!r}, {road_s or duration_s!r}, sys.argv[1])")
        t0 = time.perf_counter()
        with open(Path(td) / "stderr.txt", "wb") as err:
            p = subprocess.Popen([*_py(), "-c", code, td], env=_env(), stdout=subprocess.DEVNULL, stderr=err)
            _, status, ru = os.wait4(p.pid, 0)
        p.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        try:
            s = json.loads((Path(td) / "run" / "summary.json").read_text())
        except (OSError, ValueError):
            tail = (Path(td) / "stderr.txt").read_text(errors="replace").strip().splitlines()[-1:]
            raise RuntimeError(f"the memory row's run of {duration_s:g} s failed: {tail}") from None
    return {"sim_s": duration_s, "max_rss_mib": round(ru.ru_maxrss / 1024, 1), "wall_s": round(wall, 1),
            "frames": (s.get("integrity") or {}).get("log", {}).get("frames"), "exit_code": p.returncode}


def bare_timer_jitter(seconds: float = 5.0, period_ns: int = 2_000_000, spin_ns: int = 200_000) -> dict:
    """Lateness of a loop that only waits for an absolute 2 ms schedule (this machine's floor)."""
    import select
    import socket

    a, b = socket.socketpair()
    n = int(seconds * 1e9 / period_ns)
    t0 = time.monotonic_ns() + period_ns
    late = []
    for k in range(n):
        sched = t0 + k * period_ns
        while True:
            now = time.monotonic_ns()
            if now >= sched:
                break
            left = sched - now
            select.select([a], [], [], (left - spin_ns) / 1e9 if left > spin_ns else 0)
        late.append((now - sched) / 1e3)
    a.close()
    b.close()
    late.sort()
    return {"p50_us": round(late[n // 2], 1), "p99_us": round(late[int(n * 0.99)], 1), "max_us": round(late[-1], 1),
            "late_pct": round(100.0 * sum(1 for x in late if x > period_ns / 2e3) / n, 2)}


def decode_ratio(src: Path, min_frames: int = 1_000_000) -> dict:
    """Both decoders on the run's log repeated to at least ``min_frames`` lines (start-up of
    either command would otherwise dominate a short log), measured by
    :func:`tools.logs.decode.bench.measure_decode_throughput` in one run."""
    from dbc import default_dbc_path
    from tools.logs.decode.bench import measure_decode_throughput

    text = src.read_text()
    n0 = text.count("\n")
    reps = max(1, -(-min_frames // max(n0, 1)))
    with tempfile.TemporaryDirectory() as td:
        log = Path(td) / "bench.log"
        log.write_text(text * reps)
        return measure_decode_throughput(log, default_dbc_path())


def run(args: argparse.Namespace) -> int:
    res: dict = {"load_average": [round(x, 2) for x in os.getloadavg()], "cpus": os.cpu_count()}
    print(f"bench sil: load average {res['load_average']} on {res['cpus']} CPUs", flush=True)
    with tempfile.TemporaryDirectory() as td:
        td = Path(td)
        log = None
        if "processes" not in args.skip:
            s = _sil_run(td / "lockstep", args.duration_s, "lockstep", args.rt_priority)
            t = s["timing_us"]
            res["lockstep_processes"] = {"real_time_factor": s["real_time_factor"],
                                         "deadline_misses": s["deadline_misses"],
                                         "cycle_us": t["plant"]["cycle"], "round_trip_us": t["plant"]["round_trip"],
                                         "ecu_frame_in_to_command_out_us": t["ecu"]["trigger_to_command_sent"],
                                         "ecu_app_step_us": t["ecu"]["app_step"]}
            from tools.sil.report import cycle_time_line

            r = res["lockstep_processes"]
            print(f"lockstep, 4 processes on the hub: {r['real_time_factor']}x real time "
                  f"[target >= {TARGET_LOCKSTEP_RTF}x], deadline misses {r['deadline_misses']}", flush=True)
            print("  " + (cycle_time_line(s) or ""), flush=True)
            cpu = s.get("cpu_us_per_cycle") or {}
            r["cpu_us_per_cycle"] = cpu
            if cpu:
                print("  CPU per cycle [us]: " + ", ".join(f"{k} {v:.0f}" for k, v in cpu.items())
                      + " (hub, plant and ECU share one CPU: their sum is the cycle's floor)", flush=True)
            rss = {k: v for k, v in (s.get("max_rss_kib") or {}).items() if v is not None}
            r["max_rss_kib"] = rss
            if rss:
                print("  peak RSS [MiB]: " + ", ".join(f"{k} {v / 1024:.0f}" for k, v in rss.items())
                      + f" ({args.duration_s:g} s simulated)", flush=True)
            log = td / "lockstep" / "bus.log"
        if "baseline" not in args.skip:
            b = bare_round_trip()
            res["bare_round_trip"] = b
            print(f"bare round trip, the nodes' bus (cdcsil) both ends, no ECU work: p50 {b['p50_us']} us, "
                  f"p99 {b['p99_us']} us -> a wait-for-each-command design caps at {b['cap_rtf']}x", flush=True)
            b = bare_round_trip(interface="socketcand")
            res["bare_round_trip_socketcand"] = b
            print(f"  the same with python-can's socketcand client both ends: p50 {b['p50_us']} us, "
                  f"p99 {b['p99_us']} us (cap {b['cap_rtf']}x)", flush=True)
            from tools.benchmarks.floor import parse_cost_us, relay_round_trip

            f = relay_round_trip()
            res["relay_round_trip"] = f
            pc = parse_cost_us()
            res["frame_cost_us"] = pc
            print(f"  this machine's floor, plain TCP through a plain relay process (same hops, none of our "
                  f"code): p50 {f['p50_us']} us, p99 {f['p99_us']} us; per frame on the nodes' bus: format "
                  f"{pc['format_us']} us, parse into a can.Message {pc['parse_us']} us (the constructor alone "
                  f"{pc['message_us']} us)", flush=True)
        if "inprocess" not in args.skip:
            paths = _kernel_paths()
            for kernels in paths:
                one = in_process_lockstep(args.duration_s, kernels)
                parts = cycle_parts(args.duration_s, kernels)
                res.setdefault("in_process_lockstep_by_kernels", {})[kernels] = one
                res.setdefault("cycle_parts_by_kernels", {})[kernels] = parts
                print(f"one process, lockstep mode (cdc-sil run --in-process --kernels {kernels}, bus.log as the "
                      f"processes'): {one['real_time_factor']}x [target >= {TARGET_INPROCESS_RTF}x], "
                      f"{one['us_per_cycle']} us per cycle (CPU {one['cpu_us_per_cycle']} us), exit {one['exit_code']}",
                      flush=True)
                print(f"  where its CPU goes, each part alone on the same {parts['cycles']} cycles: plant app "
                      f"{parts['plant_cpu_us']} us, ECU app {parts['ecu_cpu_us']} us, logger "
                      f"{parts['logger_cpu_us']} us per cycle", flush=True)
            # the default path's figures carry the rows below (compiled where numba imports)
            res["in_process_lockstep"] = res["in_process_lockstep_by_kernels"][paths[-1]]
            res["cycle_parts"] = res["cycle_parts_by_kernels"][paths[-1]]
            ip = in_process(args.duration_s)
            res["in_process"] = ip
            print(f"one process, virtual bus: {ip['virtual_rtf']}x [target >= {TARGET_INPROCESS_RTF}x]; "
                  f"both apps without a bus: {ip['apps_direct_rtf']}x ({ip['apps_direct_us_per_cycle']} us per "
                  "2 ms cycle of Python)", flush=True)
        if "realtime" not in args.skip:
            s = _sil_run(td / "realtime", args.realtime_s, "realtime", args.rt_priority)
            j = s.get("jitter_us", {})
            misses = s.get("realtime_deadline_misses") or 0
            pct = 100.0 * misses / max(j.get("count", 1), 1)
            floor = bare_timer_jitter()
            res["realtime"] = {"jitter_us": j, "late_cycles": misses, "late_pct": round(pct, 3),
                               "bare_timer_loop": floor}
            print(f"realtime: jitter p50 {j.get('p50_us')} us, p99 {j.get('p99_us')} us, max {j.get('max_us')} us, "
                  f"late cycles {misses} ({pct:.2f} %) [target p99 < {TARGET_JITTER_P99_US:.0f} us, "
                  f"< {TARGET_MISS_PCT} %]; bare timer loop here: p99 {floor['p99_us']} us, "
                  f"late {floor['late_pct']} %", flush=True)
        if "memory" not in args.skip:
            rows = [peak_rss_in_process(d, max(args.memory_s)) for d in args.memory_s]
            res["memory"] = rows
            print("memory, one process, whole run (plant, ECU, logger, passive reference, verdicts, plots): "
                  + "; ".join(f"{r['sim_s']:g} s simulated ({r['frames']} frames): peak RSS {r['max_rss_mib']:.0f} MiB"
                              for r in rows)
                  + " [bounded: no growth with the duration]", flush=True)
        if "decode" not in args.skip and log is not None and log.exists():
            d = decode_ratio(log)
            res["decode"] = d
            print(f"decode {d['frames']} frames: cdc-sil decode {d['ours_frames_per_s']:.0f} frames/s in-process, "
                  f"{d['ours_cli_frames_per_s']:.0f} frames/s as a command; cantools decode "
                  f"{d['cantools_frames_per_s']:.0f} frames/s -> {d['ratio']:.1f}x in-process, "
                  f"{d['ratio_cli']:.1f}x command vs command, {d['ratio_cpu']:.1f}x in CPU time "
                  f"[target >= {TARGET_DECODE_RATIO}x]", flush=True)
    res["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    rows = ratio_rows(res)
    if rows:
        print(f"against this machine in this run (load average {res['load_average']} -> "
              f"{res['load_average_after']}):")
        widths = [max(len(r[i]) for r in rows) for i in range(4)]
        for r in rows:
            print("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip(), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0
