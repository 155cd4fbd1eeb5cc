"""``cdc-sil run``: one SIL run with the hub, the plant, the ECU and a logger as processes.

Order: the hub (unless bus options are given), the logger and the ECU; the plant starts when
both report that they are on the bus, so no frame of cycle 0 is lost. When the plant has run
its last cycle the ECU is stopped, then the logger (it drains the bus, then closes the file),
then the hub. Every child runs in its own process group with a parent-death signal, and a
finalizer kills any group still alive, so no process outlives the run, also on Ctrl-C (the
log is then flushed and complete up to the stop) or when this process is killed.

Outputs in ``--out`` (default ``out/run``; a folder that is not empty only with ``--force``):
``bus.log`` (candump -L, or ``--log FILE`` in the format of its suffix; in lockstep stamped
with simulated time from the scenario's ``log_epoch_s``, byte-identical for the same seed and
scenario), ``summary.json``,
``levels.png``, ``psd_last_window.png``, ``response.png``, ``currents.png``, the processes'
stats (``plant.json``, ``ecu.json``, ``logger.json``, ``hub.json``), ``trace.npz`` and their
stderr in ``logs/``. A short report goes to stdout, progress to stderr.
"""

from __future__ import annotations

import argparse
import sys

from dbc.kernels import KERNEL_CHOICES

#: the run's lockstep ECU takes the plant for lost after this much silence [s]
LOCKSTEP_ECU_PEER_TIMEOUT_S = 3.0
#: the emulated slcan adapter's port in the run's folder (a symlink to its pty)
SLCAN_LINK = "slcan-tty"
#: the passive reference's trace while the run's end plots it (removed after)
PASSIVE_TRACE = "passive_trace.npz"

HELP = "run a scenario: hub, plant, ECU and logger as processes; bus.log, summary.json, plots, report"
DESCRIPTION = """\
Run a SIL scenario (the built-in one by default) with the plant, the ECU and a logger as
separate processes on the SIL hub (started here unless bus options are given). Writes
OUT/bus.log, OUT/summary.json, plots and prints a short report.

The run is judged from its bus log: every frame the nodes say they sent must be in it,
every plant cycle (PLANT_AccelAxle) must be answered by an ECU_DamperCmd echoing it in
time (lockstep: before the plant's next cycle; realtime: within one cycle). The report
prints these counts beside the nodes' own ("unknown" where a stats file is missing). Every
child is watched: a dead hub or logger ends the run at once.

Exit codes (the first that applies, in this order):
  130  interrupted (Ctrl-C, SIGTERM)
  3    a process of the run died, did not stop cleanly, or the plant did not reach the
       scenario's end
  2    bad input (one line on stderr)
  1    the run completed but its log shows a loss: frames lost, plant cycles without their
       command in time (deadline misses), an ECU that made no steps, or a count that cannot
       be checked (a node's stats file missing)
  0    the run completed and its log shows nothing lost
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dbc.link.options import add_bus_arguments

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the built-in scenario)")
    from tools.outputs import add_force_argument, default_out

    parser.add_argument("--out", metavar="DIR", default=str(default_out("run")),
                        help=f"output directory (default: {default_out('run')}); refused if not empty, unless --force")
    add_force_argument(parser)
    parser.add_argument("--mode", choices=("lockstep", "realtime"), help="override the scenario's mode")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--duration-s", type=float, metavar="S", help="override the scenario's duration")
    parser.add_argument("--ecu-config", metavar="FILE", help="ECU configuration TOML for the ECU process")
    parser.add_argument("--tables", metavar="FILE", help="transfer-function tables for the ECU process")
    parser.add_argument("--no-passive", action="store_true", help="skip the passive reference run")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--startup-timeout-s", type=float, default=60.0, metavar="S",
                        help="how long a process may take to join the bus (default 60)")
    parser.add_argument("--lockstep-timeout-s", type=float, metavar="S",
                        help="plant: wall-clock wait per command before a deadline miss (default 1.0)")
    parser.add_argument("--rt-priority", type=int, metavar="PRIO",
                        help="plant and ECU under SCHED_FIFO at PRIO (1..99): low jitter in realtime mode "
                             "on a busy machine (needs CAP_SYS_NICE)")
    parser.add_argument("--cpu", default="auto", metavar="auto|split|none|N",
                        help="CPU pinning. auto (default): hub, plant and ECU on the idlest CPU, the logger on "
                             "the others (their round trip is strictly sequential and a wake-up on the same CPU "
                             "costs far less than one across CPUs); N: that CPU; split: plant apart from hub and "
                             "ECU; none: no pinning")
    parser.add_argument("--secoc-key", metavar="FILE",
                        help="authenticated damper commands (AUTOSAR SecOC style: ECU_DamperCmdSecured with a "
                             "truncated AES-128-CMAC and a freshness value) between ECU and plant, with the "
                             "AES-128 key in FILE (16 raw bytes or 32 hex digits; needs the 'secoc' extra)")
    parser.add_argument("--frame-faults", metavar="FILE.json",
                        help="the plant's sensor frames dropped, delayed or altered as in FILE "
                             "(plant.app.frame_faults; the test bench writes it from a scenario's [[fault]])")
    parser.add_argument("--kernels", choices=KERNEL_CHOICES, default=default_kernels(),
                        help="the nodes' per-cycle numeric work: compiled (numba, the 'fast' extra), pure "
                             "Python, or auto (compiled when numba imports); bit for bit the same bus.log "
                             "(default: $CDC_SIL_KERNELS or auto)")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    parser.add_argument("--in-process", action="store_true",
                        help="lockstep in this one process, no hub and no sockets (tools/sil/inprocess.py): "
                             "the same bus.log byte for byte as the processes' lockstep run, judged the same "
                             "way, several times faster; --frame-faults too; no bus options, realtime, SecOC "
                             "or injector")
    parser.add_argument("--log", metavar="FILE",
                        help="the bus log, format by suffix: .log (candump -L), .log.gz, .asc, .blf (python-can), "
                             ".mf4 (asammdf: pip install 'cdc-sil[mf4]') (default: OUT/bus.log)")
    parser.add_argument("--log-direction", action="store_true",
                        help="candump lines end with python-can's ' R' (not candump -L: Wireshark refuses it)")
    from tools.sil import buses

    buses.add_arguments(parser)
    add_bus_arguments(parser)


#: the file that lets the plant join the bus (``python -m plant --start-after``), in the run folder
PLANT_START_FILE = "plant.start"


def default_kernels() -> str:
    """``--kernels``' default: ``$CDC_SIL_KERNELS`` (checked in :func:`check_kernels`) or ``auto``."""
    import os

    return os.environ.get("CDC_SIL_KERNELS") or "auto"


