"""One-process lockstep: the plant app, the ECU app and the bus logger in one loop, no bus.

``cdc-sil run --in-process`` and :func:`run_in_process` (the test bench's call) run a
lockstep scenario without processes or sockets, and write the run folder ``cdc-sil run``
writes (``bus.log``, ``summary.json``, ``plant.json``, ``ecu.json``, ``logger.json``,
``trace.npz``, ``ecu.nvm``, plots), judged by the same code (:func:`tools.commands.run.finish`:
the report, :func:`tools.verdicts.integrity.check_run` on the bus log, the exit code).

The bus log is **byte-identical** to the multi-process lockstep run of the same scenario and
seed, because the frames go through the same steps in the same order. On the hub a lockstep
cycle ``k`` is (docs/design.md#lockstep, :mod:`plant.node`, :mod:`ecu.node`):

1. the plant's frames of cycle k (PLANT_AccelAxle last) reach the ECU and the logger in the
   order sent; the ECU's :class:`ecu.drive.LockstepDriver` steps the app on the axle frame;
2. the ECU's output (status and fault counters first, ECU_DamperCmd last:
   :func:`ecu.drive.send_order`) reaches the plant and the logger;
3. the plant takes the frames up to the command echoing k (:meth:`PlantApp.answers_cycle`),
   sends the frames of k+1 (built by ``integrate()``) and ends cycle k with what it took.

This loop makes exactly those calls, and the logger's part is the logger process's own
:class:`tools.sil.logger.LogRecorder` (counts, :class:`~tools.sil.logger.SimTimeStamper`,
the file writer) fed with ``can.Message`` objects as the hub delivers them. Nothing here
waits on a wall clock, so a cycle is never missed: the multi-process run matches it when it
misses no deadline (a miss there is a 1 s wall-clock timeout, which no log can replay).

The plant's transmitter faults (``--frame-faults``, :mod:`plant.app.frame_faults`) are the
plant app's own, so they are carried out here as in the processes' run. Not here: bus
options, adapters, realtime mode, an injector on the bus, SecOC (``--secoc-key`` is refused;
the multi-process run has it), ``--rt-priority`` and ``--cpu``. A frame fault that keeps the
ECU from answering (a dropped axle frame) costs the processes' run a 1 s wall-clock wait per
cycle, and after 3 s without a plant cycle its ECU steps alone on wall-clock time, which no
log can replay: the two logs then differ; this mode never waits.
"""

from __future__ import annotations

import argparse
import gc
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: run options the in-process mode cannot honour (they are about processes and buses)
_PROCESS_ONLY = (("secoc_key", "--secoc-key"), ("rt_priority", "--rt-priority"),
                 ("lockstep_timeout_s", "--lockstep-timeout-s"))


@dataclass(frozen=True)
class InProcessRun:
    """What :func:`run_in_process` returns.

    Attributes
    ----------
    out : Path
        The run folder (``bus.log``, ``summary.json`` and the rest, as ``cdc-sil run`` writes them).
    exit_code : int
        ``cdc-sil run``'s exit code for this run (0 OK, 1 a check of the log failed, 3 incomplete).
    summary : dict
        ``summary.json`` as written (its ``result`` holds the verdict and the reasons).
    report : str
        The report ``cdc-sil run`` prints.
    """

    out: Path
    exit_code: int
    summary: dict
    report: str