def check_kernels(args: argparse.Namespace) -> None:
    """Refuse a bad ``--kernels`` (from ``$CDC_SIL_KERNELS``; argparse checks the flag) and
    ``compiled`` without numba, in one line before anything starts."""
    from dbc.kernels import resolve
    from tools.errors import UsageError

    kernels = getattr(args, "kernels", None) or "auto"
    if kernels == "auto":
        return  # never an error, and each node resolves it (importing numba here cost 0.6 s of start)
    try:
        resolve(kernels, bad_choice=UsageError, missing=UsageError)
    except UsageError as exc:
        where = "" if kernels in KERNEL_CHOICES else " ($CDC_SIL_KERNELS)"
        raise UsageError(f"--kernels{where}: {exc}") from None


def bus_argv(args: argparse.Namespace) -> list[str]:
    """The user's bus options as command-line arguments for the child processes."""
    from dbc.link.options import given_bus_options
    from tools.errors import UsageError

    opts = given_bus_options(args)
    if opts.get("interface") == "virtual":
        raise UsageError("-i virtual is python-can's in-process bus: the run's processes would not see each "
                         "other; use the SIL hub (no bus options), socketcan or a hardware interface")
    out: list[str] = []
    hub = getattr(args, "hub", None)
    if hub is not None:
        out += ["--hub", f"{hub[0]}:{hub[1]}"]
    if "interface" in opts:
        out += ["-i", str(opts["interface"])]
    if "channel" in opts:
        out += ["-c", str(opts["channel"])]
    if "bitrate" in opts:
        out += ["-b", str(opts["bitrate"])]
    if opts.get("fd"):
        out += ["--fd"]
    if "data_bitrate" in opts:
        out += ["--data-bitrate", str(opts["data_bitrate"])]
    if "timing" in opts:
        raise UsageError("--timing cannot be passed on to the run's processes; use a python-can config file")
    if opts.get("bus_kwargs"):
        out += ["--bus-kwargs", *[f"{k}={v}" for k, v in opts["bus_kwargs"].items()]]
    if getattr(args, "force_bitrate", False):
        out += ["--force-bitrate"]
    return out


def run(args: argparse.Namespace) -> int:
    import time

    from tools.commands.plant_node import load_scenario_from_args
    from tools.errors import UsageError
    from dbc.link.options import needs_own_hub
    from tools.errors import EXIT_ERROR
    from tools.sil.buses import plan_buses
    from tools.sil.launcher import HUB_HOST, SilLauncher, hub_bus
    from tools.sil.processes import ChildFailedError
    from tools.sil.report import EXIT_PROCESS_FAILED

    if not args.startup_timeout_s > 0:
        raise UsageError(f"--startup-timeout-s must be > 0, got {args.startup_timeout_s}")
    check_kernels(args)
    sc = load_scenario_from_args(args)  # a bad scenario fails here, before any process starts
    if getattr(args, "in_process", False):
        from tools.sil import inprocess

        return inprocess.run(args, sc)
    own_hub = needs_own_hub(args)
    user_bus = None if own_hub else bus_argv(args)  # and bad bus options too
    buses = plan_buses(args, user_bus)  # one process per adapter, and a way between hub and adapter
    out, log_file = prepare_run_folder(args, sc)
    progress, plant_progress_mode, end_progress = _progress_printer(args.quiet)
    plan = _cpu_plan(args.cpu) or {}
    if progress and plan:
        progress("run: CPUs " + ", ".join(f"{k} {sorted(v)}" for k, v in plan.items()))
    t0 = time.perf_counter()
    sil = SilLauncher(out / "logs", progress=progress)
    interrupted = False
    failed_start = None
    with sil:
        try:
            if own_hub:
                hub = sil.start_hub(port_file=out / "hub.port", stats_file=out / "hub.json", cpus=plan.get("hub"))
                port = sil.wait_hub(hub, args.startup_timeout_s)
                if not args.quiet:
                    print(attach_line(HUB_HOST, port), file=sys.stderr, flush=True)
                if args.rt_priority is not None:  # the hub is on the round trip too
                    from dbc.link.realtime import set_realtime_priority

                    note = set_realtime_priority(args.rt_priority, pid=hub.popen.pid)
                    if progress:
                        progress(f"hub: {note}")
                bus = hub_bus(port)
            else:
                bus = user_bus
            links = _start_links(sil, buses, bus, out, args.startup_timeout_s)  # emulator, bridge
            ecu_bus = buses.bus_of("ecu", bus)
            if buses.slcan_emulator:
                # python-can's own slcan interface on the emulated port; the bit rate is the DBC's
                ecu_bus = ["-i", buses.slcan_emulator, "-c", str(out / SLCAN_LINK), "--bus-kwargs",
                           "sleep_after_open=0"]
            lockstep = sc.mode == "lockstep"
            logger = sil.start_logger(log_file=log_file, stats_file=out / "logger.json", nice=10,
                                      lockstep=lockstep, bus=buses.bus_of("logger", bus), relay=True,
                                      cpus=plan.get("logger"),
                                      options=["--epoch-s", repr(sc.log_epoch_s)]
                                      + (["--direction"] if args.log_direction else []))
            # lockstep: the ECU is stopped on the plant's "finished" line; a plant-loss timeout
            # well above that stop's delay keeps wall-clock (unreplayable) steps out of bus.log
            ecu = sil.start_ecu(mode=sc.mode, stats_file=out / "ecu.json", nvm_file=out / "ecu.nvm",
                                peer_timeout_s=LOCKSTEP_ECU_PEER_TIMEOUT_S if lockstep else None,
                                config=args.ecu_config, tables=args.tables, rt_priority=args.rt_priority,
                                bus=ecu_bus, relay=True, cpus=plan.get("ecu"), secoc_key=args.secoc_key,
                                kernels=args.kernels)
            # the plant starts now and builds its app (road, kernels) while the ECU and the
            # logger start; it joins the bus only once they are ready (dbc/link/start_gate.py)
            gate = out / PLANT_START_FILE
            plant = sil.start_plant(seed=sc.seed, mode=sc.mode, duration_s=sc.duration_s,
                                    progress=plant_progress_mode, stats_file=out / "plant.json",
                                    trace_file=out / "trace.npz", scenario=args.scenario,
                                    lockstep_timeout_s=args.lockstep_timeout_s, rt_priority=args.rt_priority,
                                    bus=buses.bus_of("plant", bus), relay=True, cpus=plan.get("plant"),
                                    secoc_key=args.secoc_key, frame_faults=args.frame_faults,
                                    kernels=args.kernels, start_after=gate)
            sil.wait_ready(logger, args.startup_timeout_s)
            sil.wait_ready(ecu, args.startup_timeout_s)
            gate.touch()
            sil.wait_ready(plant, args.startup_timeout_s)
            gate.unlink(missing_ok=True)
            # the plant says "finished" after its last cycle, before writing its files: stop
            # the ECU then, before it would take the silence for a lost plant. Every child is
            # watched meanwhile: a dead hub (every node is on it) or logger (nothing is
            # recorded any more) ends the run at once
            fatal = [logger] + ([hub] if own_hub else []) + links
            why = sil.wait_for(plant, marker="plant: finished", fatal=fatal)
            if why.startswith("died:"):
                gone = why.split(":", 1)[1]
                why_fatal = {"hub": "every node was on it", "logger": "nothing is logged any more"}.get(
                    gone, "it carried the frames between the hub and an adapter")
                print(f"cdc-sil run: the {gone} died during the run: stopping the run ({why_fatal})",
                      file=sys.stderr, flush=True)
                for c in (plant, ecu, logger, *links):
                    sil.stop(c, timeout_s=10.0)
            elif why == "interrupted":
                interrupted = True
            else:
                sil.stop(ecu, timeout_s=10.0)
                sil.wait_exit(plant, timeout_s=60.0)
                sil.stop(logger, timeout_s=15.0)
        except KeyboardInterrupt:
            interrupted = True
        except ChildFailedError as exc:
            if exc.returncode == EXIT_ERROR:  # the child refused its input: bad input, one line
                raise
            failed_start = exc
        finally:
            interrupted = sil.stop_all() or interrupted
            end_progress()
    if failed_start is not None and not interrupted:
        print(f"cdc-sil run: {failed_start}; see {out / 'logs'}", file=sys.stderr)
        return EXIT_PROCESS_FAILED
    wall = time.perf_counter() - t0
    plant_ran = any(c.name == "plant" for c in sil.children)
    return finish(args, sc, out, wall=wall, interrupted=interrupted, processes=sil.report(), events=sil.events,
                  plant_ran=plant_ran, describe=sil.describe)