def run_in_process(scenario: Any = None, seed: int | None = None, out: str | Path = "out/run", *,
                   duration_s: float | None = None, force: bool = False, passive: bool = True,
                   plots: bool = True, ecu_config: str | None = None, tables: str | None = None,
                   log: str | None = None, log_direction: bool = False, quiet: bool = True,
                   print_report: bool = False, frame_faults: str | None = None,
                   kernels: str | None = None) -> InProcessRun:
    """One lockstep run in this process; its folder as ``cdc-sil run`` writes it.

    Parameters
    ----------
    scenario : str, Path, plant.scenario.Scenario or None
        A scenario TOML file, a loaded scenario, or None for the built-in scenario.
    seed : int, optional
        Overrides the scenario's seed.
    out : path
        The run folder (refused if not empty, unless ``force``).
    duration_s : float, optional
        Overrides the scenario's duration.
    force : bool
        Write into a non-empty ``out``.
    passive, plots : bool
        The passive reference run and the PNG figures (as ``--no-passive``, ``--no-plots``).
    ecu_config, tables : str, optional
        The ECU's configuration TOML and transfer tables (as ``--ecu-config``, ``--tables``).
    log : str, optional
        The bus log's file (as ``--log``; default ``out/bus.log``).
    log_direction : bool
        As ``--log-direction``.
    quiet : bool
        No progress lines on stderr.
    print_report : bool
        Also print the report on stdout (it is in the result either way).
    frame_faults : str, optional
        The plant's transmitter faults, a JSON file (as ``--frame-faults``).
    kernels : str, optional
        ``auto``, ``pure`` or ``compiled`` (as ``--kernels``; default ``$CDC_SIL_KERNELS`` or auto).

    Returns
    -------
    InProcessRun

    Raises
    ------
    tools.errors.UsageError
        Bad input (a non-lockstep scenario, a non-empty folder without ``force``, ...).
    """
    from plant.scenario import Scenario, with_overrides
    from tools.commands import run as run_cmd

    argv = ["--out", str(out), "--in-process"]
    if isinstance(scenario, (str, Path)):
        argv += ["--scenario", str(scenario)]
    for flag, value in (("--seed", seed), ("--duration-s", duration_s), ("--ecu-config", ecu_config),
                        ("--tables", tables), ("--log", log), ("--frame-faults", frame_faults),
                        ("--kernels", kernels)):
        if value is not None:
            argv += [flag, repr(value) if isinstance(value, float) else str(value)]
    for flag, on in (("--force", force), ("--no-passive", not passive), ("--no-plots", not plots),
                     ("--log-direction", log_direction), ("--quiet", quiet)):
        if on:
            argv.append(flag)
    parser = argparse.ArgumentParser(prog="cdc-sil run")
    run_cmd.add_arguments(parser)
    args = parser.parse_args(argv)
    if isinstance(scenario, Scenario):
        changes = {k: v for k, v in (("seed", seed), ("duration_s", duration_s)) if v is not None}
        sc = with_overrides(scenario, **changes) if changes else scenario
    elif scenario is None or isinstance(scenario, (str, Path)):
        from tools.commands.plant_node import load_scenario_from_args

        sc = load_scenario_from_args(args)
    else:
        raise TypeError(f"scenario must be a path, a Scenario or None, got {type(scenario).__name__}")
    import contextlib
    import io
    import json
    import sys

    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            code = run(args, sc)
    finally:
        if print_report:
            sys.stdout.write(buf.getvalue())
    out_dir = Path(args.out)
    summary = json.loads((out_dir / "summary.json").read_text())
    return InProcessRun(out=out_dir, exit_code=code, summary=summary, report=buf.getvalue())


def check_args(args: argparse.Namespace, sc) -> None:
    """Refuse what the in-process mode cannot do (one line, before anything is written)."""
    from dbc.link.options import needs_own_hub
    from tools.commands.run import check_kernels
    from tools.errors import UsageError

    check_kernels(args)

    if sc.mode != "lockstep":
        raise UsageError(f"--in-process runs lockstep only; the scenario's mode is {sc.mode!r}")
    if not needs_own_hub(args):
        raise UsageError("--in-process has no bus: bus options cannot be given with it")
    for name, flag in _PROCESS_ONLY:
        if getattr(args, name, None) is not None:
            raise UsageError(f"--in-process cannot take {flag} (it is an option of the processes' run)")
    for name in ("ecu_bus", "plant_bus", "logger_bus", "bridge_bus", "ecu_slcan_emulator"):
        if getattr(args, name, None):
            raise UsageError(f"--in-process has no bus: --{name.replace('_', '-')} cannot be given with it")


def run(args: argparse.Namespace, sc) -> int:
    """``cdc-sil run --in-process``: the loop, the nodes' files, then the run's own finish."""
    from tools.commands import run as run_cmd

    check_args(args, sc)
    out, log_file = run_cmd.prepare_run_folder(args, sc)
    t0 = time.perf_counter()
    interrupted = False
    from dbc.link.stop import StopFlag

    stop = StopFlag().install()
    try:
        run_loop(args, sc, out, log_file, stop=stop)
        interrupted = bool(stop)
    finally:
        stop.restore()
    wall = time.perf_counter() - t0
    return run_cmd.finish(args, sc, out, wall=wall, interrupted=interrupted, processes={}, events=[],
                          plant_ran=True, describe=lambda name: "in this process",
                          extra={"runner": "in-process"})


def _message(f):
    """The ``can.Message`` a bus client receives for an app frame (what the logger writes)."""
    import can

    return can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=f.is_extended_id,
                       is_error_frame=f.is_error_frame, is_rx=True)