def prepare_run_folder(args: argparse.Namespace, sc):
    """Check the inputs the nodes would load, then the output folder, emptied of a previous
    run's files: ``(out, log_file)``. Bad input fails here, before anything starts."""
    from tools.outputs import check_output_file, prepare_output_folder

    _check_inputs(args, sc)  # vehicle file, ECU config and tables: one line now, not a dead child later
    log_file = _log_file(args, args.out)
    out = prepare_output_folder(args.out, args.force)  # a non-empty folder only with --force
    if args.log:  # a --log outside OUT follows the file rule
        check_output_file(log_file, args.force)
    for stale in ("bus.log", "summary.json", "plant.json", "ecu.json", "logger.json", "hub.json",
                  "hub.port", "trace.npz", "trace.npz.spool", PASSIVE_TRACE,
                  "ecu.nvm",  # each run starts with a blank ECU memory
                  "slcan.json", "slcan.port", SLCAN_LINK, "bridge.json", PLANT_START_FILE):
        (out / stale).unlink(missing_ok=True)
    return out, log_file


def _start_links(sil, buses, bus: list[str], out, timeout_s: float) -> list:
    """The processes that carry frames between the run's bus and an adapter: the slcan
    emulator (``--ecu-slcan-emulator``) and the bridge (``--bridge-bus``), started and ready."""
    links = []
    if buses.slcan_emulator:
        links.append(sil.start_slcan_emulator(bus=bus, ready_file=out / "slcan.port", link=out / SLCAN_LINK,
                                              stats_file=out / "slcan.json", uart_baud=buses.uart_baud,
                                              wait_s=timeout_s))
    if buses.bridge is not None:
        links.append(sil.start_bridge(bus=bus, to=buses.bridge, stats_file=out / "bridge.json", relay=True,
                                      wait_s=timeout_s))
    return links


def attach_line(host: str, port: int) -> str:
    """The line that tells how to watch the run's hub with python-can's and cantools' tools."""
    from dbc import default_dbc_path
    from dbc.link.options import DEFAULT_CHANNEL

    # the project's python-can interface (registered with python-can; -i socketcand works too, noisily)
    opts = f"-i cdcsil -c {DEFAULT_CHANNEL} --bus-kwargs host={host} port={port}"
    return (f"run: hub on {host}:{port}, channel {DEFAULT_CHANNEL}; attach with: python -m can.logger {opts} "
            f"-f live.log (or python -m can.viewer {opts}, or cantools monitor {default_dbc_path()} {opts})")


def run_captured(argv: list[str], report_file=None) -> tuple[int, str]:
    """``cdc-sil run ARGV`` inside this process, its printed report captured: (exit code, report).

    For the commands that run a whole SIL run as one step of theirs (``cdc-sil fuzz``, the
    process faults). With ``report_file`` the report is also written there, even when the
    run raises.
    """
    import contextlib
    import io

    from dbc.link.outfile import write_output_text

    parser = argparse.ArgumentParser(prog="cdc-sil run")
    add_arguments(parser)
    args = parser.parse_args(argv)
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            rc = run(args)
    finally:
        if report_file is not None:
            write_output_text(report_file, buf.getvalue())
    return rc, buf.getvalue()


def finish(args, sc, out, *, wall: float, interrupted: bool, processes: dict, events: list, plant_ran: bool,
           describe, extra: dict | None = None) -> int:
    """The run's end, whoever ran it (the processes, or :mod:`tools.sil.inprocess`): the
    summary from the nodes' files, the passive reference, the verdict from the bus log, the
    plots, summary.json and the report; returns the exit code.

    ``processes`` and ``events`` are the supervisor's report and the deaths it saw,
    ``plant_ran`` whether a plant was started, ``describe(name)`` one line on a child's end;
    ``extra`` keys go into summary.json as they are.
    """
    import json

    from plant.app import PlantApp
    from plant.scenario import vehicle_params_for
    from tools.errors import CliError
    from tools.sil.report import (build_summary, cached_run_log, load_run_files, passive_reference, report_text,
                                  run_result, write_plots)
    from dbc.link.outfile import write_output_text
    from tools.sil.trace_view import open_trace
    from tools.verdicts.integrity import check_run

    plant, ecu, logger, trace = load_run_files(out)
    if plant is None and interrupted and not plant_ran:
        print("cdc-sil run: interrupted before the plant ran; nothing to report", file=sys.stderr)
        return 130
    if plant is None and not plant_ran:
        raise CliError(f"the plant did not start ({describe('plant')}); see {out / 'logs'}")
    # a plant that died still leaves a (partial) summary: what the ECU and the logger saw
    params = vehicle_params_for(sc)
    passive = None
    # a failed run (a process died) is judged failed whatever the comfort: no passive run
    if not args.no_passive and not interrupted and plant is not None and not events:
        if not args.quiet:
            print("run: passive reference (dampers at 0.95 A) ...", file=sys.stderr, flush=True)
        # its trace streams to a file beside the run's, for the plots only, removed at the end
        passive = passive_reference(sc, params, trace_file=out / PASSIVE_TRACE)
    # road truth for the windows and the plots: the passive run's road is the scenario's (one
    # road generated, not two: a long road's generation is the end's largest allocation)
    # (never stepped: pure kernels, so no numba import for it)
    truth_app = passive if passive is not None else PlantApp(sc, params, emit_frames=False, kernels="pure")
    window_m = _window_m(args)
    summary = build_summary(scenario=sc, plant=plant, ecu=ecu, logger=logger, app=truth_app, trace=trace,
                            passive_app=passive, window_m=window_m, wall_time_s=wall,
                            processes=processes, interrupted=interrupted)
    summary.update(extra or {})
    summary["faults"]["process_events"] = events
    # the verdict comes from the bus log, the nodes' counters beside it
    summary["integrity"] = check_run(_log_file(args, out), mode=summary["mode"], plant=plant, ecu=ecu,
                                     logger=logger, read=cached_run_log)
    summary["result"] = run_result(summary)
    if not args.no_plots and trace:
        summary["plots"] = write_plots(out, scenario=sc, summary=summary, trace=trace,
                                       passive_trace=open_trace(out / PASSIVE_TRACE) if passive is not None else None,
                                       app=truth_app, status=plant.get("app", {}).get("ecu_status"))
    (out / PASSIVE_TRACE).unlink(missing_ok=True)
    write_output_text(out / "summary.json", json.dumps(summary, indent=1, sort_keys=True) + "\n")
    print(report_text(summary))
    print(f"  files: {_log_file(args, out)}, {out / 'summary.json'}"
          + (f", {len(summary.get('plots', []))} plots" if summary.get("plots") else ""))
    result = summary["result"]
    for reason in result["reasons"]:
        print(f"cdc-sil run: {reason}", file=sys.stderr)
    if plant is None:
        print(f"cdc-sil run: the plant died ({describe('plant')}); partial summary written",
              file=sys.stderr)
    return result["exit_code"]