class _Received:
    """What the candump writer and the stamper read of a received ``can.Message``, without its
    constructor's checks (the app's frames are valid by construction): a received classic
    data frame. python-can's own writers (.asc, .blf, .mf4) get real messages (:func:`_message`)."""

    __slots__ = ("arbitration_id", "data", "is_extended_id", "is_error_frame", "dlc", "timestamp", "channel")
    is_remote_frame = False
    is_fd = False
    bitrate_switch = False
    error_state_indicator = False
    is_rx = True

    def __init__(self, f) -> None:
        self.arbitration_id = f.can_id
        self.data = f.data
        self.is_extended_id = f.is_extended_id
        self.is_error_frame = f.is_error_frame
        self.dlc = len(f.data)
        self.timestamp = 0.0
        self.channel = None


def run_loop(args: argparse.Namespace, sc, out: Path, log_file: Path, *, stop=None) -> None:
    """The lockstep cycles of ``sc`` in this process; writes bus.log and the nodes' files."""
    from argparse import Namespace

    from dbc.link.stats import emit_stats
    from ecu.__main__ import NvmFile
    from ecu.node import EcuNode
    from plant.__main__ import frame_faults_from_file
    from plant.app import PlantApp
    from plant.node import PlantNode
    from plant.scenario import vehicle_params_for
    from tools.commands.ecu_node import build_app
    from tools.logs.writers import LogWriteError
    from tools.sil.logger import LogRecorder

    # the plant's own transmitter faults (--frame-faults) are the plant app's: carried out here too
    faults = frame_faults_from_file(getattr(args, "frame_faults", None))
    kernels = getattr(args, "kernels", None) or "auto"
    plant = PlantApp(sc, vehicle_params_for(sc), frame_faults=faults, kernels=kernels)
    plant.stream_trace(out / "trace.npz")  # a chunk of cycles in memory, the rest on disk
    ecu = build_app(Namespace(config=args.ecu_config, tables=args.tables, secoc_key=None, kernels=kernels))
    nvm = NvmFile(str(out / "ecu.nvm"))
    # the node objects keep the counts and timings their processes keep, and write the same
    # stats files; no bus: this loop moves the frames itself
    pnode = PlantNode(None, plant, mode="lockstep")
    enode = EcuNode(None, ecu, mode="lockstep", cycle_ns=ecu.config.cycle_ns)
    recorder = LogRecorder(log_file, lockstep=True, epoch_s=sc.log_epoch_s, direction=args.log_direction)
    progress = None if args.quiet else _progress(plant)
    failed = None
    try:
        _cycles(plant, pnode, enode, recorder, stop, progress)
    except LogWriteError as exc:  # the log's disk: the file is cut back to whole lines
        failed = exc
    finally:
        failed = recorder.close(failed)
        plant.close_trace()  # trace.npz of the cycles run
        if progress is not None:
            progress(final=True)
    if failed is not None:
        raise failed
    pstats, estats = pnode.stats(), enode.stats()
    estats["cpu_time_s"] = None  # the process's CPU time is all under the plant's
    estats["max_rss_kib"] = None  # and so is its memory (the plant's figure: the loop's peak)
    logger = {"node": "logger", **recorder.counts_stats(), "bus_events": [], "file": str(log_file),
              "lockstep": True, "wall_time_s": pstats["wall_time_s"], "cpu_time_s": None,
              "stopped_by": pstats["stopped_by"], "drain_ended_by": "end", "error": None, "max_rss_kib": None}
    nvm.save_if_changed(ecu.diag.server, force=True)
    emit_stats(pstats, str(out / "plant.json"))
    emit_stats(estats, str(out / "ecu.json"))
    emit_stats(logger, str(out / "logger.json"))


#: cycles whose perf_counter marks are kept before they are folded into the nodes' timings
#: (every duration is measured each cycle; only the bookkeeping is done once per this many)
FOLD_CYCLES = 1024