def _log_file(args, out):
    """The run's bus log: ``--log`` (relative to the working directory) or ``OUT/bus.log``;
    a name without a known format suffix is refused here, before any process starts."""
    from pathlib import Path

    from tools.errors import UsageError
    from tools.logs.writers import check_log_name

    path = Path(args.log) if getattr(args, "log", None) else Path(out) / "bus.log"
    try:
        check_log_name(path)
    except ValueError as exc:
        raise UsageError(f"--log {exc}") from None
    return path


def _progress_printer(quiet: bool):
    """``(progress, plant_mode, end)``: the relay callback, the plant's --progress, a finisher.

    On a terminal the plant reports every update (``all``) and its percentage lines redraw
    one line here; otherwise the plant itself writes a line only every 10 % or 10 s
    (``sparse``) and every relayed line is printed as it comes. Other lines (events, ``run:``
    notes) always get their own line.
    """
    import re

    from dbc.link.progress import ProgressLine

    printer = ProgressLine(mode="auto")
    redraw = printer.mode == "redraw"
    if quiet:
        return None, "sparse", printer.end_line
    plant_line = re.compile(r"plant: +[0-9.]+%")

    def progress(line: str) -> None:
        if redraw and plant_line.match(line):
            printer.update(line)
        else:
            printer.line(line)

    return progress, "all" if redraw else "sparse", printer.end_line


def _check_inputs(args, sc) -> None:
    """Load what the children would load (vehicle parameters, ECU config and tables) once here."""
    from argparse import Namespace

    from plant.scenario import vehicle_params_for
    from tools.commands.ecu_node import build_app

    vehicle_params_for(sc)
    # "auto" cannot fail (a configuration the compiled kernels do not take runs pure), so the
    # check builds the pure app and this process never imports numba (0.6 s of every start)
    kernels = getattr(args, "kernels", None) or "auto"
    build_app(Namespace(config=args.ecu_config, tables=args.tables, secoc_key=args.secoc_key,
                        kernels="pure" if kernels == "auto" else kernels))


def _cpu_plan(choice: str) -> dict[str, set[int]] | None:
    """CPUs per child (``hub``, ``ecu``, ``plant``, ``logger``); None leaves scheduling alone.

    ``auto``/``N``: hub, ECU and plant on one CPU (the idlest, or N), the logger on the others.
    ``split``: hub and ECU on one CPU, plant and logger on the others (the plant's integration
    then runs beside the ECU's step, at the price of two cross-CPU wake-ups per cycle).
    """
    import os

    from tools.errors import UsageError
    from tools.sil.processes import idlest_cpu

    if choice == "none":
        return None
    try:
        allowed = set(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return None
    if choice in ("auto", "split"):
        cpu = idlest_cpu()
        if cpu is None:
            return None
    else:
        try:
            cpu = int(choice)
        except ValueError:
            raise UsageError(f"--cpu must be auto, split, none or a CPU number, got {choice!r}") from None
        if cpu not in allowed:
            raise UsageError(f"--cpu {cpu} is not one of this process's CPUs {sorted(allowed)}")
    others = (allowed - {cpu}) or {cpu}
    if choice == "split":
        return {"hub": {cpu}, "ecu": {cpu}, "plant": others, "logger": others}
    return {"hub": {cpu}, "ecu": {cpu}, "plant": {cpu}, "logger": others}


def _window_m(args) -> float:
    """The ECU classifier's window length [m] (for scoring), from its configuration."""
    try:
        from ecu.classifier.config import ClassifierConfig

        return float(ClassifierConfig().window_m)
    except Exception:  # scoring still works with the documented default
        return 180.0