def _cycles(plant, pnode, enode, recorder, stop, progress) -> None:
    """The lockstep cycles (see the module doc), timed as the nodes time theirs."""
    from tools.logs.writers import CandumpWriter

    perf = time.perf_counter
    if recorder.takes_frames:  # the candump lines need no message object: a cycle's frames in one call
        take_all = recorder.take_frames
    else:
        message = _Received if isinstance(recorder.writer, CandumpWriter) else _message

        def take_all(frames) -> None:
            for f in frames:
                recorder.take(message(f))
    driver = enode.driver
    receive_ecu, push = driver.receive, driver.push_received
    receive_plant, answers = plant.receive, plant.answers_cycle
    p_received, p_sent = pnode.received, pnode.link.sent
    e_received, e_sent = enode.received, enode.link.sent
    # the plant's frames sent = received by the ECU: what begin_cycle counts, added to both at the end
    sent_before = dict(plant.counters.sent)
    marks: list[tuple] = []  # per cycle (t0, t1, t2, t3, t4, ECU stepped, whole cycle): _fold
    mark = marks.append
    gc.collect()
    gc.freeze()  # as NodeBase.run: the long-lived heap out of the collector's scans
    cpu0 = time.process_time()
    w0 = perf()
    pnode._t_start = enode._t_start = w0
    frames = plant.begin_cycle() if not plant.done else []
    try:
        while frames:
            t0 = perf()
            plant.integrate()
            t1 = perf()
            out = None
            for f in frames:  # the hub delivers the plant's frames to the ECU and the logger
                got = push(receive_ecu(f))
                if got is not None:
                    out = got
            t2 = perf()
            pending = []
            answered = False
            if out is not None:
                take_all(frames + out)  # the logger's order: the plant's frames, then the ECU's
                for f in out:  # ... and the ECU's to the plant and the logger
                    e_sent[f.can_id] = e_sent.get(f.can_id, 0) + 1
                    if answered:  # the plant reads on after the command only in its next cycle
                        continue
                    p_received[f.can_id] = p_received.get(f.can_id, 0) + 1
                    rx = receive_plant(f)
                    pending.append(rx)
                    answered = answers(rx)
            else:
                take_all(frames)
            last = plant.cycle + 1 >= plant.n_cycles
            stopping = bool(stop)
            t3 = perf()
            plant.end_cycle_received(pending)
            frames = plant.begin_cycle() if not (last or stopping) and not plant.done else []
            t4 = perf()
            # as the plant node: its last cycle is not a whole one
            mark((t0, t1, t2, t3, t4, out is not None, bool(frames)))
            if len(marks) >= FOLD_CYCLES:
                _fold(marks, pnode, enode)
            if not answered:
                pnode._account(False, t0, t4)
            if progress is not None:
                progress()
            if stopping:
                break
    finally:
        wall = perf() - w0
        cpu = time.process_time() - cpu0
        _fold(marks, pnode, enode)
        for cid, n in plant.counters.sent.items():
            n -= sent_before.get(cid, 0)
            if n:
                p_sent[cid] = p_sent.get(cid, 0) + n
                e_received[cid] = e_received.get(cid, 0) + n
        pnode.wall_time_s = enode.wall_time_s = wall
        pnode.cpu_time_s = cpu  # plant, ECU and logger together: one process (the report says so)
        if stop:
            pnode.stopped_by = enode.stopped_by = stop.name


def _fold(marks: list, pnode, enode) -> None:
    """The durations of the marked cycles into the nodes' timings (in cycle order), then
    ``marks`` emptied: the plant's integration, end and whole cycle, the ECU's step (the
    plant's frames delivered, the app stepped: also its reaction time)."""
    if not marks:
        return
    pnode.t_integrate.add_many_s([m[1] - m[0] for m in marks])
    stepped = [m[2] - m[1] for m in marks if m[5]]
    enode.t_step.add_many_s(stepped)
    enode.t_react.add_many_s(stepped)
    pnode.t_end.add_many_s([m[4] - m[3] for m in marks])
    pnode.t_cycle.add_many_s([m[4] - m[0] for m in marks if m[6]])
    marks.clear()


def _progress(plant):
    """A progress line on stderr about twice a second (the plant's format)."""
    from dbc.link.progress import ProgressLine

    printer = ProgressLine(mode="auto")
    state = {"next": time.perf_counter() + 0.5, "t0": time.perf_counter()}

    def tick(final: bool = False) -> None:
        now = time.perf_counter()
        if not final and now < state["next"]:
            return
        state["next"] = now + 0.5
        k, n = plant.cycle, max(plant.n_cycles, 1)
        el = now - state["t0"]
        rtf = plant.t_ns * 1e-9 / el if el > 0 else 0.0
        printer.update(f"plant: {100.0 * k / n:5.1f}%  t={plant.t_ns * 1e-9:.1f} s  {rtf:.1f}x real time  "
                       f"misses={plant.counters.deadline_misses}", k / n)
        if final:
            printer.end_line()

    return tick
